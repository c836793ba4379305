//! The structured Q2 mesh (SPEC §2) and its partition into x-slabs with contiguous dof ownership.

pub mod grading;
pub mod partition;
pub mod wall;

pub use grading::Grading;
pub use partition::DofLayout;
pub use wall::WallProfile;

/// A structured mesh of 9-node quadrilaterals: `nex` elements along x, `ney` across.
///
/// Nodes form a (2 nex + 1) × (2 ney + 1) lattice, numbered column by column:
/// node (i, j) has index `i * (2 ney + 1) + j`, i along x, j across. Element (ex, ey) uses node
/// columns 2ex..=2ex+2 and rows 2ey..=2ey+2, its local node k = a + 3b sitting at (2ex+a, 2ey+b)
/// (the ordering of `fem::q2`).
#[derive(Debug, Clone)]
pub struct StructuredMesh {
    pub nex: usize,
    pub ney: usize,
    /// Node coordinates (x, y), y meaning r in axisymmetric scenes.
    pub nodes: Vec<[f64; 2]>,
}

impl StructuredMesh {
    /// Channel or capillary of length `length` whose wall is `wall(x)` (eq. 3-1), uniform: node j
    /// of a column sits at y = j / (2 ney) · H(x), so mid-side nodes lie on the curve.
    pub fn channel(length: f64, nex: usize, ney: usize, wall: impl Fn(f64) -> f64) -> StructuredMesh {
        let (nx, ny) = (2 * nex + 1, 2 * ney + 1);
        let mut nodes = Vec::with_capacity(nx * ny);
        for i in 0..nx {
            let x = length * i as f64 / (2 * nex) as f64;
            let h = wall(x);
            for j in 0..ny {
                nodes.push([x, h * j as f64 / (2 * ney) as f64]);
            }
        }
        StructuredMesh { nex, ney, nodes }
    }

    /// The channel or capillary graded by `grading` (see [`grading`]): element boundaries at
    /// the columns x_i and row fractions s_j, mid-side nodes at the midpoints of both, node
    /// (i, j) at y = s H(x) — the top row's nodes, mid-side ones included, on the wall. The
    /// uniform grading gives [`StructuredMesh::channel`] to the bit.
    pub fn graded_channel(length: f64, nex: usize, ney: usize, grading: &Grading, wall: impl Fn(f64) -> f64) -> StructuredMesh {
        if !grading.is_graded() {
            return StructuredMesh::channel(length, nex, ney, wall);
        }
        let xs = midpoint_refined(&grading.column_positions(length, nex));
        let ss = midpoint_refined(&grading.row_fractions(ney));
        let mut nodes = Vec::with_capacity(xs.len() * ss.len());
        for &x in &xs {
            let h = wall(x);
            for &s in &ss {
                nodes.push([x, h * s]);
            }
        }
        StructuredMesh { nex, ney, nodes }
    }

    /// The square shear box of side `side`: x ∈ [0, L], y ∈ [−L/2, L/2], uniform.
    pub fn shear_box(side: f64, nex: usize, ney: usize) -> StructuredMesh {
        let (nx, ny) = (2 * nex + 1, 2 * ney + 1);
        let mut nodes = Vec::with_capacity(nx * ny);
        for i in 0..nx {
            let x = side * i as f64 / (2 * nex) as f64;
            for j in 0..ny {
                nodes.push([x, -0.5 * side + side * j as f64 / (2 * ney) as f64]);
            }
        }
        StructuredMesh { nex, ney, nodes }
    }

    /// Nodes per column, 2 ney + 1.
    pub fn nodes_per_column(&self) -> usize {
        2 * self.ney + 1
    }
    /// Node columns, 2 nex + 1.
    pub fn node_columns(&self) -> usize {
        2 * self.nex + 1
    }
    pub fn node_index(&self, i: usize, j: usize) -> usize {
        i * self.nodes_per_column() + j
    }
    pub fn n_elements(&self) -> usize {
        self.nex * self.ney
    }
    /// Element (ex, ey) has index ex · ney + ey.
    pub fn element_index(&self, ex: usize, ey: usize) -> usize {
        ex * self.ney + ey
    }
    /// The 9 node indices of element (ex, ey) in `fem::q2` order.
    pub fn element_nodes(&self, ex: usize, ey: usize) -> [usize; 9] {
        let mut n = [0; 9];
        for b in 0..3 {
            for a in 0..3 {
                n[a + 3 * b] = self.node_index(2 * ex + a, 2 * ey + b);
            }
        }
        n
    }
    pub fn element_coords(&self, ex: usize, ey: usize) -> [[f64; 2]; 9] {
        self.element_nodes(ex, ey).map(|k| self.nodes[k])
    }
    /// Each Q2 element as 4 linear sub-quadrilaterals (counter-clockwise), for visualisation.
    pub fn sub_quads(&self) -> Vec<[usize; 4]> {
        let mut cells = Vec::with_capacity(4 * self.n_elements());
        for ex in 0..self.nex {
            for ey in 0..self.ney {
                let n = self.element_nodes(ex, ey);
                for (a, b) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let k = a + 3 * b;
                    cells.push([n[k], n[k + 1], n[k + 4], n[k + 3]]);
                }
            }
        }
        cells
    }
}

/// Element boundaries b_0 < … < b_n with their midpoints between: the 2n + 1 node positions of
/// a Q2 direction.
fn midpoint_refined(boundaries: &[f64]) -> Vec<f64> {
    let mut nodes = Vec::with_capacity(2 * boundaries.len() - 1);
    for w in boundaries.windows(2) {
        nodes.push(w[0]);
        nodes.push(0.5 * (w[0] + w[1]));
    }
    nodes.push(boundaries[boundaries.len() - 1]);
    nodes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn midside_nodes_lie_on_the_cosine_wall() {
        let (l, hs, h0) = (4.5e-3, 0.5e-3, 0.215e-3);
        let wall = |x: f64| 0.5 * (hs + h0) + 0.5 * (hs - h0) * (2.0 * std::f64::consts::PI * x / l).cos();
        let m = StructuredMesh::channel(l, 9, 3, wall);
        for i in 0..m.node_columns() {
            let top = m.nodes[m.node_index(i, 2 * m.ney)];
            assert!((top[1] - wall(top[0])).abs() < 1e-18);
        }
        let c = m.element_coords(4, 2);
        assert_eq!(c[0][0], c[6][0]);
        assert!(c[8][1] > c[2][1]);
        assert_eq!(m.sub_quads().len(), 4 * 27);
    }

    /// On a graded mesh every top node, mid-side ones included, lies on the wall; mid-side
    /// nodes sit midway between their element's boundaries; the wall row is the stated share.
    #[test]
    fn graded_mesh_keeps_its_nodes_on_the_wall_and_midway() {
        let (l, hs, h0) = (4.5e-3, 0.5e-3, 0.215e-3);
        let wall = |x: f64| 0.5 * (hs + h0) + 0.5 * (hs - h0) * (2.0 * std::f64::consts::PI * x / l).cos();
        let g = Grading { wall_ratio: 10.0, throat_ratio: 3.0, throat_width: 0.1 };
        let m = StructuredMesh::graded_channel(l, 30, 5, &g, wall);
        for i in 0..m.node_columns() {
            let top = m.nodes[m.node_index(i, 2 * m.ney)];
            assert!((top[1] - wall(top[0])).abs() < 1e-18);
            for j in (1..m.nodes_per_column()).step_by(2) {
                let (a, b, c) = (m.nodes[m.node_index(i, j - 1)], m.nodes[m.node_index(i, j)], m.nodes[m.node_index(i, j + 1)]);
                assert!((b[1] - 0.5 * (a[1] + c[1])).abs() < 1e-18);
            }
        }
        let c = m.element_coords(15, 4);
        let wall_row = (c[6][1] - c[0][1]) / wall(c[0][0]);
        assert!((wall_row - g.wall_row_fraction(5)).abs() < 1e-12);
        assert!((m.element_coords(0, 0)[2][0] - m.element_coords(0, 0)[0][0]) > 2.5 * (c[2][0] - c[0][0]));
    }
}

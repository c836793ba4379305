//! Slab partition of the structured mesh and the global dof numbering.
//!
//! Rank r owns element columns `e0..e1` (balanced) and node columns `2 e0 .. 2 e1` (the last
//! rank also the final column 2 nex). Its dofs are numbered contiguously from `offset[r]`: first
//! the two velocity components of every owned node (column by column), then the three P1disc
//! pressure dofs of every owned element. A rank's elements touch one node column it does not
//! own (2 e1, owned by r + 1): those velocity dofs are its ghosts.

use super::StructuredMesh;

/// Dof numbering and ownership for one rank of a slab partition.
#[derive(Debug, Clone)]
pub struct DofLayout {
    pub nex: usize,
    pub ney: usize,
    pub size: usize,
    pub rank: usize,
    /// Element column range of every rank.
    pub elem_cols: Vec<(usize, usize)>,
    /// Owned node column range of every rank.
    pub node_cols: Vec<(usize, usize)>,
    /// First global dof of every rank; `offset[size]` is the total.
    pub offset: Vec<usize>,
}

impl DofLayout {
    /// Split `nex` element columns over `size` ranks (needs nex ≥ size).
    pub fn new(mesh: &StructuredMesh, size: usize, rank: usize) -> DofLayout {
        let (nex, ney) = (mesh.nex, mesh.ney);
        assert!(size >= 1 && nex >= size && rank < size);
        let elem_cols: Vec<(usize, usize)> =
            (0..size).map(|r| (r * nex / size, (r + 1) * nex / size)).collect();
        let node_cols: Vec<(usize, usize)> = elem_cols
            .iter()
            .enumerate()
            .map(|(r, &(e0, e1))| (2 * e0, if r + 1 == size { 2 * e1 + 1 } else { 2 * e1 }))
            .collect();
        let nny = 2 * ney + 1;
        let mut offset = vec![0];
        for r in 0..size {
            let (c0, c1) = node_cols[r];
            let (e0, e1) = elem_cols[r];
            offset.push(offset[r] + 2 * (c1 - c0) * nny + 3 * (e1 - e0) * ney);
        }
        DofLayout { nex, ney, size, rank, elem_cols, node_cols, offset }
    }

    fn nny(&self) -> usize {
        2 * self.ney + 1
    }
    /// Total number of dofs.
    pub fn n_global(&self) -> usize {
        self.offset[self.size]
    }
    /// Dofs owned by rank `r`.
    pub fn n_owned_by(&self, r: usize) -> usize {
        self.offset[r + 1] - self.offset[r]
    }
    pub fn n_owned(&self) -> usize {
        self.n_owned_by(self.rank)
    }
    /// Owned dof counts of every rank.
    pub fn owned_counts(&self) -> Vec<usize> {
        (0..self.size).map(|r| self.n_owned_by(r)).collect()
    }
    /// This rank's element columns.
    pub fn my_elem_cols(&self) -> (usize, usize) {
        self.elem_cols[self.rank]
    }
    /// Rank owning node column i (the slabs are contiguous and ordered; a column past the
    /// last slab belongs to the last rank).
    pub fn column_owner(&self, i: usize) -> usize {
        self.node_cols.partition_point(|&(_, c1)| c1 <= i).min(self.node_cols.len() - 1)
    }
    /// Rank owning element column ex (as [`DofLayout::column_owner`]).
    pub fn element_owner(&self, ex: usize) -> usize {
        self.elem_cols.partition_point(|&(_, e1)| e1 <= ex).min(self.elem_cols.len() - 1)
    }
    /// Global index of velocity component c at node (i, j).
    pub fn velocity_dof(&self, i: usize, j: usize, c: usize) -> usize {
        let r = self.column_owner(i);
        self.offset[r] + 2 * ((i - self.node_cols[r].0) * self.nny() + j) + c
    }
    /// Global index of pressure dof m of element (ex, ey).
    pub fn pressure_dof(&self, ex: usize, ey: usize, m: usize) -> usize {
        let r = self.element_owner(ex);
        let (c0, c1) = self.node_cols[r];
        self.offset[r] + 2 * (c1 - c0) * self.nny() + 3 * ((ex - self.elem_cols[r].0) * self.ney + ey) + m
    }
    /// The 21 global dofs of element (ex, ey) in the `fem::kernels` order.
    pub fn element_dofs(&self, ex: usize, ey: usize) -> [usize; 21] {
        let mut d = [0; 21];
        for b in 0..3 {
            for a in 0..3 {
                for c in 0..2 {
                    d[2 * (a + 3 * b) + c] = self.velocity_dof(2 * ex + a, 2 * ey + b, c);
                }
            }
        }
        for m in 0..3 {
            d[18 + m] = self.pressure_dof(ex, ey, m);
        }
        d
    }
    /// Ghost dofs of this rank (global indices), in local-form order after the owned ones.
    pub fn ghosts(&self) -> Vec<usize> {
        let (_, e1) = self.my_elem_cols();
        if self.rank + 1 == self.size {
            return Vec::new();
        }
        let i = 2 * e1;
        (0..self.nny()).flat_map(|j| (0..2).map(move |c| (j, c))).map(|(j, c)| self.velocity_dof(i, j, c)).collect()
    }
    /// Index of a global dof in this rank's ghosted local form (owned first, then ghosts).
    pub fn local_index(&self, global: usize) -> usize {
        let lo = self.offset[self.rank];
        let hi = self.offset[self.rank + 1];
        if global >= lo && global < hi {
            return global - lo;
        }
        let g0 = self.velocity_dof(self.node_cols[self.rank].1, 0, 0);
        assert!(global >= g0 && global < g0 + 2 * self.nny(), "dof {global} is not local to rank {}", self.rank);
        hi - lo + (global - g0)
    }
    /// The node (i, j) and component of a global velocity dof; None for a pressure dof.
    pub fn velocity_node(&self, global: usize) -> Option<(usize, usize, usize)> {
        let r = self.offset.partition_point(|&o| o <= global) - 1;
        let (c0, c1) = self.node_cols[r];
        let local = global - self.offset[r];
        if local >= 2 * (c1 - c0) * self.nny() {
            return None;
        }
        let node = local / 2;
        Some((c0 + node / self.nny(), node % self.nny(), local % 2))
    }
    /// Rank-independent ("natural") index of a global dof: the two velocity components of
    /// every node in mesh order, then the three pressure dofs of every element in mesh order.
    /// Checkpoints store states in this order, so a restart may use another rank count.
    pub fn natural_index(&self, global: usize) -> usize {
        if let Some((i, j, c)) = self.velocity_node(global) {
            return 2 * (i * self.nny() + j) + c;
        }
        let r = self.offset.partition_point(|&o| o <= global) - 1;
        let (c0, c1) = self.node_cols[r];
        let local = global - self.offset[r] - 2 * (c1 - c0) * self.nny();
        let (e, m) = (local / 3, local % 3);
        let (ex, ey) = (self.elem_cols[r].0 + e / self.ney, e % self.ney);
        2 * (2 * self.nex + 1) * self.nny() + 3 * (ex * self.ney + ey) + m
    }
    /// A whole state in global order rewritten in natural order.
    pub fn to_natural(&self, global: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; global.len()];
        for (g, v) in global.iter().enumerate() {
            out[self.natural_index(g)] = *v;
        }
        out
    }
    /// This rank's owned entries of a state given in natural order.
    pub fn owned_from_natural(&self, natural: &[f64]) -> Vec<f64> {
        let lo = self.offset[self.rank];
        (0..self.n_owned()).map(|k| natural[self.natural_index(lo + k)]).collect()
    }
    /// Whether a global dof is owned by this rank.
    pub fn owns(&self, global: usize) -> bool {
        global >= self.offset[self.rank] && global < self.offset[self.rank + 1]
    }

    /// Exact PETSc preallocation (d_nnz, o_nnz) of this rank's rows for the Q2/P1disc
    /// Jacobian (no pressure–pressure block); Dirichlet velocity rows (`dirichlet(global)`)
    /// hold only their diagonal.
    pub fn preallocation(&self, dirichlet: &dyn Fn(usize) -> bool) -> (Vec<i32>, Vec<i32>) {
        let n = self.n_owned();
        let lo = self.offset[self.rank];
        let mut d_nnz = vec![0i32; n];
        let mut o_nnz = vec![0i32; n];
        let range = |k: usize, ne: usize| -> (usize, usize) {
            // elements e with 2e ≤ k ≤ 2e + 2
            let emin = if k >= 2 { (k - 1) / 2 } else { 0 };
            let emax = (k / 2).min(ne - 1);
            (emin, emax)
        };
        let (c0, c1) = self.node_cols[self.rank];
        for i in c0..c1 {
            let (exmin, exmax) = range(i, self.nex);
            for j in 0..self.nny() {
                let (eymin, eymax) = range(j, self.ney);
                let (mut dn, mut on) = (0i32, 0i32);
                for ic in 2 * exmin..=2 * exmax + 2 {
                    let per = 2 * (2 * (eymax - eymin) + 3) as i32;
                    if self.column_owner(ic) == self.rank {
                        dn += per;
                    } else {
                        on += per;
                    }
                }
                for ex in exmin..=exmax {
                    let per = 3 * (eymax - eymin + 1) as i32;
                    if self.element_owner(ex) == self.rank {
                        dn += per;
                    } else {
                        on += per;
                    }
                }
                for c in 0..2 {
                    let g = self.velocity_dof(i, j, c);
                    if dirichlet(g) {
                        d_nnz[g - lo] = 1;
                        o_nnz[g - lo] = 0;
                    } else {
                        d_nnz[g - lo] = dn;
                        o_nnz[g - lo] = on;
                    }
                }
            }
        }
        let (e0, e1) = self.my_elem_cols();
        for ex in e0..e1 {
            let (mut dn, mut on) = (0i32, 0i32);
            for ic in 2 * ex..=2 * ex + 2 {
                if self.column_owner(ic) == self.rank {
                    dn += 6;
                } else {
                    on += 6;
                }
            }
            for ey in 0..self.ney {
                for m in 0..3 {
                    let g = self.pressure_dof(ex, ey, m);
                    d_nnz[g - lo] = dn;
                    o_nnz[g - lo] = on;
                }
            }
        }
        (d_nnz, o_nnz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{BTreeSet, HashMap};

    fn mesh() -> StructuredMesh {
        StructuredMesh::shear_box(1.0, 5, 3)
    }

    #[test]
    fn numbering_is_a_bijection_and_contiguous() {
        let m = mesh();
        for size in 1..=3 {
            let l = DofLayout::new(&m, size, 0);
            let mut seen = BTreeSet::new();
            for i in 0..m.node_columns() {
                for j in 0..m.nodes_per_column() {
                    for c in 0..2 {
                        assert!(seen.insert(l.velocity_dof(i, j, c)));
                    }
                }
            }
            for ex in 0..m.nex {
                for ey in 0..m.ney {
                    for k in 0..3 {
                        assert!(seen.insert(l.pressure_dof(ex, ey, k)));
                    }
                }
            }
            assert_eq!(seen.len(), l.n_global());
            assert_eq!(*seen.iter().last().unwrap(), l.n_global() - 1);
        }
    }

    /// The natural ordering is a permutation, the same whatever the rank count.
    #[test]
    fn natural_order_is_rank_independent() {
        let m = mesh();
        let serial = DofLayout::new(&m, 1, 0);
        let mut nat = Vec::new();
        for size in 1..=3 {
            let l = DofLayout::new(&m, size, 0);
            let mut seen = vec![false; l.n_global()];
            for g in 0..l.n_global() {
                let n = l.natural_index(g);
                assert!(!seen[n]);
                seen[n] = true;
            }
            // a node's x velocity and an element's pressure map to the same natural index
            nat.push((l.natural_index(l.velocity_dof(3, 2, 0)), l.natural_index(l.pressure_dof(4, 1, 2))));
        }
        assert!(nat.iter().all(|&v| v == nat[0]));
        let x: Vec<f64> = (0..serial.n_global()).map(|k| k as f64).collect();
        let n = serial.to_natural(&x);
        for size in 1..=3 {
            let mut back = Vec::new();
            for rank in 0..size {
                back.extend(DofLayout::new(&m, size, rank).owned_from_natural(&n));
            }
            let l = DofLayout::new(&m, size, 0);
            assert_eq!(l.to_natural(&back), n);
        }
    }

    /// The preallocation equals the pattern that element-by-element assembly produces.
    #[test]
    fn preallocation_matches_element_pattern() {
        let m = mesh();
        for size in 1..=3 {
            for rank in 0..size {
                let l = DofLayout::new(&m, size, rank);
                let dir = |g: usize| g % 7 == 0 && l.velocity_node(g).is_some();
                let mut rows: HashMap<usize, BTreeSet<usize>> = HashMap::new();
                for ex in 0..m.nex {
                    for ey in 0..m.ney {
                        let d = l.element_dofs(ex, ey);
                        for (a, &r) in d.iter().enumerate() {
                            for (b, &c) in d.iter().enumerate() {
                                if a >= 18 && b >= 18 {
                                    continue; // no pressure-pressure block
                                }
                                if !dir(r) {
                                    rows.entry(r).or_default().insert(c);
                                }
                            }
                            if dir(r) {
                                rows.entry(r).or_default().insert(r);
                            }
                        }
                    }
                }
                let (dn, on) = l.preallocation(&dir);
                for k in 0..l.n_owned() {
                    let g = l.offset[rank] + k;
                    let cols = &rows[&g];
                    let d = cols.iter().filter(|&&c| l.owns(c)).count() as i32;
                    assert_eq!(dn[k], d, "size {size} rank {rank} row {g}");
                    assert_eq!(on[k], cols.len() as i32 - d);
                }
                // every element dof of this rank is reachable in its local form
                let (e0, e1) = l.my_elem_cols();
                let nloc = l.n_owned() + l.ghosts().len();
                for ex in e0..e1 {
                    for ey in 0..m.ney {
                        for g in l.element_dofs(ex, ey) {
                            assert!(l.local_index(g) < nloc);
                        }
                    }
                }
            }
        }
    }
}

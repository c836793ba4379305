//! Boundary conditions of fig. 3.6 and SPEC §2 on the structured mesh.

use crate::fem::geometry::Edge;
use crate::mesh::StructuredMesh;

/// What the boundary conditions take from the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SceneBoundary {
    /// Channel or capillary: the inlet parabola with centre-line speed `peak` (1.5 V̄ planar,
    /// 2 V̄ axisymmetric) across the inlet half height (or radius) `half_height` (m).
    Inflow { peak: f64, half_height: f64 },
    /// Shear box: walls y = ±L/2 moving at ±`v_wall` (m/s).
    Shear { v_wall: f64 },
}

/// Traction imposed on the natural edges.
pub enum Traction {
    /// Fully developed outflow, n·∇u = 0 and p = p_out: t = −p_out n + μ n_x ∂u/∂y e_y.
    FullyDeveloped { p_out: f64 },
    /// A prescribed traction g(x, n) (manufactured solutions).
    Prescribed(Box<dyn Fn([f64; 2], [f64; 2]) -> [f64; 2]>),
}

/// An element edge carrying the natural condition.
#[derive(Debug, Clone, Copy)]
pub struct NaturalEdge {
    pub ex: usize,
    pub ey: usize,
    pub edge: Edge,
}

/// Dirichlet values per node and component, and the natural edges.
pub struct BoundaryConditions {
    /// `dirichlet[node][c]`: the imposed value of velocity component c, or None.
    pub dirichlet: Vec<[Option<f64>; 2]>,
    pub natural: Vec<NaturalEdge>,
    pub traction: Traction,
    /// Edges over which the inlet pressure is averaged (left side, x = 0).
    pub inlet: Vec<NaturalEdge>,
    /// Edges over which the outlet pressure is averaged (right side, x = L).
    pub outlet: Vec<NaturalEdge>,
}

impl BoundaryConditions {
    /// The conditions of a scene:
    /// - channel / capillary: inlet parabola (eq. 3-23 / 3-24), no slip on the wall,
    ///   v = 0 on the symmetry line or axis, fully developed outlet with p_out = 0 (eq. 3-25);
    /// - shear box: walls y = ±L/2 at ±V_wall, fully developed left and right sides, p = 0.
    pub fn for_scene(scene: SceneBoundary, mesh: &StructuredMesh) -> BoundaryConditions {
        let (nx, ny) = (mesh.node_columns(), mesh.nodes_per_column());
        let mut dirichlet = vec![[None, None]; nx * ny];
        let mut natural = Vec::new();
        let inlet: Vec<NaturalEdge> =
            (0..mesh.ney).map(|ey| NaturalEdge { ex: 0, ey, edge: Edge::Left }).collect();
        let outlet: Vec<NaturalEdge> =
            (0..mesh.ney).map(|ey| NaturalEdge { ex: mesh.nex - 1, ey, edge: Edge::Right }).collect();
        match scene {
            SceneBoundary::Inflow { peak, half_height: hs } => {
                for j in 0..ny {
                    let y = mesh.nodes[mesh.node_index(0, j)][1];
                    dirichlet[mesh.node_index(0, j)] = [Some(peak * (1.0 - (y / hs) * (y / hs))), Some(0.0)];
                }
                for i in 0..nx {
                    dirichlet[mesh.node_index(i, ny - 1)] = [Some(0.0), Some(0.0)];
                    dirichlet[mesh.node_index(i, 0)][1] = Some(0.0);
                }
                natural.extend((0..mesh.ney).map(|ey| NaturalEdge { ex: mesh.nex - 1, ey, edge: Edge::Right }));
            }
            SceneBoundary::Shear { v_wall } => {
                for i in 0..nx {
                    dirichlet[mesh.node_index(i, 0)] = [Some(-v_wall), Some(0.0)];
                    dirichlet[mesh.node_index(i, ny - 1)] = [Some(v_wall), Some(0.0)];
                }
                natural.extend((0..mesh.ney).map(|ey| NaturalEdge { ex: 0, ey, edge: Edge::Left }));
                natural.extend((0..mesh.ney).map(|ey| NaturalEdge { ex: mesh.nex - 1, ey, edge: Edge::Right }));
            }
        }
        BoundaryConditions { dirichlet, natural, traction: Traction::FullyDeveloped { p_out: 0.0 }, inlet, outlet }
    }
}

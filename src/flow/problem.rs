//! The discrete Navier–Stokes system on one rank: the residual and Jacobian callbacks of SNES.
//!
//! Element kernels come from `fem::kernels`; this module gathers element values from the
//! ghosted local form, scatters element vectors back (owners add ghost contributions by a
//! reverse scatter) and element matrices into the MPIAIJ Jacobian, and replaces Dirichlet
//! rows by μ (u − g) (the factor μ keeps them on the scale of the momentum rows).

use super::bc::{BoundaryConditions, Traction};
use crate::fem::geometry::{EdgeGeometry, ElementGeometry, Geometry};
use crate::fem::kernels::{self, ElementInput, FluidParams, TimeTerm};
use crate::fem::quadrature::TensorRule;
use crate::mesh::{DofLayout, StructuredMesh};
use crate::petsc::{Matrix, NonlinearProblem, Vector};
use std::time::Instant;

/// One owned element with its precomputed reference data.
pub struct ElementData {
    pub ex: usize,
    pub ey: usize,
    /// Indices of the 21 element dofs in the ghosted local form.
    pub local: [usize; 21],
    /// Global rows for the Jacobian (−1 on Dirichlet rows, which PETSc then ignores).
    pub rows: [i32; 21],
    /// Global columns.
    pub cols: [i32; 21],
    pub geom: ElementGeometry,
    /// Body force per quadrature point (manufactured solutions; the capsule adds its own).
    pub body_force: Option<Vec<[f64; 2]>>,
    /// Viscosity per quadrature point where it is not `FluidParams::viscosity` (inside or near
    /// a capsule of viscosity ratio λ ≠ 1, a variable-viscosity verification); `None` elsewhere.
    pub viscosity: Option<Vec<f64>>,
    /// Element size √(area of the corner quadrilateral) (m): the unit of the interface width.
    pub size: f64,
    /// Natural edges of this element, with the prescribed traction per point if any.
    pub edges: Vec<(EdgeGeometry, Option<Vec<[f64; 2]>>)>,
}

/// When to assemble the Jacobian again.
#[derive(Debug, Clone)]
pub struct JacobianPolicy {
    /// Keep the assembled matrix (and so its factorisation) while it still works.
    pub reuse: bool,
    /// A kept Jacobian is refreshed after this many Newton iterations within one solve.
    pub refresh_after: usize,
    /// Whether the assembled matrix belongs to the current discrete operator (Δt, inertia).
    pub valid: bool,
    /// Jacobian requests answered with the kept matrix since the last refresh; the solver
    /// resets it before every solve.
    pub calls_since_refresh: usize,
}

/// Counters and timers of the assembly.
#[derive(Debug, Clone, Default)]
pub struct AssemblyStats {
    pub residuals: usize,
    pub residual_s: f64,
    pub jacobians: usize,
    pub jacobian_s: f64,
}

/// The fluid problem on one rank.
pub struct FluidProblem {
    pub layout: DofLayout,
    pub params: FluidParams,
    pub geometry: Geometry,
    pub elements: Vec<ElementData>,
    p_out: f64,
    /// Owned Dirichlet rows: (owned local index, value).
    pub dirichlet: Vec<(usize, f64)>,
    row_scale: f64,
    x_work: Vector,
    r_work: Vector,
    /// Previous time level for the backward-Euler term (ghosted).
    pub u_old: Vector,
    /// 1/Δt while stepping; None for a steady solve.
    pub inv_dt: Option<f64>,
    pub jacobian: JacobianPolicy,
    pub stats: AssemblyStats,
    /// Membrane point forces held fixed during a fluid solve (eq. 4-8): (index into
    /// `elements`, Q2 basis values at the point, G_k). Only points in owned elements.
    pub point_forces: Vec<(usize, [f64; 9], [f64; 2])>,
    /// The state at which the kept Jacobian was assembled (for checkpoints).
    pub x_jac: Vector,
    /// After a restart: assemble the next requested Jacobian at this state (the one the
    /// interrupted run kept), so the restarted run repeats its Newton iterations exactly.
    pub pending_jacobian: Option<Vector>,
}

impl FluidProblem {
    /// Precompute element data for this rank's elements.
    pub fn new(
        comm: &mpi::topology::SimpleCommunicator,
        mesh: &StructuredMesh,
        layout: DofLayout,
        geometry: Geometry,
        params: FluidParams,
        bc: &BoundaryConditions,
        body_force: Option<&dyn Fn([f64; 2]) -> [f64; 2]>,
    ) -> crate::petsc::Result<FluidProblem> {
        let rule = TensorRule::gauss(3);
        let is_dirichlet = |g: usize| -> bool { dirichlet_of(mesh, &layout, bc, g).is_some() };
        let (e0, e1) = layout.my_elem_cols();
        let mut elements = Vec::with_capacity((e1 - e0) * mesh.ney);
        for ex in e0..e1 {
            for ey in 0..mesh.ney {
                let coords = mesh.element_coords(ex, ey);
                let dofs = layout.element_dofs(ex, ey);
                let geom = ElementGeometry::new(&coords, &rule, geometry);
                let bf = body_force.map(|f| geom.x.iter().map(|&x| f(x)).collect());
                let mut edges = Vec::new();
                for e in bc.natural.iter().filter(|e| e.ex == ex && e.ey == ey) {
                    let eg = EdgeGeometry::new(&coords, e.edge, 3, geometry);
                    let t = match &bc.traction {
                        Traction::FullyDeveloped { .. } => None,
                        Traction::Prescribed(g) => {
                            Some(eg.x.iter().zip(&eg.normal).map(|(&x, &n)| g(x, n)).collect())
                        }
                    };
                    edges.push((eg, t));
                }
                elements.push(ElementData {
                    ex,
                    ey,
                    local: dofs.map(|g| layout.local_index(g)),
                    rows: dofs.map(|g| if is_dirichlet(g) { -1 } else { g as i32 }),
                    cols: dofs.map(|g| g as i32),
                    size: corner_area(&coords).sqrt(),
                    geom,
                    body_force: bf,
                    viscosity: None,
                    edges,
                });
            }
        }
        let lo = layout.offset[layout.rank];
        let dirichlet: Vec<(usize, f64)> = (0..layout.n_owned())
            .filter_map(|k| dirichlet_of(mesh, &layout, bc, lo + k).map(|v| (k, v)))
            .collect();
        let ghosts: Vec<i32> = layout.ghosts().iter().map(|&g| g as i32).collect();
        let x_work = Vector::new_ghosted(comm, layout.n_owned(), &ghosts)?;
        let x_jac = Vector::new_mpi(comm, layout.n_owned())?;
        let r_work = x_work.duplicate()?;
        let u_old = x_work.duplicate()?;
        let p_out = match bc.traction {
            Traction::FullyDeveloped { p_out } => p_out,
            Traction::Prescribed(_) => 0.0,
        };
        Ok(FluidProblem {
            layout,
            row_scale: params.viscosity,
            params,
            geometry,
            elements,
            p_out,
            dirichlet,
            x_work,
            r_work,
            u_old,
            inv_dt: None,
            jacobian: JacobianPolicy { reuse: false, refresh_after: 3, valid: false, calls_since_refresh: 0 },
            stats: AssemblyStats::default(),
            point_forces: Vec::new(),
            x_jac,
            pending_jacobian: None,
        })
    }

    /// Index into `elements` of element (ex, ey) if this rank owns it.
    pub fn owned_element(&self, ex: usize, ey: usize) -> Option<usize> {
        let (e0, e1) = self.layout.my_elem_cols();
        (ex >= e0 && ex < e1).then(|| (ex - e0) * self.layout.ney + ey)
    }

    /// Exact (d_nnz, o_nnz) of this rank's rows.
    pub fn preallocation(&self, mesh: &StructuredMesh, bc: &BoundaryConditions) -> (Vec<i32>, Vec<i32>) {
        self.layout.preallocation(&|g| dirichlet_of(mesh, &self.layout, bc, g).is_some())
    }

    /// Write the Dirichlet values into the owned part of `x`.
    pub fn apply_dirichlet(&self, x: &mut Vector) -> crate::petsc::Result<()> {
        x.write(|xa| {
            for &(k, g) in &self.dirichlet {
                xa[k] = g;
            }
        })
    }

    /// Copy `x` into the ghosted work vector and update its ghosts; returns it.
    pub fn localize(&mut self, x: &Vector) -> crate::petsc::Result<&Vector> {
        self.x_work.copy_from(x)?;
        self.x_work.ghost_update_forward()?;
        Ok(&self.x_work)
    }

    /// The rank's view of state `x` (owned and ghost values), made once and read by every
    /// post-processing and coupling loop of a step. Collective (ghost update).
    pub fn local_field(&mut self, x: &Vector) -> crate::petsc::Result<LocalField> {
        let values = self.localize(x)?.read_local_form(|xl| xl.to_vec())?;
        Ok(LocalField { values })
    }

    /// Sum `f(element, u, p)` over the rank's elements and then over all ranks: the one
    /// "owned elements → gather → quadrature → reduce" loop. Collective.
    pub fn reduce_over_elements<const N: usize>(
        &self,
        comm: &mpi::topology::SimpleCommunicator,
        field: &LocalField,
        mut f: impl FnMut(&ElementData, &[[f64; 2]; 9], &[f64; 3]) -> [f64; N],
    ) -> [f64; N] {
        let mut sums = [0.0; N];
        for e in &self.elements {
            let (u, p) = field.gather(&e.local);
            for (s, v) in sums.iter_mut().zip(f(e, &u, &p)) {
                *s += v;
            }
        }
        let total = crate::petsc::reduce_sum(comm, &sums);
        std::array::from_fn(|i| total[i])
    }

    /// b = S g: the point forces `list` (as `ib::coupling::point_force_list` builds it) spread
    /// onto the momentum dofs as the residual adds them (eq. 4-8), zero on Dirichlet rows:
    /// the change of the residual when those forces are added. Collective.
    pub fn spread(&mut self, list: &[(usize, [f64; 9], [f64; 2])], b: &mut Vector) -> crate::petsc::Result<()> {
        let elements = &self.elements;
        self.r_work.write_local_form(|rl| {
            rl.fill(0.0);
            for (e, phi, g) in list {
                let local = &elements[*e].local;
                for k in 0..9 {
                    rl[local[2 * k]] += phi[k] * g[0];
                    rl[local[2 * k + 1]] += phi[k] * g[1];
                }
            }
        })?;
        self.r_work.ghost_add_reverse()?;
        b.copy_from(&self.r_work)?;
        let dirichlet = &self.dirichlet;
        b.write(|ba| {
            for &(k, _) in dirichlet {
                ba[k] = 0.0;
            }
        })
    }

    /// Set the viscosity of every owned element: `f(element)` gives μ at its quadrature points,
    /// or `None` for `FluidParams::viscosity` throughout. The kept Jacobian stays as it is: it
    /// becomes the chord operator of the next Newton solve until the refresh policy renews it.
    /// Returns the number of elements with their own viscosity.
    pub fn set_viscosity(&mut self, mut f: impl FnMut(&ElementData) -> Option<Vec<f64>>) -> usize {
        let mut count = 0;
        for e in self.elements.iter_mut() {
            e.viscosity = f(e);
            count += e.viscosity.is_some() as usize;
        }
        count
    }

    /// Set the previous time level for the backward-Euler term.
    pub fn set_old_state(&mut self, x: &Vector) -> crate::petsc::Result<()> {
        self.u_old.copy_from(x)?;
        self.u_old.ghost_update_forward()
    }

    fn assemble_residual(&mut self, x: &Vector, f: &mut Vector) -> crate::petsc::Result<()> {
        self.x_work.copy_from(x)?;
        self.x_work.ghost_update_forward()?;
        let FluidProblem { elements, params, p_out, x_work, r_work, u_old, inv_dt, point_forces, .. } = self;
        let (params, p_out, inv_dt) = (*params, *p_out, *inv_dt);
        x_work.read_local_form(|xl| {
            u_old.read_local_form(|ul| {
                r_work.write_local_form(|rl| {
                    rl.fill(0.0);
                    for el in elements.iter() {
                        let (u, p) = gather(xl, &el.local);
                        let uo = gather(ul, &el.local).0;
                        let inp = ElementInput {
                            u: &u,
                            p: &p,
                            time: inv_dt.map(|inv_dt| TimeTerm { inv_dt, u_old: &uo }),
                            body_force: el.body_force.as_deref(),
                            viscosity: el.viscosity.as_deref(),
                        };
                        let mut r = kernels::ns_residual(&el.geom, &params, &inp);
                        for (eg, t) in &el.edges {
                            r += match t {
                                None => kernels::outlet_residual(eg, &params, &u, p_out),
                                Some(g) => kernels::traction_residual(eg, g),
                            };
                        }
                        for a in 0..21 {
                            rl[el.local[a]] += r[a];
                        }
                    }
                    for (e, phi, g) in point_forces.iter() {
                        let local = &elements[*e].local;
                        for k in 0..9 {
                            rl[local[2 * k]] += phi[k] * g[0];
                            rl[local[2 * k + 1]] += phi[k] * g[1];
                        }
                    }
                })
            })
        })???;
        self.r_work.ghost_add_reverse()?;
        f.copy_from(&self.r_work)?;
        let s = self.row_scale;
        let dirichlet = &self.dirichlet;
        x.read(|xa| {
            f.write(|fa| {
                for &(k, g) in dirichlet {
                    fa[k] = s * (xa[k] - g);
                }
            })
        })??;
        Ok(())
    }

    fn assemble_jacobian(&mut self, x: &Vector, j: &mut Matrix) -> crate::petsc::Result<()> {
        self.x_work.copy_from(x)?;
        self.x_work.ghost_update_forward()?;
        j.zero_entries()?;
        let mut values = vec![0.0; 21 * 21];
        let mut values_pu = vec![0.0; 3 * 18];
        let mut result = Ok(());
        let FluidProblem { elements, params, x_work, inv_dt, .. } = self;
        let (params, inv_dt) = (*params, *inv_dt);
        x_work.read_local_form(|xl| {
            let uo = [[0.0; 2]; 9];
            for el in elements.iter() {
                let (u, p) = gather(xl, &el.local);
                let inp = ElementInput {
                    u: &u,
                    p: &p,
                    time: inv_dt.map(|inv_dt| TimeTerm { inv_dt, u_old: &uo }),
                    body_force: None,
                    viscosity: el.viscosity.as_deref(),
                };
                let mut m = kernels::ns_jacobian(&el.geom, &params, &inp);
                for (eg, t) in &el.edges {
                    if t.is_none() {
                        m += kernels::outlet_jacobian(eg, &params);
                    }
                }
                // velocity rows × all columns, then continuity rows × velocity columns: the
                // pressure–pressure block is structurally zero and is not stored
                for a in 0..18 {
                    for b in 0..21 {
                        values[21 * a + b] = m[(a, b)];
                    }
                }
                for a in 18..21 {
                    for b in 0..18 {
                        values_pu[18 * (a - 18) + b] = m[(a, b)];
                    }
                }
                let added = j
                    .add_values(&el.rows[..18], &el.cols, &values[..18 * 21])
                    .and_then(|_| j.add_values(&el.rows[18..], &el.cols[..18], &values_pu));
                if let Err(e) = added {
                    result = Err(e);
                    return;
                }
            }
        })?;
        result?;
        let lo = self.layout.offset[self.layout.rank] as i32;
        let s = [self.row_scale];
        for &(k, _) in &self.dirichlet {
            let g = [lo + k as i32];
            j.add_values(&g, &g, &s)?;
        }
        j.assemble()
    }
}

/// Area of the quadrilateral of an element's corner nodes 0, 2, 8, 6 (shoelace formula).
fn corner_area(c: &[[f64; 2]; 9]) -> f64 {
    let q = [c[0], c[2], c[8], c[6]];
    let twice: f64 = (0..4).map(|k| q[k][0] * q[(k + 1) % 4][1] - q[(k + 1) % 4][0] * q[k][1]).sum();
    0.5 * twice.abs()
}

/// The Dirichlet value of global dof g, if it has one.
fn dirichlet_of(mesh: &StructuredMesh, layout: &DofLayout, bc: &BoundaryConditions, g: usize) -> Option<f64> {
    let (i, j, c) = layout.velocity_node(g)?;
    bc.dirichlet[mesh.node_index(i, j)][c]
}

/// A rank's copy of a state's owned and ghost values ([`FluidProblem::local_field`]).
pub struct LocalField {
    values: Vec<f64>,
}

impl LocalField {
    /// The nine nodal velocities and three pressure coefficients of an element.
    pub fn gather(&self, local: &[usize; 21]) -> ([[f64; 2]; 9], [f64; 3]) {
        gather(&self.values, local)
    }
}

/// Element velocity (9 × 2) and pressure (3) from a local-form array.
pub fn gather(xl: &[f64], local: &[usize; 21]) -> ([[f64; 2]; 9], [f64; 3]) {
    let mut u = [[0.0; 2]; 9];
    for k in 0..9 {
        u[k] = [xl[local[2 * k]], xl[local[2 * k + 1]]];
    }
    (u, [xl[local[18]], xl[local[19]], xl[local[20]]])
}

impl NonlinearProblem for FluidProblem {
    fn residual(&mut self, x: &Vector, f: &mut Vector) -> Result<(), String> {
        let t = Instant::now();
        self.assemble_residual(x, f).map_err(|e| e.to_string())?;
        self.stats.residuals += 1;
        self.stats.residual_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn jacobian(&mut self, x: &Vector, j: &mut Matrix) -> Result<bool, String> {
        if let Some(xj) = self.pending_jacobian.take() {
            let t = Instant::now();
            self.jacobian.calls_since_refresh += 1;
            self.assemble_jacobian(&xj, j).map_err(|e| e.to_string())?;
            self.x_jac.copy_from(&xj).map_err(|e| e.to_string())?;
            self.jacobian.valid = true;
            self.stats.jacobians += 1;
            self.stats.jacobian_s += t.elapsed().as_secs_f64();
            return Ok(true);
        }
        let p = &mut self.jacobian;
        p.calls_since_refresh += 1;
        let keep = p.reuse && p.valid && p.calls_since_refresh <= p.refresh_after;
        if keep {
            return Ok(false);
        }
        let t = Instant::now();
        self.assemble_jacobian(x, j).map_err(|e| e.to_string())?;
        self.x_jac.copy_from(x).map_err(|e| e.to_string())?;
        self.jacobian.valid = true;
        self.jacobian.calls_since_refresh = 0;
        self.stats.jacobians += 1;
        self.stats.jacobian_s += t.elapsed().as_secs_f64();
        Ok(true)
    }
}

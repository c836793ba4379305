//! The membrane polyline and its kinematics (thesis §3.2, SPEC §3).
//!
//! Points X_k are the Lagrangian membrane nodes; segment e joins X_e and X_{e+1} (for a closed
//! curve the last segment joins X_{n−1} and X_0). Each segment carries its unstressed reference
//! length |ΔX_ref| and the unstressed radius r_ref (y of the unstressed state) at its midpoint,
//! so that
//!
//! λ1 = |ΔX| / |ΔX_ref|   (meridional / in-plane stretch, eq. 3-8 and 3-19),
//! λ2 = r_mid / r_ref     (hoop stretch of the axisymmetric membrane, eq. 3-19),
//!
//! both measured against the unstressed state of radius a0 = a/(1+α) (eq. 3-11).


/// Shape of the membrane polyline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topology {
    /// Open half-capsule: first point = front (max x) … last point = rear (min x), both on
    /// y = 0, upper half (y ≥ 0). The symmetry line closes it (eq. 3-28/3-29).
    OpenHalf,
    /// Closed curve (shear box), counter-clockwise; the last point connects to the first.
    Closed,
}

/// Lagrangian membrane with its unstressed reference state.
#[derive(Clone, Debug)]
pub struct Membrane {
    pub topology: Topology,
    pub points: Vec<[f64; 2]>,
    /// Unstressed length of each segment (segment e joins points e and e+1; for Closed, the
    /// last joins n−1 and 0).
    pub ref_length: Vec<f64>,
    /// Unstressed radius (y of the unstressed state) at each segment midpoint — used for λ2 in
    /// axisymmetric scenes.
    pub ref_radius: Vec<f64>,
}

/// Fewest points a membrane is built with or merged down to.
pub const MIN_POINTS: usize = 3;

impl Membrane {
    /// Circle of radius a = (1+α) a0 centred at `center` with n points.
    ///
    /// OpenHalf: n points at angles φ_k = π k/(n−1), k = 0..n−1 (front at φ = 0, rear at φ = π,
    /// both exactly on y = center_y, which is 0 in the channel/capillary scenes). Closed: n
    /// points at φ_k = 2π k/n, counter-clockwise. The reference state is the same points
    /// scaled about the centre by 1/(1+α): ref_length = |ΔX|/(1+α) and
    /// ref_radius = c_y + (y_mid − c_y)/(1+α), so λ1 = 1+α on every segment and, for c_y = 0,
    /// λ2 = 1+α too. n is raised to [`MIN_POINTS`] if smaller.
    pub fn circle(
        topology: Topology,
        center: [f64; 2],
        radius: f64,
        preinflation: f64,
        n: usize,
    ) -> Membrane {
        debug_assert!(
            n >= MIN_POINTS,
            "a membrane needs at least {MIN_POINTS} points"
        );
        debug_assert!(radius > 0.0 && preinflation > -1.0);
        let n = n.max(MIN_POINTS);
        let [cx, cy] = center;
        let dphi = match topology {
            Topology::OpenHalf => std::f64::consts::PI / (n - 1) as f64,
            Topology::Closed => 2.0 * std::f64::consts::PI / n as f64,
        };
        let mut points: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let phi = dphi * k as f64;
                [cx + radius * phi.cos(), cy + radius * phi.sin()]
            })
            .collect();
        if topology == Topology::OpenHalf {
            points[0] = [cx + radius, cy];
            points[n - 1] = [cx - radius, cy];
        }
        let scale = 1.0 / (1.0 + preinflation);
        let mut m = Membrane {
            topology,
            points,
            ref_length: Vec::new(),
            ref_radius: Vec::new(),
        };
        let ns = m.n_segments();
        m.ref_length = (0..ns).map(|e| m.length(e) * scale).collect();
        m.ref_radius = (0..ns)
            .map(|e| cy + (m.midpoint(e)[1] - cy) * scale)
            .collect();
        m
    }

    /// Number of points.
    pub fn n_points(&self) -> usize {
        self.points.len()
    }

    /// Number of segments: n − 1 (OpenHalf) or n (Closed).
    pub fn n_segments(&self) -> usize {
        let n = self.points.len();
        match self.topology {
            Topology::OpenHalf => n.saturating_sub(1),
            Topology::Closed => n,
        }
    }

    /// Point indices (e, e+1) of segment e ((n−1, 0) for the last segment of a closed curve).
    pub fn segment(&self, e: usize) -> (usize, usize) {
        debug_assert!(e < self.n_segments());
        (e, (e + 1) % self.points.len())
    }

    /// Current length |ΔX| of segment e.
    pub fn length(&self, e: usize) -> f64 {
        let (a, b) = self.segment(e);
        dist(self.points[a], self.points[b])
    }

    /// Current lengths of all segments.
    pub fn lengths(&self) -> Vec<f64> {
        (0..self.n_segments()).map(|e| self.length(e)).collect()
    }

    /// Total length of the polyline (for OpenHalf: the half meridian, without its mirror).
    pub fn perimeter(&self) -> f64 {
        (0..self.n_segments()).map(|e| self.length(e)).sum()
    }

    /// Midpoint of segment e.
    pub fn midpoint(&self, e: usize) -> [f64; 2] {
        let (a, b) = self.segment(e);
        let (p, q) = (self.points[a], self.points[b]);
        [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])]
    }

    /// λ1 = |ΔX| / |ΔX_ref| per segment. A non-positive reference length (a corrupted
    /// membrane) reads as λ1 = 1, i.e. no stress.
    pub fn stretch(&self) -> Vec<f64> {
        debug_assert_eq!(self.ref_length.len(), self.n_segments());
        (0..self.n_segments())
            .map(|e| {
                let l0 = self.ref_length[e];
                debug_assert!(l0 > 0.0, "segment {e} has reference length {l0}");
                if l0 > 0.0 {
                    self.length(e) / l0
                } else {
                    1.0
                }
            })
            .collect()
    }

    /// λ2 = r_mid / r_ref per segment (axisymmetric hoop stretch, eq. 3-19). A zero reference
    /// radius (a segment centred on the axis) reads as λ2 = 1.
    pub fn hoop_stretch(&self) -> Vec<f64> {
        debug_assert_eq!(self.ref_radius.len(), self.n_segments());
        (0..self.n_segments())
            .map(|e| {
                let r0 = self.ref_radius[e];
                if r0 != 0.0 {
                    self.midpoint(e)[1] / r0
                } else {
                    1.0
                }
            })
            .collect()
    }

    /// Unit tangent t1 of segment e, from point e to e+1 (zero for a zero-length segment).
    pub fn tangent(&self, e: usize) -> [f64; 2] {
        let (a, b) = self.segment(e);
        let d = [self.points[b][0] - self.points[a][0], self.points[b][1] - self.points[a][1]];
        let l = d[0].hypot(d[1]);
        if l > 0.0 {
            [d[0] / l, d[1] / l]
        } else {
            [0.0, 0.0]
        }
    }

    /// Unit tangent t1 per segment.
    pub fn tangents(&self) -> Vec<[f64; 2]> {
        (0..self.n_segments()).map(|e| self.tangent(e)).collect()
    }

    /// Outward unit normal per segment, n = (t_y, −t_x) (both topologies run counter-clockwise
    /// around the enclosed region).
    pub fn segment_normals(&self) -> Vec<[f64; 2]> {
        self.tangents().into_iter().map(|t| [t[1], -t[0]]).collect()
    }

    /// Outward unit normal at each point: the normalised average of the adjacent segment
    /// normals. For OpenHalf the end points get ±x exactly: +x at the front (first point),
    /// −x at the rear (last point), the normal of the mirrored curve there.
    pub fn point_normals(&self) -> Vec<[f64; 2]> {
        let n = self.points.len();
        let ns = self.segment_normals();
        let mut out = vec![[0.0; 2]; n];
        if ns.is_empty() {
            return out;
        }
        for (k, nk) in out.iter_mut().enumerate() {
            let (prev, next) = match self.topology {
                Topology::Closed => (Some((k + n - 1) % n), Some(k)),
                Topology::OpenHalf => (
                    if k > 0 { Some(k - 1) } else { None },
                    if k + 1 < n { Some(k) } else { None },
                ),
            };
            *nk = match (prev, next) {
                (Some(p), Some(q)) => {
                    let s = [ns[p][0] + ns[q][0], ns[p][1] + ns[q][1]];
                    let l = s[0].hypot(s[1]);
                    if l > 1e-12 {
                        [s[0] / l, s[1] / l]
                    } else {
                        ns[q]
                    }
                }
                (None, _) => [1.0, 0.0],
                (_, None) => [-1.0, 0.0],
            };
        }
        out
    }
}

pub(crate) fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    (q[0] - p[0]).hypot(q[1] - p[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_has_stretch_one_plus_alpha() {
        for topo in [Topology::OpenHalf, Topology::Closed] {
            let m = Membrane::circle(topo, [0.45e-3, 0.0], 3.5e-4, 0.1, 119);
            assert_eq!(m.ref_length.len(), m.n_segments());
            assert_eq!(m.ref_radius.len(), m.n_segments());
            for l in m.stretch() {
                assert!((l - 1.1).abs() < 1e-12, "{topo:?} λ1 = {l}");
            }
            if topo == Topology::OpenHalf {
                for l in m.hoop_stretch() {
                    assert!((l - 1.1).abs() < 1e-12, "λ2 = {l}");
                }
            }
        }
        // closed curve centred on the axis (even n: no midpoint on y = 0)
        let m = Membrane::circle(Topology::Closed, [0.0, 0.0], 1.0, 0.1, 64);
        for l in m.hoop_stretch() {
            assert!((l - 1.1).abs() < 1e-12, "λ2 = {l}");
        }
    }

    #[test]
    fn circle_layout() {
        let m = Membrane::circle(Topology::OpenHalf, [1.0, 0.0], 2.0, 0.0, 5);
        assert_eq!(m.n_segments(), 4);
        assert_eq!(m.points[0], [3.0, 0.0]);
        assert_eq!(m.points[4], [-1.0, 0.0]);
        assert!((m.points[2][1] - 2.0).abs() < 1e-15);
        assert!(m.points.iter().all(|p| p[1] >= 0.0));
        let c = Membrane::circle(Topology::Closed, [0.0, 0.0], 1.0, 0.0, 8);
        assert_eq!(c.n_segments(), 8);
        assert_eq!(c.segment(7), (7, 0));
        // counter-clockwise: second point has positive y
        assert!(c.points[1][1] > 0.0);
    }

    #[test]
    fn normals_point_outward() {
        for topo in [Topology::OpenHalf, Topology::Closed] {
            let c = [0.3, 0.0];
            let m = Membrane::circle(topo, c, 0.5, 0.0, 41);
            for (p, n) in m.points.iter().zip(m.point_normals()) {
                let radial = [(p[0] - c[0]) / 0.5, (p[1] - c[1]) / 0.5];
                let dot = radial[0] * n[0] + radial[1] * n[1];
                assert!((dot - 1.0).abs() < 1e-12, "{topo:?} {p:?} {n:?}");
            }
            let t = m.tangents();
            for (tt, nn) in t.iter().zip(m.segment_normals()) {
                assert!((tt[0] * nn[0] + tt[1] * nn[1]).abs() < 1e-15);
            }
        }
        let m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 1.0, 0.0, 6);
        let n = m.point_normals();
        assert_eq!(n[0], [1.0, 0.0]);
        assert_eq!(n[5], [-1.0, 0.0]);
    }
}

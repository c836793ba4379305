//! Capsule metrics (SPEC §3): enclosed area or volume, centroid X_CG, extents, the Taylor
//! deformation D_xy = (A−B)/(A+B) and inclination θ (§5.1, fig. 5.2), the area/volume
//! correction and the film thickness to the wall.
//!
//! The enclosed region is the polygon of the membrane points: for Closed the curve itself, for
//! OpenHalf the half polyline closed by the straight edge from the rear point back to the
//! front point (on the symmetry line y = 0), then mirrored about y = 0 (planar) or revolved
//! about the x axis (axisymmetric, full 2π). Both run counter-clockwise, so areas and volumes
//! are positive.

use super::curve::{Membrane, Topology};
use std::f64::consts::PI;

/// How the enclosed region is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Measure {
    /// Planar area (OpenHalf: the half polygon and its mirror).
    Planar,
    /// Volume of revolution about the x axis (meant for OpenHalf).
    Axisymmetric,
}

/// Metrics of the capsule at one instant (SI units).
#[derive(Clone, Copy, Debug)]
pub struct Metrics {
    /// Area (m², planar) or volume (m³, axisymmetric) of the whole capsule.
    pub area_or_volume: f64,
    /// Centroid of the area (planar) or of the volume (axisymmetric, on the axis).
    pub centroid: [f64; 2],
    /// L_x, L_y of the whole capsule (OpenHalf mirrored: L_y = 2 max y).
    pub extent: [f64; 2],
    /// D_xy = (A−B)/(A+B) of the equivalent ellipse.
    pub d_xy: f64,
    /// Inclination of the equivalent ellipse's major axis to x (radians, in (−π/2, π/2]).
    pub theta: f64,
    /// max x over the points.
    pub front_x: f64,
    /// min x over the points.
    pub rear_x: f64,
    /// max y over the points.
    pub max_y: f64,
}

/// Green's-theorem sums over the closed polygon, in coordinates shifted by `origin`.
struct PolygonSums {
    /// Signed area A = ½ Σ (x_i y_j − x_j y_i).
    area: f64,
    /// ∫x dA, ∫y dA.
    first: [f64; 2],
    /// ∫x² dA, ∫y² dA, ∫xy dA.
    second: [f64; 3],
}

fn polygon_sums(pts: &[[f64; 2]], origin: [f64; 2]) -> PolygonSums {
    let n = pts.len();
    let mut s = PolygonSums {
        area: 0.0,
        first: [0.0; 2],
        second: [0.0; 3],
    };
    for i in 0..n {
        let j = (i + 1) % n;
        let (xi, yi) = (pts[i][0] - origin[0], pts[i][1] - origin[1]);
        let (xj, yj) = (pts[j][0] - origin[0], pts[j][1] - origin[1]);
        let c = xi * yj - xj * yi;
        s.area += c;
        s.first[0] += (xi + xj) * c;
        s.first[1] += (yi + yj) * c;
        s.second[0] += (xi * xi + xi * xj + xj * xj) * c;
        s.second[1] += (yi * yi + yi * yj + yj * yj) * c;
        s.second[2] += (xi * yj + 2.0 * xi * yi + 2.0 * xj * yj + xj * yi) * c;
    }
    s.area *= 0.5;
    s.first[0] /= 6.0;
    s.first[1] /= 6.0;
    s.second[0] /= 12.0;
    s.second[1] /= 12.0;
    s.second[2] /= 24.0;
    s
}

/// Volume V = −π ∮ r² dx and axial moment ∫x dV = −π ∮ x r² dx of the polygon revolved about
/// the x axis (each edge is a frustum: V_e = π/3 (x_i − x_j)(r_i² + r_i r_j + r_j²); the axial
/// moment integrand is cubic along the edge and integrated exactly by 2-point Gauss).
fn revolution_sums(pts: &[[f64; 2]], x0: f64) -> (f64, f64) {
    let g = 0.5 / 3f64.sqrt();
    let n = pts.len();
    let (mut v, mut mx) = (0.0, 0.0);
    for i in 0..n {
        let j = (i + 1) % n;
        let (xi, ri) = (pts[i][0] - x0, pts[i][1]);
        let (xj, rj) = (pts[j][0] - x0, pts[j][1]);
        let dx = xi - xj;
        v += dx * (ri * ri + ri * rj + rj * rj) / 3.0;
        for s in [0.5 - g, 0.5 + g] {
            let x = xi + s * (xj - xi);
            let r = ri + s * (rj - ri);
            mx += 0.5 * dx * x * r * r;
        }
    }
    (PI * v, PI * mx)
}

/// Metrics of the membrane for the given measure.
///
/// - Planar Closed: polygon area A = ½Σ(x_i y_{i+1} − x_{i+1} y_i) and centroid.
/// - Planar OpenHalf: the whole capsule, 2 × the half polygon's area, centroid (x_c, 0).
/// - Axisymmetric (OpenHalf): the exact volume of the polygon of revolution (sum of frusta,
///   full 2π) and its axial centroid (x_c, 0).
///
/// D_xy and θ come from the equivalent ellipse of the second central moments of the (planar)
/// area — for OpenHalf the mirrored meridian section, whatever the measure. With
/// M = [[∫x'², ∫x'y'], [∫x'y', ∫y'²]] and eigenvalues μ1 ≥ μ2, an ellipse of semi-axes A ≥ B
/// has μ1/μ2 = A²/B², so D_xy = (√μ1 − √μ2)/(√μ1 + √μ2) and θ = ½ atan2(2M_xy, M_xx − M_yy)
/// is the angle of the major axis. For a mirrored OpenHalf M_xy = 0, so θ is 0 (longer along
/// x) or π/2 (longer along y).
pub fn metrics(m: &Membrane, measure: Measure) -> Metrics {
    let pts = &m.points;
    if pts.is_empty() {
        return Metrics {
            area_or_volume: 0.0,
            centroid: [0.0; 2],
            extent: [0.0; 2],
            d_xy: 0.0,
            theta: 0.0,
            front_x: 0.0,
            rear_x: 0.0,
            max_y: 0.0,
        };
    }
    let (mut xmin, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        xmin = xmin.min(p[0]);
        xmax = xmax.max(p[0]);
        ymin = ymin.min(p[1]);
        ymax = ymax.max(p[1]);
    }
    let half = m.topology == Topology::OpenHalf;
    let origin = [
        0.5 * (xmin + xmax),
        if half { 0.0 } else { 0.5 * (ymin + ymax) },
    ];
    let s = polygon_sums(pts, origin);
    let a = s.area;
    let (cx, cy) = if a != 0.0 {
        (s.first[0] / a, s.first[1] / a)
    } else {
        (0.0, 0.0)
    };
    let (mxx, myy, mxy) = if a != 0.0 {
        if half {
            (s.second[0] / a - cx * cx, s.second[1] / a, 0.0)
        } else {
            (
                s.second[0] / a - cx * cx,
                s.second[1] / a - cy * cy,
                s.second[2] / a - cx * cy,
            )
        }
    } else {
        (0.0, 0.0, 0.0)
    };
    let (d_xy, theta) = ellipse(mxx, myy, mxy);
    let planar_centroid = [cx + origin[0], if half { 0.0 } else { cy + origin[1] }];
    let (area_or_volume, centroid) = match measure {
        Measure::Planar => (if half { 2.0 * a } else { a }, planar_centroid),
        Measure::Axisymmetric => {
            let (v, mx) = revolution_sums(pts, origin[0]);
            let xc = if v != 0.0 { mx / v } else { 0.0 };
            (v, [xc + origin[0], 0.0])
        }
    };
    Metrics {
        area_or_volume,
        centroid,
        extent: [xmax - xmin, if half { 2.0 * ymax } else { ymax - ymin }],
        d_xy,
        theta,
        front_x: xmax,
        rear_x: xmin,
        max_y: ymax,
    }
}

/// (D_xy, θ) of the equivalent ellipse of the central second moments.
fn ellipse(mxx: f64, myy: f64, mxy: f64) -> (f64, f64) {
    let mean = 0.5 * (mxx + myy);
    let rad = (0.25 * (mxx - myy) * (mxx - myy) + mxy * mxy).sqrt();
    let s1 = (mean + rad).max(0.0).sqrt();
    let s2 = (mean - rad).max(0.0).sqrt();
    let d = if s1 + s2 > 0.0 {
        (s1 - s2) / (s1 + s2)
    } else {
        0.0
    };
    (d, 0.5 * (2.0 * mxy).atan2(mxx - myy))
}

/// Enclosed area/volume (as in [`metrics`]) and its gradient with respect to each point.
fn value_and_gradient(m: &Membrane, measure: Measure) -> (f64, Vec<[f64; 2]>) {
    let pts = &m.points;
    let n = pts.len();
    let mut g = vec![[0.0; 2]; n];
    let mut val = 0.0;
    let x0 = pts.iter().map(|p| p[0]).sum::<f64>() / n.max(1) as f64;
    match measure {
        Measure::Planar => {
            let f = if m.topology == Topology::OpenHalf {
                2.0
            } else {
                1.0
            };
            for i in 0..n {
                let j = (i + 1) % n;
                let (xi, yi) = (pts[i][0] - x0, pts[i][1]);
                let (xj, yj) = (pts[j][0] - x0, pts[j][1]);
                val += 0.5 * f * (xi * yj - xj * yi);
                g[i][0] += 0.5 * f * yj;
                g[j][0] -= 0.5 * f * yi;
                g[i][1] -= 0.5 * f * xj;
                g[j][1] += 0.5 * f * xi;
            }
        }
        Measure::Axisymmetric => {
            let c = PI / 3.0;
            for i in 0..n {
                let j = (i + 1) % n;
                let (xi, ri) = (pts[i][0], pts[i][1]);
                let (xj, rj) = (pts[j][0], pts[j][1]);
                let s = ri * ri + ri * rj + rj * rj;
                let dx = xi - xj;
                val += c * dx * s;
                g[i][0] += c * s;
                g[j][0] -= c * s;
                g[i][1] += c * dx * (2.0 * ri + rj);
                g[j][1] += c * dx * (ri + 2.0 * rj);
            }
        }
    }
    (val, g)
}

/// Uniform normal shift that restores the target area/volume (`target` in the units of
/// [`Metrics::area_or_volume`]: whole capsule, mirrored or revolved).
///
/// With the outward point normals n_k frozen at entry, solves A(δ) = A(X + δ n) = target by
/// Newton: δ ← δ + (target − A)/(dA/dδ), dA/dδ = Σ_k ∇_k A · n_k, the exact derivative of the
/// polygon measure (to first order the perimeter — mirrored for OpenHalf — or the surface area
/// 2π∫r ds). X_k += δ n_k; the OpenHalf end points have n = ±x, so they move along x only and
/// stay on y = 0. At most 5 iterations, stopping when |target − A| < 1e-12 |target|. Returns
/// the total δ applied (m); 0 and no change for a non-positive or non-finite target.
pub fn conserve_volume(m: &mut Membrane, target: f64, measure: Measure) -> f64 {
    let weights = vec![1.0; m.points.len()];
    conserve_volume_weighted(m, target, measure, &weights)
}

/// The normal shift of [`conserve_volume`] distributed with weights w_k ∈ [0, 1]:
/// X_k += δ w_k n_k, dA/dδ = Σ_k w_k ∇_k A · n_k. Points with w_k = 0 (a membrane pressed
/// against a wall, see the wall contact term) are not moved; returns δ, the shift of
/// the points with w_k = 1, and changes nothing when every weight is zero.
pub fn conserve_volume_weighted(m: &mut Membrane, target: f64, measure: Measure, weights: &[f64]) -> f64 {
    if !(target.is_finite() && target > 0.0) || m.points.len() < 3 {
        return 0.0;
    }
    debug_assert_eq!(weights.len(), m.points.len());
    let normals: Vec<[f64; 2]> =
        m.point_normals().iter().zip(weights).map(|(n, w)| [w * n[0], w * n[1]]).collect();
    let mut total = 0.0;
    for _ in 0..5 {
        let (val, grad) = value_and_gradient(m, measure);
        let mismatch = target - val;
        if mismatch.abs() < 1e-12 * target {
            break;
        }
        let slope: f64 = grad
            .iter()
            .zip(&normals)
            .map(|(g, n)| g[0] * n[0] + g[1] * n[1])
            .sum();
        if !(slope.is_finite() && slope.abs() > 0.0) {
            break;
        }
        let delta = mismatch / slope;
        if !delta.is_finite() {
            break;
        }
        for (p, n) in m.points.iter_mut().zip(&normals) {
            p[0] += delta * n[0];
            p[1] += delta * n[1];
        }
        total += delta;
    }
    total
}

/// Signed minimum distance from the membrane points to the wall y = wall(x) (channel wall
/// H(x), or capillary wall R(x) with y = r): the film thickness h_min.
///
/// For each point P the true distance to the curve {(x, wall(x))} is found by minimising
/// d²(x) = (x − P_x)² + (wall(x) − P_y)²: the foot point lies within |x − P_x| ≤ g0 =
/// |wall(P_x) − P_y| (the vertical gap bounds the distance), so that window is sampled densely
/// (33 points) and the best sample refined by golden-section search on its two neighbouring
/// intervals (to ~1e-13 of the window). The result is negative for a point above the wall
/// (P_y > wall(P_x)). Points whose wall value is not finite are skipped; an empty membrane
/// gives +∞.
pub fn min_wall_gap(m: &Membrane, wall: impl Fn(f64) -> f64) -> f64 {
    const SAMPLES: usize = 33;
    const GOLDEN_ITERS: usize = 64;
    let mut best = f64::INFINITY;
    for p in &m.points {
        let w = wall(p[0]);
        if !w.is_finite() {
            continue;
        }
        let g0 = (w - p[1]).abs();
        let sign = if p[1] > w { -1.0 } else { 1.0 };
        let d2 = |x: f64| {
            let wx = wall(x);
            if wx.is_finite() {
                (x - p[0]) * (x - p[0]) + (wx - p[1]) * (wx - p[1])
            } else {
                f64::INFINITY
            }
        };
        let mut dmin2 = g0 * g0;
        if g0 > 0.0 {
            let h = 2.0 * g0 / (SAMPLES - 1) as f64;
            let xs = |k: usize| p[0] - g0 + h * k as f64;
            let (mut kb, mut vb) = (SAMPLES / 2, dmin2);
            for k in 0..SAMPLES {
                let v = d2(xs(k));
                if v < vb {
                    kb = k;
                    vb = v;
                }
            }
            let (mut lo, mut hi) = (xs(kb.saturating_sub(1)), xs((kb + 1).min(SAMPLES - 1)));
            let r = 0.5 * (5f64.sqrt() - 1.0);
            let (mut c, mut d) = (hi - r * (hi - lo), lo + r * (hi - lo));
            let (mut fc, mut fd) = (d2(c), d2(d));
            for _ in 0..GOLDEN_ITERS {
                if fc < fd {
                    hi = d;
                    d = c;
                    fd = fc;
                    c = hi - r * (hi - lo);
                    fc = d2(c);
                } else {
                    lo = c;
                    c = d;
                    fc = fd;
                    d = lo + r * (hi - lo);
                    fd = d2(d);
                }
            }
            dmin2 = vb.min(fc).min(fd);
        }
        best = best.min(sign * dmin2.sqrt());
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ellipse_membrane(
        topo: Topology,
        c: [f64; 2],
        a: f64,
        b: f64,
        rot: f64,
        n: usize,
    ) -> Membrane {
        let mut m = Membrane::circle(topo, [0.0, 0.0], 1.0, 0.0, n);
        let (cs, sn) = (rot.cos(), rot.sin());
        for p in m.points.iter_mut() {
            let (x, y) = (a * p[0], b * p[1]);
            *p = [c[0] + cs * x - sn * y, c[1] + sn * x + cs * y];
        }
        m
    }

    #[test]
    fn circle_area_centroid_and_zero_deformation() {
        let a = 3.5e-4;
        let c = Membrane::circle(Topology::Closed, [1e-3, 2e-4], a, 0.1, 200);
        let mt = metrics(&c, Measure::Planar);
        let exact = PI * a * a;
        // polygon area: n/2 sin(2π/n) a² = π a² (1 − O(1/n²))
        let poly = 100.0 * (2.0 * PI / 200.0).sin() * a * a;
        assert!((mt.area_or_volume - poly).abs() < 1e-12 * exact);
        assert!((mt.area_or_volume - exact).abs() < 1e-3 * exact);
        assert!((mt.centroid[0] - 1e-3).abs() < 1e-15 && (mt.centroid[1] - 2e-4).abs() < 1e-15);
        assert!(mt.d_xy < 1e-9, "D = {}", mt.d_xy);
        assert!(
            (mt.extent[0] - 2.0 * a).abs() < 1e-12 && (mt.extent[1] - 2.0 * a).abs() < 1e-6 * a
        );

        let h = Membrane::circle(Topology::OpenHalf, [0.45e-3, 0.0], a, 0.1, 201);
        let mh = metrics(&h, Measure::Planar);
        assert!((mh.area_or_volume - exact).abs() < 1e-3 * exact);
        assert!((mh.centroid[0] - 0.45e-3).abs() < 1e-15 && mh.centroid[1] == 0.0);
        assert!(mh.d_xy < 1e-9);
        assert!((mh.extent[1] - 2.0 * a).abs() < 1e-15 && (mh.max_y - a).abs() < 1e-15);
        assert!((mh.front_x - (0.45e-3 + a)).abs() < 1e-15);
        assert!((mh.rear_x - (0.45e-3 - a)).abs() < 1e-15);
    }

    #[test]
    fn ellipse_deformation_and_inclination() {
        let (a, b) = (1.5, 1.0);
        let dx = (a - b) / (a + b);
        for rot in [0.0, 0.3, -0.6, 1.2] {
            let m = ellipse_membrane(Topology::Closed, [0.2, -0.1], a, b, rot, 400);
            let mt = metrics(&m, Measure::Planar);
            assert!((mt.d_xy - dx).abs() < 1e-3, "rot {rot}: D = {}", mt.d_xy);
            assert!((mt.theta - rot).abs() < 1e-6, "rot {rot}: θ = {}", mt.theta);
            assert!((mt.area_or_volume - PI * a * b).abs() < 1e-3 * PI * a * b);
            assert!((mt.centroid[0] - 0.2).abs() < 1e-12 && (mt.centroid[1] + 0.1).abs() < 1e-12);
        }
        // mirrored half ellipses: θ = 0 when longer along x, π/2 when longer along y
        let m = ellipse_membrane(Topology::OpenHalf, [0.0, 0.0], a, b, 0.0, 301);
        let mt = metrics(&m, Measure::Planar);
        assert!((mt.d_xy - dx).abs() < 1e-3 && mt.theta == 0.0);
        let m = ellipse_membrane(Topology::OpenHalf, [0.0, 0.0], b, a, 0.0, 301);
        let mt = metrics(&m, Measure::Planar);
        assert!((mt.d_xy - dx).abs() < 1e-3 && (mt.theta - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn axisymmetric_volume_of_a_sphere() {
        let a = 2.0e-4;
        let m = Membrane::circle(Topology::OpenHalf, [1e-3, 0.0], a, 0.1, 201);
        let mt = metrics(&m, Measure::Axisymmetric);
        let exact = 4.0 / 3.0 * PI * a * a * a;
        assert!(
            (mt.area_or_volume - exact).abs() < 1e-3 * exact,
            "V = {}",
            mt.area_or_volume
        );
        assert!((mt.centroid[0] - 1e-3).abs() < 1e-15 && mt.centroid[1] == 0.0);
        // exact for a polygon of revolution: a cylinder x ∈ [0, 2], r = 1 (V = 2π, x_c = 1)
        let cyl = Membrane {
            topology: Topology::OpenHalf,
            points: vec![[2.0, 0.0], [2.0, 1.0], [0.0, 1.0], [0.0, 0.0]],
            ref_length: vec![1.0, 2.0, 1.0],
            ref_radius: vec![0.5, 1.0, 0.5],
        };
        let mc = metrics(&cyl, Measure::Axisymmetric);
        assert!((mc.area_or_volume - 2.0 * PI).abs() < 1e-14);
        assert!((mc.centroid[0] - 1.0).abs() < 1e-14);
        // cone: apex at x = 3, base r = 1 at x = 0 → V = π/3 · 3, x_c = 3/4
        let cone = Membrane {
            topology: Topology::OpenHalf,
            points: vec![[3.0, 0.0], [0.0, 1.0], [0.0, 0.0]],
            ref_length: vec![1.0, 1.0],
            ref_radius: vec![0.5, 0.5],
        };
        let mk = metrics(&cone, Measure::Axisymmetric);
        assert!((mk.area_or_volume - PI).abs() < 1e-14);
        assert!((mk.centroid[0] - 0.75).abs() < 1e-14);
    }

    #[test]
    fn conserve_volume_restores_area() {
        let a = 3.5e-4;
        for topo in [Topology::Closed, Topology::OpenHalf] {
            let mut m = Membrane::circle(topo, [0.45e-3, 0.0], a, 0.1, 240);
            let c = [0.45e-3, 0.0];
            for p in m.points.iter_mut() {
                let phi = (p[1] - c[1]).atan2(p[0] - c[0]);
                let r = a * (1.0 + 0.03 * (2.0 * phi).cos() + 0.01);
                *p = [c[0] + r * phi.cos(), c[1] + r * phi.sin()];
            }
            if topo == Topology::OpenHalf {
                let n = m.n_points();
                m.points[0][1] = 0.0;
                m.points[n - 1][1] = 0.0;
            }
            let target = PI * a * a;
            let before = metrics(&m, Measure::Planar);
            let perimeter = if topo == Topology::OpenHalf { 2.0 } else { 1.0 } * m.perimeter();
            let estimate = (target - before.area_or_volume) / perimeter;
            let delta = conserve_volume(&mut m, target, Measure::Planar);
            let after = metrics(&m, Measure::Planar);
            assert!(
                ((after.area_or_volume - target) / target).abs() < 1e-12,
                "{topo:?}"
            );
            assert!(delta < 0.0, "shrinking expected, δ = {delta}");
            assert!(
                (delta / estimate - 1.0).abs() < 0.02,
                "δ = {delta}, estimate {estimate}"
            );
            if topo == Topology::OpenHalf {
                assert_eq!(m.points[0][1], 0.0);
                assert_eq!(m.points.last().unwrap()[1], 0.0);
            }
        }
        // axisymmetric: a slightly deflated sphere grows back to 4/3 π a³
        let mut m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 0.99 * a, 0.0, 200);
        let target = 4.0 / 3.0 * PI * a * a * a;
        let delta = conserve_volume(&mut m, target, Measure::Axisymmetric);
        let v = metrics(&m, Measure::Axisymmetric).area_or_volume;
        assert!(((v - target) / target).abs() < 1e-12);
        assert!(
            delta > 0.0 && (delta / (0.01 * a) - 1.0).abs() < 0.01,
            "δ = {delta}"
        );
        assert_eq!(m.points[0][1], 0.0);
        assert_eq!(m.points.last().unwrap()[1], 0.0);
        // nothing to do
        assert_eq!(conserve_volume(&mut m, f64::NAN, Measure::Planar), 0.0);
    }

    #[test]
    fn weighted_correction_leaves_zero_weight_points_in_place() {
        let a = 1.0;
        let mut m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 0.99 * a, 0.0, 200);
        let target = 4.0 / 3.0 * PI * a * a * a;
        // hold the points of the upper quarter (a membrane pressed against a wall above)
        let w: Vec<f64> = m.points.iter().map(|p| if p[1] > 0.9 { 0.0 } else { 1.0 }).collect();
        let held: Vec<[f64; 2]> = m.points.iter().zip(&w).filter(|(_, &w)| w == 0.0).map(|(p, _)| *p).collect();
        assert!(held.len() > 10);
        let delta = conserve_volume_weighted(&mut m, target, Measure::Axisymmetric, &w);
        let v = metrics(&m, Measure::Axisymmetric).area_or_volume;
        assert!(((v - target) / target).abs() < 1e-12);
        let after: Vec<[f64; 2]> = m.points.iter().zip(&w).filter(|(_, &w)| w == 0.0).map(|(p, _)| *p).collect();
        assert_eq!(held, after);
        // the free membrane moves further than the uniform shift of the whole would
        assert!(delta > 0.0105 * a, "δ = {delta}");
        let mut none = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 0.99 * a, 0.0, 50);
        let before = none.points.clone();
        assert_eq!(conserve_volume_weighted(&mut none, target, Measure::Axisymmetric, &vec![0.0; 50]), 0.0);
        assert_eq!(none.points, before);
    }

    #[test]
    fn wall_gap_flat_tilted_and_curved() {
        let (a, cy, hw) = (0.2, 0.1, 0.5);
        let m = Membrane::circle(Topology::OpenHalf, [0.3, cy], a, 0.0, 101);
        let gap = min_wall_gap(&m, |_| hw);
        assert!((gap - (hw - (cy + a))).abs() < 1e-14, "gap {gap}");
        // tilted line y = H + s x: exact point-to-line distance
        let s = 0.7;
        let gap = min_wall_gap(&m, |x| hw + s * x);
        let exact = m
            .points
            .iter()
            .map(|p| (hw + s * p[0] - p[1]) / (1.0 + s * s).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!((gap - exact).abs() < 1e-12, "{gap} vs {exact}");
        // cosine constriction: compare with brute-force dense sampling
        let wall = |x: f64| 0.5 - 0.15 * (1.0 + (2.0 * PI * x / 1.0).cos());
        let m = Membrane::circle(Topology::OpenHalf, [0.1, 0.0], 0.15, 0.0, 61);
        let gap = min_wall_gap(&m, wall);
        let mut brute = f64::INFINITY;
        for p in &m.points {
            for k in 0..=200_000 {
                let x = -1.0 + 2.0 * k as f64 / 200_000.0;
                brute = brute.min((x - p[0]).hypot(wall(x) - p[1]));
            }
        }
        assert!(
            gap <= brute + 1e-12 && (gap - brute).abs() < 1e-8,
            "{gap} vs {brute}"
        );
        // a point through the wall gives a negative gap
        let gap = min_wall_gap(&m, |_| 0.1);
        assert!((gap - (0.1 - 0.15)).abs() < 1e-14);
    }
}

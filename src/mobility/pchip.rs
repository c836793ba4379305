//! Monotone piecewise-cubic Hermite interpolation (Fritsch–Carlson PCHIP), with the node slopes
//! of scipy's `PchipInterpolator`, and plain piecewise-linear interpolation.
//!
//! On nodes x_0 < … < x_{n−1} with values y_k, let h_k = x_{k+1} − x_k and
//! δ_k = (y_{k+1} − y_k)/h_k. The slope d_k at an interior node is 0 where δ_{k−1} and δ_k differ
//! in sign or either is 0, and otherwise the weighted harmonic mean
//!
//!   (w_1 + w_2)/d_k = w_1/δ_{k−1} + w_2/δ_k,  w_1 = 2h_k + h_{k−1},  w_2 = h_k + 2h_{k−1}.
//!
//! The end slopes are the one-sided three-point estimate
//! d_0 = ((2h_0 + h_1)δ_0 − h_0 δ_1)/(h_0 + h_1), set to 0 when its sign differs from δ_0's, and
//! to 3δ_0 when δ_0 and δ_1 differ in sign and |d_0| > 3|δ_0| (mirrored at the right end). Two
//! nodes give the straight line (d_0 = d_1 = δ_0), one node the constant. Between nodes the
//! interpolant is the cubic Hermite polynomial of (y_k, d_k), (y_{k+1}, d_{k+1}); it is monotone
//! on every interval where the data are, and it never leaves [min(y_k, y_{k+1}), max(…)] there.

/// A PCHIP interpolant through (x_k, y_k), x strictly increasing.
#[derive(Debug, Clone)]
pub struct Pchip {
    x: Vec<f64>,
    y: Vec<f64>,
    d: Vec<f64>,
}

impl Pchip {
    /// The interpolant of `y` on the strictly increasing nodes `x` (at least one node).
    ///
    /// Panics when `x` is empty, the lengths differ or `x` is not strictly increasing: callers
    /// build the nodes from a validated grid.
    pub fn new(x: &[f64], y: &[f64]) -> Pchip {
        assert!(!x.is_empty() && x.len() == y.len(), "pchip: {} nodes, {} values", x.len(), y.len());
        assert!(x.windows(2).all(|w| w[0] < w[1]), "pchip: nodes not strictly increasing: {x:?}");
        Pchip { x: x.to_vec(), y: y.to_vec(), d: slopes(x, y) }
    }

    /// The node slopes d_k.
    pub fn slopes(&self) -> &[f64] {
        &self.d
    }

    /// The interpolant at `t`; outside [x_0, x_{n−1}] the end cubic is extended (callers refuse
    /// such queries before). At a node it returns the node value exactly.
    pub fn eval(&self, t: f64) -> f64 {
        let n = self.x.len();
        if n == 1 {
            return self.y[0];
        }
        let k = interval(&self.x, t);
        if t == self.x[k] {
            return self.y[k];
        }
        if t == self.x[k + 1] {
            return self.y[k + 1];
        }
        hermite(self.x[k], self.x[k + 1], self.y[k], self.y[k + 1], self.d[k], self.d[k + 1], t)
    }
}

/// The index k of the interval [x_k, x_{k+1}] that holds `t` (the first or last interval for a
/// `t` outside); `x` has at least two nodes.
fn interval(x: &[f64], t: f64) -> usize {
    let n = x.len();
    // the number of nodes ≤ t, less one, clamped to 0..=n−2
    let above = x.partition_point(|&xk| xk <= t);
    above.saturating_sub(1).min(n - 2)
}

/// The cubic Hermite polynomial on [x0, x1] with values y0, y1 and slopes d0, d1, at `t`:
/// with h = x1 − x0 and s = (t − x0)/h,
/// p = (2s³ − 3s² + 1) y0 + (s³ − 2s² + s) h d0 + (−2s³ + 3s²) y1 + (s³ − s²) h d1.
pub fn hermite(x0: f64, x1: f64, y0: f64, y1: f64, d0: f64, d1: f64, t: f64) -> f64 {
    let h = x1 - x0;
    let s = (t - x0) / h;
    let (s2, s3) = (s * s, s * s * s);
    (2.0 * s3 - 3.0 * s2 + 1.0) * y0 + (s3 - 2.0 * s2 + s) * h * d0 + (-2.0 * s3 + 3.0 * s2) * y1 + (s3 - s2) * h * d1
}

/// The PCHIP node slopes (see the module documentation).
pub fn slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n == 1 {
        return vec![0.0];
    }
    let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let m: Vec<f64> = (0..n - 1).map(|k| (y[k + 1] - y[k]) / h[k]).collect();
    if n == 2 {
        return vec![m[0], m[0]];
    }
    let mut d = vec![0.0; n];
    for k in 1..n - 1 {
        d[k] = interior_slope(h[k - 1], h[k], m[k - 1], m[k]);
    }
    d[0] = end_slope(h[0], h[1], m[0], m[1]);
    d[n - 1] = end_slope(h[n - 2], h[n - 3], m[n - 2], m[n - 3]);
    d
}

/// The slope at an interior node between intervals of widths `h0` (left) and `h1` (right) and
/// secants `m0`, `m1`: 0 unless both secants are non-zero and of one sign, else the weighted
/// harmonic mean (w_1 + w_2)/(w_1/m0 + w_2/m1), w_1 = 2h1 + h0, w_2 = h1 + 2h0.
fn interior_slope(h0: f64, h1: f64, m0: f64, m1: f64) -> f64 {
    if m0 == 0.0 || m1 == 0.0 || (m0 > 0.0) != (m1 > 0.0) {
        return 0.0;
    }
    let (w1, w2) = (2.0 * h1 + h0, h1 + 2.0 * h0);
    (w1 + w2) / (w1 / m0 + w2 / m1)
}

/// The end slope from the end interval (`h0`, secant `m0`) and its neighbour (`h1`, `m1`):
/// d = ((2h0 + h1) m0 − h0 m1)/(h0 + h1); 0 if sign(d) ≠ sign(m0); 3 m0 if sign(m0) ≠ sign(m1)
/// and |d| > 3|m0|.
fn end_slope(h0: f64, h1: f64, m0: f64, m1: f64) -> f64 {
    let d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1);
    if sign(d) != sign(m0) {
        0.0
    } else if sign(m0) != sign(m1) && d.abs() > 3.0 * m0.abs() {
        3.0 * m0
    } else {
        d
    }
}

/// −1, 0 or 1 (numpy's `sign`).
fn sign(v: f64) -> i8 {
    if v > 0.0 {
        1
    } else if v < 0.0 {
        -1
    } else {
        0
    }
}

/// Piecewise-linear interpolation of (x_k, y_k) at `t` (x strictly increasing, at least one
/// node; the end segments extended outside): y_k + (y_{k+1} − y_k)(t − x_k)/h_k.
pub fn linear(x: &[f64], y: &[f64], t: f64) -> f64 {
    if x.len() == 1 {
        return y[0];
    }
    let k = interval(x, t);
    if t == x[k] {
        return y[k];
    }
    if t == x[k + 1] {
        return y[k + 1];
    }
    let s = (t - x[k]) / (x[k + 1] - x[k]);
    y[k] + s * (y[k + 1] - y[k])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1.0)
    }

    #[test]
    fn pchip_reproduces_a_linear_function() {
        let x = [-5.3, -4.6, -3.5, -2.3, -1.2, 0.0];
        let y: Vec<f64> = x.iter().map(|t| 0.7 - 0.25 * t).collect();
        let p = Pchip::new(&x, &y);
        for d in p.slopes() {
            assert!(close(*d, -0.25, 1e-14), "slope {d}");
        }
        for k in 0..=200 {
            let t = -5.3 + 5.3 * k as f64 / 200.0;
            assert!(close(p.eval(t), 0.7 - 0.25 * t, 1e-14), "at {t}: {}", p.eval(t));
        }
    }

    #[test]
    fn pchip_returns_node_values() {
        let (x, y) = ([0.0, 1.0, 2.0, 3.5], [0.3, 0.1, 0.7, 0.65]);
        let p = Pchip::new(&x, &y);
        for k in 0..x.len() {
            assert_eq!(p.eval(x[k]), y[k]);
        }
    }

    #[test]
    fn pchip_is_monotone_on_monotone_data() {
        let x = [0.0, 0.2, 1.0, 1.1, 3.0, 4.0, 7.0];
        let y = [0.1, 0.15, 0.6, 0.61, 0.9, 0.95, 1.4];
        let p = Pchip::new(&x, &y);
        let mut prev = p.eval(0.0);
        for k in 1..=7000 {
            let v = p.eval(7.0 * k as f64 / 7000.0);
            assert!(v >= prev, "not monotone at step {k}: {v} < {prev}");
            prev = v;
        }
        assert_eq!(prev, 1.4);
    }

    #[test]
    fn pchip_does_not_overshoot_a_step() {
        let x = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        let p = Pchip::new(&x, &y);
        for k in 0..=5000 {
            let t = 5.0 * k as f64 / 5000.0;
            let v = p.eval(t);
            assert!((0.0..=1.0).contains(&v), "overshoot at {t}: {v}");
            if t <= 2.0 {
                assert_eq!(v, 0.0, "flat part moved at {t}");
            }
            if t >= 3.0 {
                assert_eq!(v, 1.0, "flat part moved at {t}");
            }
        }
    }

    /// Expected values from scipy 1.17.1 (the project's `.venv`):
    /// `PchipInterpolator(x, y)(q)` and `PchipInterpolator(x, y).derivative()(x)`.
    #[test]
    fn pchip_matches_scipy() {
        let x = [0.0, 1.0, 2.0, 3.5, 4.0, 6.0];
        let y = [0.0, 0.1, 2.1, 1.0, 1.0, 4.0];
        let q = [0.25, 0.5, 1.5, 1.9, 2.7, 3.75, 4.5, 5.5, 6.0];
        let want = [
            0.006696428571428573, 0.026190476190476195, 1.1238095238095238, 2.045714285714285,
            1.6049185185185184, 1.0, 1.2156250000000002, 2.771875, 4.0,
        ];
        let want_d = [0.0, 0.19047619047619047, 0.0, 0.0, 0.0, 2.7];
        check_against(&x, &y, &q, &want, &want_d);
        // the 3δ limit of the end slope (δ_0 = 1, δ_1 = −10: d_0 = 6.5 → 3)
        let (x2, y2) = ([0.0, 1.0, 2.0], [0.0, 1.0, -9.0]);
        let q2 = [0.3, 0.5, 1.2, 1.8];
        let want2 = [0.6569999999999999, 0.875, 0.45600000000000024, -5.976000000000001];
        check_against(&x2, &y2, &q2, &want2, &[3.0, 0.0, -15.5]);
    }

    fn check_against(x: &[f64], y: &[f64], q: &[f64], want: &[f64], want_d: &[f64]) {
        let p = Pchip::new(x, y);
        for (d, w) in p.slopes().iter().zip(want_d) {
            assert!(close(*d, *w, 1e-13), "slope {d} vs scipy {w}");
        }
        for (t, w) in q.iter().zip(want) {
            assert!(close(p.eval(*t), *w, 1e-13), "at {t}: {} vs scipy {w}", p.eval(*t));
        }
    }

    #[test]
    fn linear_interpolates_and_hits_nodes() {
        let (x, y) = ([0.0, 1.0, 3.0], [1.0, 3.0, 2.0]);
        assert_eq!(linear(&x, &y, 0.5), 2.0);
        assert_eq!(linear(&x, &y, 2.0), 2.5);
        assert_eq!(linear(&x, &y, 3.0), 2.0);
        assert_eq!(linear(&[2.0], &[5.0], 2.0), 5.0);
    }
}

//! The first self-crossing of a membrane polyline in expected O(n log n).
//!
//! Segment e joins points e and e + 1 (for a closed curve the last one joins n − 1 and 0).
//! Two segments [a, b] and [c, d] cross when each separates the other's end points strictly:
//!
//! o(c, d, a) · o(c, d, b) < 0  and  o(a, b, c) · o(a, b, d) < 0,
//! o(p, q, r) = (q − p) × (r − p),
//!
//! so touching end points and collinear overlaps do not count. Neighbouring segments
//! (j = i + 1, and the pair (0, n − 1) of a closed curve) share a point and are never tested.
//!
//! **Binning.** A crossing point lies in the bounding boxes of both segments, so two crossing
//! segments share a cell of any uniform grid into which every segment is entered for each cell
//! its bounding box overlaps (the cell index ⌊(x − x_0)/h⌋ is monotone in x, also in floating
//! point). With h ≈ the mean segment length a cell holds O(1) segments of a smooth curve, so
//! the candidate pairs are O(n); the (cell, segment) entries are sorted, O(n log n). Should
//! long segments make the entries exceed 8 n + 64, h is doubled until they do not.

/// Strict crossing of segments [a, b] and [c, d] (the test `CapsuleStage` has always used).
fn crosses(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let o = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
    let (d1, d2, d3, d4) = (o(c, d, a), o(c, d, b), o(a, b, c), o(a, b, d));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

/// The segments of the polyline as end-point pairs.
fn segments(points: &[[f64; 2]], closed: bool) -> Vec<([f64; 2], [f64; 2])> {
    let n = points.len();
    let ns = if closed { n } else { n.saturating_sub(1) };
    (0..ns).map(|e| (points[e], points[(e + 1) % n])).collect()
}

/// Whether segments i < j may be tested (not neighbours along the curve).
fn testable(i: usize, j: usize, n_segments: usize, closed: bool) -> bool {
    j >= i + 2 && !(closed && i == 0 && j + 1 == n_segments)
}

/// The first pair (i, j), i < j, of non-adjacent segments that cross — smallest i, then
/// smallest j — or None. `closed`: the last point connects back to the first.
pub fn first_crossing(points: &[[f64; 2]], closed: bool) -> Option<(usize, usize)> {
    let seg = segments(points, closed);
    let ns = seg.len();
    if ns < 3 {
        return None;
    }
    let finite = |s: &([f64; 2], [f64; 2])| s.0.iter().chain(&s.1).all(|v| v.is_finite());
    let mut lo = [f64::INFINITY; 2];
    let mut total = 0.0;
    for s in seg.iter().filter(|s| finite(s)) {
        for c in 0..2 {
            lo[c] = lo[c].min(s.0[c]).min(s.1[c]);
        }
        total += ((s.1[0] - s.0[0]).powi(2) + (s.1[1] - s.0[1]).powi(2)).sqrt();
    }
    let mut h = total / ns as f64;
    // a zero-length polyline has no proper crossing; a NaN segment crosses nothing
    if !(h > 0.0) || !h.is_finite() {
        return None;
    }
    // (saturating float-to-integer casts can only merge cells, never separate them)
    let cell = |x: f64, c: usize, h: f64| ((x - lo[c]) / h).floor() as u64;
    let range = |s: &([f64; 2], [f64; 2]), c: usize, h: f64| (cell(s.0[c].min(s.1[c]), c, h), cell(s.0[c].max(s.1[c]), c, h));
    let entries = |h: f64| -> u64 {
        seg.iter().filter(|s| finite(s)).map(|s| {
            let ((x0, x1), (y0, y1)) = (range(s, 0, h), range(s, 1, h));
            (x1 - x0).saturating_add(1).saturating_mul((y1 - y0).saturating_add(1))
        }).fold(0u64, |a, b| a.saturating_add(b))
    };
    while entries(h) > 8 * ns as u64 + 64 {
        h *= 2.0;
    }
    let mut bins: Vec<((u64, u64), usize)> = Vec::with_capacity(2 * ns);
    for (e, s) in seg.iter().enumerate().filter(|(_, s)| finite(s)) {
        let ((x0, x1), (y0, y1)) = (range(s, 0, h), range(s, 1, h));
        for ix in x0..=x1 {
            for iy in y0..=y1 {
                bins.push(((ix, iy), e));
            }
        }
    }
    bins.sort_unstable();
    let mut best: Option<(usize, usize)> = None;
    let mut start = 0;
    while start < bins.len() {
        let end = start + bins[start..].iter().take_while(|b| b.0 == bins[start].0).count();
        for (k, &(_, i)) in bins[start..end].iter().enumerate() {
            for &(_, j) in &bins[start + k + 1..end] {
                // entries of a cell are sorted by segment, so i < j
                if testable(i, j, ns, closed) && best.map_or(true, |b| (i, j) < b) && crosses(seg[i].0, seg[i].1, seg[j].0, seg[j].1) {
                    best = Some((i, j));
                }
            }
        }
        start = end;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The all-pairs search `CapsuleStage::first_crossing` did (with its x-extent filter).
    fn brute_force(points: &[[f64; 2]], closed: bool) -> Option<(usize, usize)> {
        let seg = segments(points, closed);
        let n = seg.len();
        for i in 0..n {
            let (a, b) = seg[i];
            let (xmin, xmax) = (a[0].min(b[0]), a[0].max(b[0]));
            for (j, &(c, d)) in seg.iter().enumerate().skip(i + 2) {
                if closed && i == 0 && j == n - 1 {
                    continue;
                }
                if c[0].max(d[0]) < xmin || c[0].min(d[0]) > xmax {
                    continue;
                }
                if crosses(a, b, c, d) {
                    return Some((i, j));
                }
            }
        }
        None
    }

    use crate::fem::testutil::Rng;

    /// A wiggly curve r(φ) = 1 + Σ_k a_k sin(k φ + φ_k) (closed: φ ∈ [0, 2π); open: the
    /// upper half φ ∈ [0, π]) with `amp` setting how far it folds over, plus point noise.
    fn wiggly(rng: &mut Rng, n: usize, closed: bool, amp: f64, noise: f64) -> Vec<[f64; 2]> {
        let modes: Vec<(f64, f64, f64)> = (1..8).map(|k| (k as f64, amp * rng.next() / k as f64, 3.0 * rng.next())).collect();
        let span = if closed { 2.0 * std::f64::consts::PI / n as f64 } else { std::f64::consts::PI / (n - 1) as f64 };
        let twist = 2.0 * amp * rng.next();
        (0..n)
            .map(|i| {
                let phi = span * i as f64;
                let r = 1.0 + modes.iter().map(|(k, a, p)| a * (k * phi + p).sin()).sum::<f64>();
                let th = phi + twist * (3.0 * phi).sin();
                [r * th.cos() + noise * rng.next(), r * th.sin() + noise * rng.next()]
            })
            .collect()
    }

    /// Equal to the brute force on random curves, many with crossings (large amplitudes,
    /// grid-scale zig-zags from the noise) and many without; both kinds must occur.
    #[test]
    fn matches_brute_force_on_random_curves() {
        let mut rng = Rng(2024);
        let (mut with, mut without) = (0, 0);
        for trial in 0..600 {
            let closed = trial % 2 == 0;
            let n = [5, 12, 40, 150, 400][trial % 5];
            let amp = [0.05, 0.3, 0.8, 1.5][(trial / 5) % 4];
            let noise = [0.0, 0.002, 0.03][(trial / 20) % 3];
            let pts = wiggly(&mut rng, n, closed, amp, noise);
            let fast = first_crossing(&pts, closed);
            assert_eq!(fast, brute_force(&pts, closed), "trial {trial}: n={n} closed={closed} amp={amp} noise={noise}");
            if fast.is_some() {
                with += 1;
            } else {
                without += 1;
            }
        }
        assert!(with > 100 && without > 100, "{with} curves with crossings, {without} without");
    }

    /// Random walks: many crossings at once; the first (smallest i, then j) is reported.
    #[test]
    fn random_walks_report_the_first_pair() {
        let mut rng = Rng(77);
        for trial in 0..200 {
            let n = 3 + trial % 60;
            let mut p = [0.0, 0.0];
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|_| {
                    p = [p[0] + rng.next(), p[1] + rng.next()];
                    p
                })
                .collect();
            for closed in [false, true] {
                assert_eq!(first_crossing(&pts, closed), brute_force(&pts, closed), "trial {trial} closed={closed}");
            }
        }
    }

    /// A figure eight crosses once, between segments 31 and 63 through the origin; a
    /// long segment (over many cells) is still found; the closing pair (0, n − 1) of a closed
    /// curve and neighbours never count; NaN points cross nothing.
    #[test]
    fn known_cases() {
        let n = 64;
        let eight: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let t = 2.0 * std::f64::consts::PI * (i as f64 + 0.5) / n as f64;
                [t.sin(), t.sin() * t.cos()]
            })
            .collect();
        assert_eq!(first_crossing(&eight, true), Some((31, 63)));
        assert_eq!(brute_force(&eight, true), Some((31, 63)));
        // a square with one long diagonal chord back across it
        let mut pts: Vec<[f64; 2]> = (0..100).map(|i| [i as f64 * 0.01, 0.0]).collect();
        pts.extend((0..100).map(|i| [1.0, i as f64 * 0.01]));
        pts.push([0.5, -0.5]);
        assert_eq!(first_crossing(&pts, false), brute_force(&pts, false));
        assert!(first_crossing(&pts, false).is_some());
        let tri = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        assert_eq!(first_crossing(&tri, true), None);
        let mut nan = eight.clone();
        nan[15] = [f64::NAN, 0.0];
        nan[16] = [f64::NAN, 0.0];
        assert_eq!(first_crossing(&nan, true), brute_force(&nan, true));
        assert_eq!(first_crossing(&[[0.0, 0.0]; 10], false), None);
    }
}

//! The dynamic membrane grid (SPEC §3): long segments are split, very short ones merged, and
//! the unstressed reference length and radius travel with them so that no spurious stress
//! appears.
//!
//! **Split.** A segment of current length ℓ > ℓ_max is cut into k = ⌈ℓ/ℓ_max⌉ equal pieces
//! (k = 2, the midpoint split, whenever ℓ_max < ℓ ≤ 2ℓ_max; k is capped at
//! [`MAX_PIECES`]). Each piece gets the reference length L_ref/k, so λ1 = (ℓ/k)/(L_ref/k) is
//! unchanged. Its reference radius is taken from the reference state obtained by linearly
//! interpolating the segment's own reference geometry: the reference segment is the current
//! one scaled about the axis by 1/λ2 (λ2 = r_mid/r_ref), i.e. r_ref,j = r_j/λ2 with r_j the
//! current radius of the piece's midpoint. Hence λ2 = r_j/r_ref,j is unchanged as well and the
//! tensions T1, T2 of every piece equal those of the original segment. (Where the radial
//! scaling is undefined — a segment of a closed curve crossing y = 0, where λ2 has
//! no meaning — the reference radius is interpolated with slope 1/λ1 instead:
//! r_ref,j = r_ref + (r_j − r_mid)/λ1.)
//!
//! **Merge.** A segment shorter than ℓ_min is merged with its shorter neighbour by removing
//! their shared point: the merged reference length is the sum L_a + L_b and the reference
//! radius the reference-length-weighted mean (L_a r_a + L_b r_b)/(L_a + L_b). The end points
//! of an OpenHalf membrane (front and rear, on y = 0) are never removed, and no membrane is
//! merged below [`MIN_POINTS`] points. Merging is done first, splitting second, so that after
//! a call every segment satisfies ℓ ≤ ℓ_max (a split never creates a piece shorter than
//! ℓ_max/2, above any sensible ℓ_min).

use super::curve::{dist, Membrane, Topology, MIN_POINTS};

/// Most pieces one segment is split into in a single call.
pub const MAX_PIECES: usize = 64;

/// Constant thresholds for [`remesh_uniform`].
#[derive(Clone, Copy, Debug)]
pub struct RemeshParams {
    /// Split segments longer than this (m).
    pub max_length: f64,
    /// Merge segments shorter than this (m) with their shorter neighbour.
    pub min_length: f64,
}

/// What one remesh call did.
#[derive(Clone, Copy, Debug, Default)]
pub struct RemeshReport {
    pub split: usize,
    pub merged: usize,
}

/// Remesh with a local maximum length: a segment with midpoint X and unit tangent t is split
/// if longer than `max_length(X, t)` and merged if shorter than `min_fraction × max_length(X, t)`.
/// `split` counts the segments that were split, `merged` the points removed. Non-finite or
/// non-positive thresholds disable splitting there.
pub fn remesh(
    m: &mut Membrane,
    max_length: impl Fn([f64; 2], [f64; 2]) -> f64,
    min_fraction: f64,
) -> RemeshReport {
    remesh_with(m, |x, t| {
        let l = max_length(x, t);
        (l, min_fraction * l)
    })
}

/// Remesh with constant thresholds (`p.max_length`, `p.min_length`).
pub fn remesh_uniform(m: &mut Membrane, p: &RemeshParams) -> RemeshReport {
    remesh_with(m, |_, _| (p.max_length, p.min_length))
}

fn remesh_with(m: &mut Membrane, thresholds: impl Fn([f64; 2], [f64; 2]) -> (f64, f64)) -> RemeshReport {
    debug_assert_eq!(m.ref_length.len(), m.n_segments());
    debug_assert_eq!(m.ref_radius.len(), m.n_segments());
    let merged = merge_short(m, &thresholds);
    let split = split_long(m, &thresholds);
    RemeshReport { split, merged }
}

fn merge_short(m: &mut Membrane, thresholds: &impl Fn([f64; 2], [f64; 2]) -> (f64, f64)) -> usize {
    let mut merged = 0;
    let mut e = 0;
    while e < m.n_segments() && m.n_points() > MIN_POINTS {
        let len = m.length(e);
        let (_, lmin) = thresholds(m.midpoint(e), m.tangent(e));
        // NaN-safe: a NaN length or threshold never merges
        let short = len < lmin;
        if !short {
            e += 1;
            continue;
        }
        let ns = m.n_segments();
        let (prev, next) = match m.topology {
            Topology::OpenHalf => (
                e.checked_sub(1),
                if e + 1 < ns { Some(e + 1) } else { None },
            ),
            Topology::Closed => (Some((e + ns - 1) % ns), Some((e + 1) % ns)),
        };
        // `first` is the segment of the pair (first, first+1) whose shared point goes.
        let first = match (prev, next) {
            (Some(p), Some(q)) => {
                if m.length(p) <= m.length(q) {
                    p
                } else {
                    e
                }
            }
            (Some(p), None) => p,
            (None, Some(_)) => e,
            (None, None) => break,
        };
        e = merge_pair(m, first);
        merged += 1;
    }
    merged
}

/// Merge segment `s` with the following one by removing their shared point; returns the index
/// of the merged segment in the new numbering.
fn merge_pair(m: &mut Membrane, s: usize) -> usize {
    let ns = m.n_segments();
    let t = (s + 1) % ns;
    let shared = (s + 1) % m.n_points();
    debug_assert!(
        m.topology == Topology::Closed || (shared != 0 && shared + 1 != m.n_points()),
        "an OpenHalf end point must never be removed"
    );
    let (la, lb) = (m.ref_length[s], m.ref_length[t]);
    let (ra, rb) = (m.ref_radius[s], m.ref_radius[t]);
    let l = la + lb;
    m.ref_length[s] = l;
    m.ref_radius[s] = if l > 0.0 {
        (la * ra + lb * rb) / l
    } else {
        0.5 * (ra + rb)
    };
    m.ref_length.remove(t);
    m.ref_radius.remove(t);
    m.points.remove(shared);
    if t < s {
        s - 1
    } else {
        s
    }
}

fn split_long(m: &mut Membrane, thresholds: &impl Fn([f64; 2], [f64; 2]) -> (f64, f64)) -> usize {
    let ns = m.n_segments();
    let mut split = 0;
    let mut points = Vec::with_capacity(m.n_points() + 8);
    let mut ref_length = Vec::with_capacity(ns + 8);
    let mut ref_radius = Vec::with_capacity(ns + 8);
    for e in 0..ns {
        let (a, b) = m.segment(e);
        let (pa, pb) = (m.points[a], m.points[b]);
        let len = dist(pa, pb);
        let (lmax, _) = thresholds(m.midpoint(e), m.tangent(e));
        let k = if lmax.is_finite() && lmax > 0.0 && len > lmax {
            ((len / lmax).ceil() as usize).clamp(2, MAX_PIECES)
        } else {
            1
        };
        points.push(pa);
        let (l0, r0) = (m.ref_length[e], m.ref_radius[e]);
        if k == 1 {
            ref_length.push(l0);
            ref_radius.push(r0);
            continue;
        }
        split += 1;
        let kf = k as f64;
        for j in 1..k {
            let s = j as f64 / kf;
            points.push([pa[0] + s * (pb[0] - pa[0]), pa[1] + s * (pb[1] - pa[1])]);
        }
        let r_mid = 0.5 * (pa[1] + pb[1]);
        let radial = pa[1] * pb[1] >= 0.0 && r0 * r_mid > 0.0;
        let lambda1 = if l0 > 0.0 { len / l0 } else { 1.0 };
        for j in 0..k {
            let r_j = pa[1] + (j as f64 + 0.5) / kf * (pb[1] - pa[1]);
            ref_length.push(l0 / kf);
            ref_radius.push(if radial {
                r_j * (r0 / r_mid)
            } else {
                r0 + (r_j - r_mid) / lambda1
            });
        }
    }
    if m.topology == Topology::OpenHalf {
        if let Some(&last) = m.points.last() {
            points.push(last);
        }
    }
    if split > 0 {
        m.points = points;
        m.ref_length = ref_length;
        m.ref_radius = ref_radius;
    }
    split
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stretched_membrane(topo: Topology) -> Membrane {
        // an ellipse-like, non-uniformly stretched capsule
        let mut m = Membrane::circle(topo, [0.0, 0.0], 1.0, 0.1, 33);
        for p in m.points.iter_mut() {
            p[0] *= 1.3;
            p[1] *= 0.8 + 0.1 * p[0];
        }
        m
    }

    #[test]
    fn split_preserves_stretches() {
        for topo in [Topology::OpenHalf, Topology::Closed] {
            let mut m = stretched_membrane(topo);
            let l1 = m.stretch();
            let l2 = m.hoop_stretch();
            let lens = m.lengths();
            let n0 = m.n_segments();
            // split every segment once (threshold just below each length) and the first into 3
            let lmax = lens.iter().cloned().fold(f64::INFINITY, f64::min) * 0.99;
            let first_mid = m.midpoint(0);
            let rep = remesh(
                &mut m,
                |x, _| if x == first_mid { lens[0] / 2.5 } else { lmax },
                0.0,
            );
            assert!(rep.split > 0 && rep.merged == 0);
            let l1n = m.stretch();
            let l2n = m.hoop_stretch();
            assert_eq!(m.ref_length.len(), m.n_segments());
            // map each new segment back to its parent by walking the pieces
            let mut parent = Vec::new();
            let mut e_old = 0;
            let mut acc = 0.0;
            for e in 0..m.n_segments() {
                parent.push(e_old);
                acc += m.length(e);
                if (acc - lens[e_old]).abs() < 1e-12 {
                    e_old += 1;
                    acc = 0.0;
                }
            }
            assert_eq!(e_old, n0, "{topo:?}: pieces do not tile the old segments");
            for e in 0..m.n_segments() {
                let p = parent[e];
                assert!(
                    (l1n[e] - l1[p]).abs() < 1e-12,
                    "{topo:?} λ1 {} vs {}",
                    l1n[e],
                    l1[p]
                );
                if topo == Topology::OpenHalf {
                    assert!((l2n[e] - l2[p]).abs() < 1e-12, "λ2 {} vs {}", l2n[e], l2[p]);
                }
            }
            if topo == Topology::OpenHalf {
                assert_eq!(m.points[0][1], 0.0);
                assert_eq!(m.points.last().unwrap()[1], 0.0);
            }
        }
    }

    #[test]
    fn split_midpoint_exact_values() {
        let mut m = Membrane {
            topology: Topology::OpenHalf,
            points: vec![[2.0, 0.0], [1.0, 1.0], [0.0, 0.0]],
            ref_length: vec![1.0, 1.2],
            ref_radius: vec![0.4, 0.45],
        };
        let (l1, l2) = (m.stretch(), m.hoop_stretch());
        let rep = remesh_uniform(
            &mut m,
            &RemeshParams {
                max_length: 1.0,
                min_length: 0.1,
            },
        );
        assert_eq!(rep.split, 2);
        assert_eq!(m.n_points(), 5);
        assert_eq!(m.points[1], [1.5, 0.5]);
        assert_eq!(m.ref_length, vec![0.5, 0.5, 0.6, 0.6]);
        for (e, (a, b)) in m.stretch().iter().zip(m.hoop_stretch()).enumerate() {
            assert!((a - l1[e / 2]).abs() < 1e-12 && (b - l2[e / 2]).abs() < 1e-12);
        }
    }

    #[test]
    fn merge_keeps_reference_length_and_end_points() {
        let mut m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 1.0, 0.1, 41);
        // crowd points: a tiny first segment, a tiny last segment and a tiny one in the middle
        // (insertions from the back so earlier indices stay valid); (segment, fraction)
        let n = m.n_points();
        for (seg, frac) in [(n - 2, 0.95), (20, 0.05), (0, 0.05)] {
            let (p, q) = (m.points[seg], m.points[seg + 1]);
            let new = [p[0] + frac * (q[0] - p[0]), p[1] + frac * (q[1] - p[1])];
            let l = dist(p, new) / 1.1;
            let l_rest = m.ref_length[seg] - l;
            m.points.insert(seg + 1, new);
            m.ref_length[seg] = l;
            m.ref_length.insert(seg + 1, l_rest);
            m.ref_radius[seg] = 0.5 * (p[1] + new[1]) / 1.1;
            m.ref_radius.insert(seg + 1, 0.5 * (new[1] + q[1]) / 1.1);
        }
        let total: f64 = m.ref_length.iter().sum();
        let n_before = m.n_points();
        let front = m.points[0];
        let rear = *m.points.last().unwrap();
        let h = 2.0 * std::f64::consts::PI / 80.0;
        let rep = remesh(&mut m, |_, _| 2.0 * h, 0.2);
        assert_eq!(rep.split, 0);
        assert_eq!(rep.merged, 3);
        assert_eq!(m.n_points(), n_before - 3);
        let total_after: f64 = m.ref_length.iter().sum();
        assert!((total_after - total).abs() < 1e-12 * total);
        assert_eq!(m.points[0], front);
        assert_eq!(*m.points.last().unwrap(), rear);
        assert_eq!(m.points[0][1], 0.0);
        assert_eq!(m.points.last().unwrap()[1], 0.0);
        assert_eq!(m.ref_length.len(), m.n_segments());
        assert_eq!(m.ref_radius.len(), m.n_segments());
        assert!(m.lengths().iter().all(|&l| l >= 0.2 * 2.0 * h));
    }

    #[test]
    fn merge_weighted_reference_radius_and_wraparound() {
        // closed 12-gon; segment 11 joins point 11 and point 0. Moving point 11 next to point 0
        // makes segment 11 tiny, segment 10 long and segment 0 normal: segment 11 merges with
        // segment 0 across the wrap-around, removing point 0.
        let mut m = Membrane::circle(Topology::Closed, [0.0, 0.0], 1.0, 0.0, 12);
        let p0 = m.points[0];
        let p1 = m.points[1];
        m.points[11] = [p0[0] - 1e-3, p0[1] - 1e-3];
        let (la, lb) = (m.ref_length[11], m.ref_length[0]);
        let (ra, rb) = (m.ref_radius[11], m.ref_radius[0]);
        let total: f64 = m.ref_length.iter().sum();
        let rep = remesh(&mut m, |_, _| 10.0, 0.01);
        assert_eq!((rep.split, rep.merged), (0, 1));
        assert_eq!(m.n_points(), 11);
        assert_eq!(m.points[0], p1, "point 0 removed, the rest shifted");
        assert_eq!(m.points[10], [p0[0] - 1e-3, p0[1] - 1e-3]);
        assert!((m.ref_length.iter().sum::<f64>() - total).abs() < 1e-12);
        assert!((m.ref_length[10] - (la + lb)).abs() < 1e-15);
        assert!((m.ref_radius[10] - (la * ra + lb * rb) / (la + lb)).abs() < 1e-15);

        // the same tiny segment with the previous neighbour shorter: point 11 goes instead
        let mut m = Membrane::circle(Topology::Closed, [0.0, 0.0], 1.0, 0.0, 12);
        let p11 = m.points[11];
        m.points[0] = [p11[0] + 1e-3, p11[1] + 1e-3];
        let moved = m.points[0];
        let (la, lb) = (m.ref_length[10], m.ref_length[11]);
        let rep = remesh(&mut m, |_, _| 10.0, 0.01);
        assert_eq!(rep.merged, 1);
        assert_eq!(m.points[0], moved);
        assert!((m.ref_length[10] - (la + lb)).abs() < 1e-15);
    }

    #[test]
    fn never_below_min_points_and_no_op_when_fine() {
        let mut m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 1.0, 0.0, 9);
        let rep = remesh(&mut m, |_, _| 100.0, 0.5);
        assert_eq!(m.n_points(), MIN_POINTS);
        assert_eq!(rep.merged, 6);
        assert_eq!(m.points[0], [1.0, 0.0]);
        assert_eq!(m.points[2], [-1.0, 0.0]);
        let mut c = Membrane::circle(Topology::Closed, [0.0, 0.0], 1.0, 0.0, 50);
        let before = c.clone();
        let rep = remesh(&mut c, |_, _| 1.0, 0.05);
        assert_eq!((rep.split, rep.merged), (0, 0));
        assert_eq!(c.points, before.points);
        // non-finite thresholds: nothing happens
        let rep = remesh(&mut c, |_, _| f64::NAN, 0.2);
        assert_eq!((rep.split, rep.merged), (0, 0));
    }
}

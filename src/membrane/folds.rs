//! Grid-scale folds: a compressed membrane without bending stiffness can zig-zag until two
//! segments a few points apart cross, or (open half membranes) a point next to a pole crosses
//! the symmetry axis. Such a fold is cut out; a larger loop is a failure.

use super::curve::{Membrane, Topology};

/// The first pair of non-adjacent intersecting segments of `m` (i < j, smallest i then
/// smallest j; see [`crate::membrane::crossing::first_crossing`]).
pub fn first_crossing(m: &Membrane) -> Option<(usize, usize)> {
    super::crossing::first_crossing(&m.points, m.topology == Topology::Closed)
}

/// A crossing the repair cannot cut: segments i and j near `at`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unrepairable {
    pub i: usize,
    pub j: usize,
    pub at: [f64; 2],
}

/// Cut every grid-scale fold (crossing segments i < j at most `max_fold` apart) out of `m`:
/// the points of the loop are removed and segments i..=j become one segment from point i to
/// the end point of segment j. Its reference length is chosen so that its stretch is the mean
/// stretch of the two segments next to the loop, λ = (λ_{i−1} + λ_{j+1})/2 (the tension is
/// continuous across the cut; the chord against the loop's summed reference length would be a
/// compression spike), and its reference radius is the reference-length-weighted mean over the
/// loop. Returns the number of cuts; a wider loop, one at an open end, or a membrane left with
/// fewer than 8 points is [`Unrepairable`].
pub fn repair_folds(
    m: &mut Membrane,
    max_fold: usize,
    crossing: impl Fn(&Membrane) -> Option<(usize, usize)>,
) -> Result<usize, Unrepairable> {
    let mut cut = 0;
    while let Some((i, j)) = crossing(m) {
        let open_end = m.topology == Topology::OpenHalf && (i == 0 && j + 1 >= m.n_segments());
        if j - i > max_fold || open_end || m.n_points() - (j - i) < 8 || cut >= 100 {
            return Err(Unrepairable { i, j, at: m.points[m.segment(i).0] });
        }
        let stretch = neighbour_stretch(m, i, j);
        let lref: f64 = m.ref_length[i..=j].iter().sum();
        let rref: f64 = m.ref_length[i..=j].iter().zip(&m.ref_radius[i..=j]).map(|(l, r)| l * r).sum::<f64>() / lref;
        m.points.drain(i + 1..=j);
        let chord = m.length(i);
        let new_ref = if stretch > 0.0 && chord > 0.0 { chord / stretch } else { lref };
        m.ref_length.splice(i..=j, [new_ref]);
        m.ref_radius.splice(i..=j, [rref]);
        cut += 1;
    }
    Ok(cut)
}

/// Folds across the symmetry axis of an open half membrane (channel and capillary): a point
/// next to a pole that has crossed the axis (y < 0) is a fold of the membrane with its mirror
/// image, the same grid-scale fold [`repair_folds`] cuts inside the membrane. At each end, the
/// points from the pole to the last crossed one (at most `max_fold` from the pole) are cut and
/// the pole moves to where the segment after them crosses the axis; the merged segment takes
/// the stretch of the segment after it (the tension stays continuous) and the
/// reference-length-weighted reference radius of the cut ones. A crossed point farther from a
/// pole, or a membrane left with fewer than 8 points, is [`Unrepairable`]. Returns the cuts.
pub fn repair_axis_folds(m: &mut Membrane, max_fold: usize) -> Result<usize, Unrepairable> {
    if m.topology != Topology::OpenHalf {
        return Ok(0);
    }
    let n = m.n_points();
    if let Some(k) = (max_fold + 1..n.saturating_sub(max_fold + 1)).find(|&k| m.points[k][1] < 0.0) {
        return Err(Unrepairable { i: 0, j: k, at: m.points[k] });
    }
    let front = cut_axis_fold(m, max_fold)?;
    reverse(m);
    let rear = cut_axis_fold(m, max_fold);
    reverse(m);
    Ok(front + rear?)
}

/// [`repair_axis_folds`] at the pole of point 0.
fn cut_axis_fold(m: &mut Membrane, max_fold: usize) -> Result<usize, Unrepairable> {
    let n = m.n_points();
    let Some(k) = (1..=max_fold.min(n - 2)).rev().find(|&k| m.points[k][1] < 0.0) else { return Ok(0) };
    if n - k < 8 {
        return Err(Unrepairable { i: 0, j: k, at: m.points[k] });
    }
    let (a, b) = (m.points[k], m.points[k + 1]);
    let pole = [a[0] + (b[0] - a[0]) * (-a[1]) / (b[1] - a[1]), 0.0];
    let stretch = m.length(k + 1) / m.ref_length[k + 1];
    let lref: f64 = m.ref_length[..=k].iter().sum();
    let rref = m.ref_length[..=k].iter().zip(&m.ref_radius[..=k]).map(|(l, r)| l * r).sum::<f64>() / lref;
    m.points.splice(..=k, [pole]);
    let chord = m.length(0);
    let new_ref = if stretch > 0.0 && chord > 0.0 { chord / stretch } else { lref };
    m.ref_length.splice(..=k, [new_ref]);
    m.ref_radius.splice(..=k, [rref]);
    Ok(1)
}

/// Reverse the order of the points (and segments) of `m`.
fn reverse(m: &mut Membrane) {
    m.points.reverse();
    m.ref_length.reverse();
    m.ref_radius.reverse();
}

/// Mean stretch λ1 of the segments just before i and just after j (those that exist).
fn neighbour_stretch(m: &Membrane, i: usize, j: usize) -> f64 {
    let ns = m.n_segments();
    let closed = m.topology == Topology::Closed;
    let before = if i > 0 { Some(i - 1) } else if closed { Some(ns - 1) } else { None };
    let after = if j + 1 < ns { Some(j + 1) } else if closed { Some(0) } else { None };
    let l: Vec<f64> = [before, after].into_iter().flatten().map(|e| m.length(e) / m.ref_length[e]).collect();
    if l.is_empty() {
        0.0
    } else {
        l.iter().sum::<f64>() / l.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zig_zag_fold_is_cut_with_continuous_stretch() {
        // a stretched closed circle (λ = 1.1) with a grid-scale fold: points 5 and 6 swapped,
        // so the chords 4–6 and 5–7 cross
        let mut m = Membrane::circle(Topology::Closed, [0.0, 0.0], 1.0, 0.1, 40);
        m.points.swap(5, 6);
        let n0 = m.n_points();
        let crossing = first_crossing(&m).expect("the fold crosses");
        assert!(crossing.1 - crossing.0 <= 4);
        let cuts = repair_folds(&mut m, 4, first_crossing).unwrap();
        assert_eq!(cuts, 1);
        assert!(m.n_points() < n0 && first_crossing(&m).is_none());
        // every segment keeps the stretch of the circle: no compression spike at the cut
        for l in m.stretch() {
            assert!((l - 1.1).abs() < 0.05, "stretch {l}");
        }
    }

    #[test]
    fn a_point_across_the_axis_is_cut_at_either_pole_with_continuous_stretch() {
        // a stretched half circle (λ = 1.1): the points next to the front pole pushed across
        // the axis, and one next to the rear pole
        let mut m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 1.0, 0.1, 41);
        m.points[1][1] = -0.01;
        m.points[2][1] = -0.005;
        let n = m.n_points();
        m.points[n - 2][1] = -0.02;
        let cuts = repair_axis_folds(&mut m, 4).unwrap();
        assert_eq!(cuts, 2);
        assert_eq!(m.n_points(), n - 3);
        assert!(m.points.iter().all(|p| p[1] >= 0.0));
        assert_eq!((m.points[0][1], m.points[m.n_points() - 1][1]), (0.0, 0.0));
        assert_eq!(m.ref_length.len(), m.n_segments());
        // the merged end segments take their neighbour's stretch
        let l = m.stretch();
        assert!((l[0] - l[1]).abs() < 1e-12 && (l[l.len() - 1] - l[l.len() - 2]).abs() < 1e-12, "{l:?}");
        // nothing to cut: unchanged
        let before = m.clone();
        assert_eq!(repair_axis_folds(&mut m, 4).unwrap(), 0);
        assert_eq!(m.points, before.points);
    }

    #[test]
    fn a_point_across_the_axis_far_from_a_pole_is_not_repairable() {
        let mut m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 1.0, 0.0, 41);
        m.points[10][1] = -0.01;
        let err = repair_axis_folds(&mut m, 4).unwrap_err();
        assert_eq!(err.j, 10);
    }

    #[test]
    fn a_wide_loop_is_not_repairable() {
        let mut m = Membrane::circle(Topology::Closed, [0.0, 0.0], 1.0, 0.0, 40);
        // point 10 (at the top) pulled out past the far side: its segments cross the circle
        m.points[10] = [-1.1, 0.05];
        let err = repair_folds(&mut m, 4, first_crossing).unwrap_err();
        assert!(err.j - err.i > 4);
    }
}

//! Running quantities of a transient run: the ΔP peak, the capsule metrics and their extremes,
//! one [`SeriesRow`] per step, and the summary keys they end in.

use crate::case::{Case, Scene};
use crate::ib::capsule::CapsuleStage;
use crate::membrane::metrics::min_wall_gap;
use crate::output::{SeriesRow, Summary};
use crate::stepper::StepRecord;

/// Running quantities of a transient run (saved in checkpoints; sentinels are finite so they
/// survive JSON). The shape history is not saved: a restart rebuilds it from `series.csv`.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct Tracker {
    dp_c: f64,
    /// ΔP counts for ΔPmax from this time on (see [`Summary::t_startup`]).
    #[serde(default)]
    pub t_startup: f64,
    dp_max: f64,
    t_dp_max: f64,
    pub steps: usize,
    pub t_last: f64,
    x_cg0: f64,
    x_cg_prev: f64,
    area0: f64,
    u_cg_max: f64,
    u_cg_throat: Option<f64>,
    h_min: f64,
    volume_change_max: f64,
    volume_change_final: f64,
    d_xy: f64,
    theta: f64,
    pub spurious: f64,
    t1_max: f64,
    /// Adaptive Δt: the ceiling (largest Δt not known to fail) and the smallest Δt used.
    #[serde(default)]
    pub dt_ceiling: f64,
    #[serde(default)]
    pub dt_min_used: f64,
    #[serde(default)]
    t1_oscillation_max: f64,
    #[serde(default)]
    folds_repaired: usize,
    #[serde(default)]
    p_out_sum: f64,
    #[serde(default)]
    p_out_count: usize,
    /// ΔP/ΔPc, its running maximum and the film h_min at the last finished step.
    #[serde(default)]
    last_ratio: f64,
    #[serde(default)]
    max_ratio: f64,
    #[serde(default)]
    last_film: f64,
    /// ΔP/ΔPc of the last [`SEAL_WINDOW`] steps: a seal rises smoothly, a blow-up jumps.
    #[serde(default)]
    recent: Vec<f64>,
    /// (L_x, L_r, x_cg, t) of every step, for the steady-shape metrics.
    #[serde(skip)]
    history: Vec<[f64; 4]>,
}

impl Tracker {
    pub fn new(dp_c: f64) -> Tracker {
        Tracker {
            dp_c,
            t_startup: 0.0,
            dp_max: f64::MIN,
            t_dp_max: 0.0,
            steps: 0,
            t_last: 0.0,
            x_cg0: 0.0,
            x_cg_prev: 0.0,
            area0: 0.0,
            u_cg_max: 0.0,
            u_cg_throat: None,
            h_min: f64::MAX,
            volume_change_max: 0.0,
            volume_change_final: 0.0,
            d_xy: 0.0,
            theta: 0.0,
            spurious: 0.0,
            t1_max: 0.0,
            dt_ceiling: 0.0,
            dt_min_used: 0.0,
            t1_oscillation_max: 0.0,
            folds_repaired: 0,
            p_out_sum: 0.0,
            p_out_count: 0,
            last_ratio: 0.0,
            max_ratio: 0.0,
            last_film: f64::MAX,
            recent: Vec::new(),
            history: Vec::new(),
        }
    }

    /// The capsule at t = 0.
    pub fn start(&mut self, c: &CapsuleStage) {
        let m = c.metrics();
        self.x_cg0 = m.centroid[0];
        self.x_cg_prev = m.centroid[0];
        self.area0 = m.area_or_volume;
        self.t1_max = c.t1().iter().cloned().fold(0.0, f64::max);
    }

    /// The shape history of a restarted run, from the rows of its `series.csv` (l_x, l_r,
    /// x_cg, t).
    pub fn rebuild_history(&mut self, rows: impl Iterator<Item = [f64; 4]>) {
        self.history = rows.collect();
    }

    /// ΔP/ΔPc, 0 where ΔPc is undefined (shear box, no flow).
    pub fn ratio(&self, dp: f64) -> f64 {
        if self.dp_c > 0.0 {
            dp / self.dp_c
        } else {
            0.0
        }
    }

    /// Record a finished step: the series row, the running extremes.
    pub fn record(&mut self, rec: &StepRecord, dp: f64, p_out: f64, cap: Option<&CapsuleStage>, speed: f64, case: &Case) -> SeriesRow {
        self.steps = rec.step;
        self.t_last = rec.t;
        self.folds_repaired += rec.membrane.folds;
        if dp > self.dp_max && rec.t >= self.t_startup {
            self.dp_max = dp;
            self.t_dp_max = rec.t;
        }
        self.p_out_sum += p_out;
        self.p_out_count += 1;
        self.spurious = self.spurious.max(speed);
        let mut row = SeriesRow {
            step: rec.step as f64,
            t: rec.t,
            dt: rec.dt,
            dp,
            dp_over_dpc: self.ratio(dp),
            p_out,
            newton_its: rec.newton_its as f64,
            ksp_its: rec.ksp_its as f64,
            solve_s: rec.solve_s,
            volume_shift: rec.membrane.volume_shift,
            ..Default::default()
        };
        if let Some(c) = cap {
            self.record_capsule(c, rec, case, &mut row);
            self.last_film = row.h_min;
        }
        self.last_ratio = row.dp_over_dpc;
        self.max_ratio = self.max_ratio.max(row.dp_over_dpc);
        if self.recent.len() == SEAL_WINDOW {
            self.recent.remove(0);
        }
        self.recent.push(row.dp_over_dpc);
        row
    }

    /// The diagnosis of a failed run: [`sealed_throat`] at its last good step.
    pub fn sealed(&self, case: &Case) -> Option<String> {
        let element = case.wall_element_height(0.5 * case.length);
        let smooth = smooth_rise(&self.recent);
        sealed_throat([self.last_ratio, self.max_ratio], self.last_film / element, smooth, self.t_last, &case.numerics)
    }

    /// The capsule's columns of a row and its running extremes.
    fn record_capsule(&mut self, c: &CapsuleStage, rec: &StepRecord, case: &Case, row: &mut SeriesRow) {
        let m = c.metrics();
        let u_cg = (m.centroid[0] - self.x_cg_prev) / rec.dt;
        let throat_x = case.length / 2.0;
        if self.u_cg_throat.is_none() && self.x_cg_prev < throat_x && m.centroid[0] >= throat_x {
            self.u_cg_throat = Some(u_cg);
        }
        self.x_cg_prev = m.centroid[0];
        self.u_cg_max = self.u_cg_max.max(u_cg);
        let dv = m.area_or_volume / self.area0 - 1.0;
        self.volume_change_final = dv;
        if dv.abs() > self.volume_change_max.abs() {
            self.volume_change_max = dv;
        }
        let h = match case.scene {
            Scene::ShearBox => {
                let half = case.length / 2.0;
                c.membrane.points.iter().map(|p| half - p[1].abs()).fold(f64::INFINITY, f64::min)
            }
            _ => min_wall_gap(&c.membrane, |x| case.wall(x)),
        };
        self.h_min = self.h_min.min(h);
        self.d_xy = m.d_xy;
        self.theta = m.theta;
        let t1 = c.t1();
        let (tmax, tmin) = t1.iter().fold((f64::NEG_INFINITY, f64::INFINITY), |(a, b), &t| (a.max(t), b.min(t)));
        self.t1_max = self.t1_max.max(tmax);
        let osc = t1_oscillation(&t1);
        self.t1_oscillation_max = self.t1_oscillation_max.max(osc);
        self.history.push([m.extent[0], m.max_y, m.centroid[0], rec.t]);
        *row = SeriesRow {
            x_cg: m.centroid[0],
            u_cg,
            area_or_volume: m.area_or_volume,
            volume_change: dv,
            h_min: h,
            d_xy: m.d_xy,
            theta: m.theta,
            t1_max: tmax,
            t1_min: tmin,
            membrane_points: c.membrane.n_points() as f64,
            l_x: m.extent[0],
            l_r: m.max_y,
            x_front: m.front_x,
            x_rear: m.rear_x,
            t1_oscillation: osc,
            ..*row
        };
    }

    /// The run's ΔP keys: ΔPmax after the start-up, its time, f = ΔPc/ΔPmax (null where ΔPc
    /// is undefined), the mean outlet pressure, the adaptive Δt range.
    pub fn fill_pressure(&self, s: &mut Summary) {
        let dp_max = if self.dp_max > f64::MIN { self.dp_max } else { self.dp_c };
        s.dp_max = Some(dp_max);
        s.t_dp_max = Some(self.t_dp_max);
        let defined = dp_max > 0.0 && self.dp_c > 0.0;
        s.dp_max_over_dpc = defined.then(|| dp_max / self.dp_c);
        s.mobility_f = defined.then(|| self.dp_c / dp_max);
        if self.p_out_count > 0 {
            s.p_out_mean = Some(self.p_out_sum / self.p_out_count as f64);
        }
        if self.dt_ceiling > 0.0 {
            s.dt_largest_stable = Some(self.dt_ceiling);
            s.dt_min_used = Some(self.dt_min_used);
        }
    }

    /// The capsule's keys at the end of the run.
    pub fn fill_capsule(&self, s: &mut Summary, c: &CapsuleStage, case: &Case) {
        let m = c.metrics();
        s.u_cg_max = Some(self.u_cg_max);
        s.u_cg_throat = self.u_cg_throat;
        s.h_min = (self.h_min < f64::MAX).then_some(self.h_min);
        s.volume_change_max = Some(self.volume_change_max);
        s.volume_change_final = Some(self.volume_change_final);
        s.d_xy_final = Some(self.d_xy);
        s.theta_final = Some(self.theta);
        s.x_cg_final = Some(m.centroid[0]);
        s.l_x = Some(m.extent[0]);
        s.l_r = Some(m.max_y);
        s.x_front = Some(m.front_x);
        s.x_rear = Some(m.rear_x);
        if case.scene != Scene::ShearBox && case.beta == 1.0 {
            if let Some((u, change)) = steady_shape(&self.history) {
                s.u_cg_final = Some(u);
                s.steady_change = Some(change);
            }
        }
        s.t1_max = Some(self.t1_max);
        s.t1_oscillation_max = Some(self.t1_oscillation_max);
        s.folds_repaired = Some(self.folds_repaired);
        s.membrane_points_final = Some(c.membrane.n_points());
    }
}

/// Steps of ΔP/ΔPc a sealed-throat diagnosis looks back over.
pub const SEAL_WINDOW: usize = 20;

/// Whether ΔP/ΔPc over the last steps moved by at most 5% (of itself, at least of 1) a step:
/// a closing film raises the pressure smoothly; a failing step's blow-up jumps.
pub fn smooth_rise(recent: &[f64]) -> bool {
    recent.windows(2).all(|w| (w[1] - w[0]).abs() <= 0.05 * w[0].abs().max(1.0))
}

/// A run that failed with the capsule sealing the throat: ΔP/ΔPc at the last good step,
/// `ratio[0]`, the largest of the run `ratio[1]` (still rising, `smooth`ly: no jump over the
/// last [`SEAL_WINDOW`] steps) and at least `numerics.seal_ratio`, and the film thinner than
/// `numerics.seal_film` radial elements at the throat but not negative (`film`, in those
/// elements; a membrane through the wall is a failure, not a seal). The evidence, or None
/// where the failure is not that.
pub fn sealed_throat(ratio: [f64; 2], film: f64, smooth: bool, t: f64, n: &crate::case::Numerics) -> Option<String> {
    let rising = ratio[0] >= (1.0 - 1e-3) * ratio[1];
    (rising && smooth && ratio[0] >= n.seal_ratio && (0.0..n.seal_film).contains(&film)).then(|| {
        format!(
            "sealed throat: ΔP/ΔPc = {:.3} at t = {t:.6e} s, the largest of the run and still rising; film {film:.3} radial elements at the throat",
            ratio[0]
        )
    })
}

/// Grid-scale oscillation of T1 along the membrane: max |T_{e+1} − 2T_e + T_{e−1}| over the
/// segments, relative to max |T1|.
fn t1_oscillation(t1: &[f64]) -> f64 {
    let scale = t1.iter().fold(0.0f64, |a, t| a.max(t.abs()));
    let osc = t1.windows(3).map(|w| (w[2] - 2.0 * w[1] + w[0]).abs()).fold(0.0, f64::max);
    if scale > 0.0 {
        osc / scale
    } else {
        0.0
    }
}

/// The steady shape in a straight channel or capillary: over the last 10% of the run, the
/// mean capsule speed and the largest relative change of L_x, L_r and of the mean speed
/// between the two halves of that window (speeds from centroid displacements, not step noise).
/// None with fewer than 20 steps.
fn steady_shape(history: &[[f64; 4]]) -> Option<(f64, f64)> {
    let n = history.len();
    if n < 20 {
        return None;
    }
    let tail = &history[n - n / 10..];
    let mut worst = 0.0f64;
    for c in 0..2 {
        let (lo, hi) = tail.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| (a.min(h[c]), b.max(h[c])));
        let scale = tail.last().map_or(0.0, |h| h[c].abs());
        if scale > 0.0 {
            worst = worst.max((hi - lo) / scale);
        }
    }
    let speed = |a: &[f64; 4], b: &[f64; 4]| (b[2] - a[2]) / (b[3] - a[3]);
    let (first, mid, last) = (&tail[0], &tail[tail.len() / 2], &tail[tail.len() - 1]);
    let (v1, v2) = (speed(first, mid), speed(mid, last));
    if v2 != 0.0 {
        worst = worst.max((v2 - v1).abs() / v2.abs());
    }
    Some((speed(first, last), worst))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::Numerics;

    #[test]
    fn a_sealed_throat_is_a_rising_pressure_over_a_closed_film() {
        let n = Numerics::default();
        let d = sealed_throat([3.9, 3.9], 0.1, true, 0.8, &n).expect("sealed");
        assert!(d.contains("ΔP/ΔPc = 3.900") && d.contains("0.100 radial elements"), "{d}");
        // falling from its peak: the capsule passed the throat and failed later
        assert!(sealed_throat([2.2, 3.18], 0.1, true, 1.3, &n).is_none());
        // a film still open, or a pressure that never rose far
        assert!(sealed_throat([3.9, 3.9], 0.8, true, 0.8, &n).is_none());
        assert!(sealed_throat([1.5, 1.5], 0.0, true, 0.8, &n).is_none());
        // a blow-up: the pressure jumped, or the membrane went through the wall
        assert!(sealed_throat([953.3, 953.3], 0.43, false, 0.7, &n).is_none());
        assert!(sealed_throat([3.9, 3.9], -5.3, true, 0.57, &n).is_none());
    }

    #[test]
    fn a_smooth_rise_has_no_jump_of_more_than_five_percent_a_step() {
        assert!(smooth_rise(&[3.0, 3.05, 3.1, 3.2]));
        assert!(!smooth_rise(&[3.0, 3.05, 3.9, 4.0]));
        assert!(!smooth_rise(&[3.0, 3.05, -85.0]));
        assert!(smooth_rise(&[]));
    }
}

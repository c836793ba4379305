//! Graded structured meshes: rows clustered toward the wall, element columns clustered around
//! the throat.
//!
//! The mesh stays a tensor product of element boundaries: x_0 < … < x_nex along the channel and
//! row fractions 0 = s_0 < … < s_ney = 1 across, node (i, j) of an element boundary at
//! (x_i, s_j H(x_i)). Mid-side nodes sit at the midpoints of their element's boundaries in x and
//! in s, so every element is the image of the reference square under a map that is linear in
//! the row fraction and quadratic in x, and the mid-side nodes of the top row lie on the wall.
//!
//! - **Wall grading** (`mesh.wall_grading` = g ≥ 1): the rows' heights form a geometric series
//!   from the symmetry line (or axis) to the wall, the first row g times as high as the last,
//!   Δs_k ∝ g^(−k/(ney−1)) (k = 0 at the axis). Refining ney at fixed g approaches the smooth map
//!   s(η) = (1 − g^(−η))/(1 − g^(−1)), so a refinement study keeps the element's optimal order.
//! - **Throat refinement** (`mesh.throat_refinement` = r ≥ 1, `mesh.throat_width` = w): element
//!   columns are equidistributed in the density d(x) = 1 + (r − 1) sech²((x − L/2)/(w L)), so the
//!   elements at the throat are r times shorter than far from it (exactly r in the limit w → 0;
//!   [`Grading::column_positions`] states the realised ratio). Its integral is closed-form,
//!   D(x) = x + (r − 1) w L [tanh((x − L/2)/(w L)) + tanh(1/(2w))], and x_i solves
//!   D(x_i) = (i/nex) D(L) by bisection.

/// The grading of a channel or capillary mesh. [`Grading::UNIFORM`] is the uniform mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grading {
    /// g = Δy(axis row) / Δy(wall row) (`mesh.wall_grading`), 1 = uniform rows.
    pub wall_ratio: f64,
    /// r = Δx(far from the throat) / Δx(throat) (`mesh.throat_refinement`), 1 = uniform columns.
    pub throat_ratio: f64,
    /// w: the half width of the refined band in units of L (`mesh.throat_width`).
    pub throat_width: f64,
}

impl Default for Grading {
    fn default() -> Grading {
        Grading::UNIFORM
    }
}

impl Grading {
    pub const UNIFORM: Grading = Grading { wall_ratio: 1.0, throat_ratio: 1.0, throat_width: 0.1 };

    /// Whether any direction is graded.
    pub fn is_graded(&self) -> bool {
        self.wall_ratio != 1.0 || self.throat_ratio != 1.0
    }

    /// The ney + 1 row fractions s_0 = 0 < … < s_ney = 1 of the element boundaries.
    pub fn row_fractions(&self, ney: usize) -> Vec<f64> {
        if self.wall_ratio == 1.0 || ney < 2 {
            return (0..=ney).map(|j| j as f64 / ney as f64).collect();
        }
        let q = self.wall_ratio.powf(-1.0 / (ney - 1) as f64);
        let heights: Vec<f64> = (0..ney).map(|k| q.powi(k as i32)).collect();
        let total: f64 = heights.iter().sum();
        let mut s = Vec::with_capacity(ney + 1);
        let mut acc = 0.0;
        s.push(0.0);
        for h in &heights[..ney - 1] {
            acc += h;
            s.push(acc / total);
        }
        s.push(1.0);
        s
    }

    /// The fraction of the local half height taken by the row at the wall, 1 − s_{ney−1}.
    pub fn wall_row_fraction(&self, ney: usize) -> f64 {
        if self.wall_ratio == 1.0 {
            return 1.0 / ney as f64;
        }
        let s = self.row_fractions(ney);
        1.0 - s[ney - 1]
    }

    /// The fraction of the local half height taken by the row at the axis, s_1.
    pub fn axis_row_fraction(&self, ney: usize) -> f64 {
        if self.wall_ratio == 1.0 {
            return 1.0 / ney as f64;
        }
        self.row_fractions(ney)[1]
    }

    /// The cumulative density D(x) of the throat refinement (module docs).
    fn cumulative(&self, length: f64, x: f64) -> f64 {
        let width = self.throat_width * length;
        let extra = (self.throat_ratio - 1.0) * width;
        x + extra * (((x - 0.5 * length) / width).tanh() + (0.5 / self.throat_width).tanh())
    }

    /// The nex + 1 element boundaries x_0 = 0 < … < x_nex = L along the channel.
    pub fn column_positions(&self, length: f64, nex: usize) -> Vec<f64> {
        if self.throat_ratio == 1.0 {
            return (0..=nex).map(|i| length * i as f64 / nex as f64).collect();
        }
        let total = self.cumulative(length, length);
        let mut x = Vec::with_capacity(nex + 1);
        x.push(0.0);
        for i in 1..nex {
            let target = total * i as f64 / nex as f64;
            let (mut lo, mut hi) = (x[i - 1], length);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if self.cumulative(length, mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            x.push(0.5 * (lo + hi));
        }
        x.push(length);
        x
    }

    /// The element length at x (m): L/nex divided by the normalised density d(x) L / D(L).
    pub fn element_length(&self, length: f64, nex: usize, x: f64) -> f64 {
        let mean = length / nex as f64;
        if self.throat_ratio == 1.0 {
            return mean;
        }
        let width = self.throat_width * length;
        let sech = 1.0 / ((x - 0.5 * length) / width).cosh();
        let density = 1.0 + (self.throat_ratio - 1.0) * sech * sech;
        mean * self.cumulative(length, length) / (length * density)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_grading_is_the_uniform_mesh() {
        let g = Grading::UNIFORM;
        assert_eq!(g.row_fractions(4), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(g.column_positions(2.0, 4), vec![0.0, 0.5, 1.0, 1.5, 2.0]);
        assert!(!g.is_graded());
    }

    /// The first row is g times the last, successive rows shrink by one ratio, s runs 0 → 1.
    #[test]
    fn wall_grading_is_a_geometric_series_of_the_stated_ratio() {
        let g = Grading { wall_ratio: 8.0, ..Grading::UNIFORM };
        let s = g.row_fractions(10);
        assert_eq!((s[0], s[10]), (0.0, 1.0));
        let h: Vec<f64> = s.windows(2).map(|w| w[1] - w[0]).collect();
        assert!((h[0] / h[9] - 8.0).abs() < 1e-12, "{h:?}");
        for w in h.windows(2) {
            assert!(w[1] < w[0] && (w[1] / w[0] - h[1] / h[0]).abs() < 1e-12);
        }
        assert!((g.wall_row_fraction(10) - h[9]).abs() < 1e-15);
        assert!((g.axis_row_fraction(10) - h[0]).abs() < 1e-15);
    }

    /// Columns are r times denser at the throat than at the inlet (for a narrow band), symmetric
    /// about L/2, and [`Grading::element_length`] predicts the realised lengths.
    #[test]
    fn throat_refinement_clusters_columns_by_the_stated_ratio() {
        let (l, nex) = (4.5e-3, 90);
        let g = Grading { throat_ratio: 4.0, throat_width: 0.05, ..Grading::UNIFORM };
        let x = g.column_positions(l, nex);
        assert_eq!((x[0], x[nex]), (0.0, l));
        let dx: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(dx.iter().all(|&d| d > 0.0));
        for i in 0..nex {
            assert!((dx[i] - dx[nex - 1 - i]).abs() < 1e-12 * l, "not symmetric at {i}");
            let centre = 0.5 * (x[i] + x[i + 1]);
            let predicted = g.element_length(l, nex, centre);
            assert!((dx[i] / predicted - 1.0).abs() < 0.02, "{i}: {} vs {predicted}", dx[i]);
        }
        let ratio = dx[0] / dx[nex / 2];
        assert!((ratio - 4.0).abs() < 0.05, "ratio {ratio}");
    }
}

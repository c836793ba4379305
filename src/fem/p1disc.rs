//! Discontinuous linear pressure (P1disc) basis, linear in PHYSICAL coordinates
//! (thesis eq. 4-4, SPEC §2): `χ0 = 1, χ1 = (x - xc)/hx, χ2 = (y - yc)/hy`.

/// Per-element frame of the P1disc basis: `(xc, yc)` is the mean of the 4 corner nodes
/// (local 0, 2, 6, 8), `hx`, `hy` = max − min of the corner x resp. y coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct P1Frame {
    pub xc: f64,
    pub yc: f64,
    pub hx: f64,
    pub hy: f64,
}

/// Local indices of the corner nodes.
pub const CORNERS: [usize; 4] = [0, 2, 6, 8];

impl P1Frame {
    /// Build the frame from the 9 element node coordinates (only the corners are used).
    pub fn from_corners(coords: &[[f64; 2]; 9]) -> P1Frame {
        let mut xc = 0.0;
        let mut yc = 0.0;
        let (mut xmin, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY);
        for &k in &CORNERS {
            let [x, y] = coords[k];
            xc += 0.25 * x;
            yc += 0.25 * y;
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymin = ymin.min(y);
            ymax = ymax.max(y);
        }
        P1Frame { xc, yc, hx: xmax - xmin, hy: ymax - ymin }
    }

    /// `[1, (x - xc)/hx, (y - yc)/hy]` at the physical point `x`.
    #[inline]
    pub fn basis(&self, x: [f64; 2]) -> [f64; 3] {
        [1.0, (x[0] - self.xc) / self.hx, (x[1] - self.yc) / self.hy]
    }

    /// Physical gradients of the three basis functions: `[[0,0], [1/hx, 0], [0, 1/hy]]`.
    #[inline]
    pub fn grad(&self) -> [[f64; 2]; 3] {
        [[0.0, 0.0], [1.0 / self.hx, 0.0], [0.0, 1.0 / self.hy]]
    }

    /// Coefficients `p` such that `Σ p_m χ_m = a + b x + c y` (exact representation).
    pub fn coefficients_of_linear(&self, a: f64, b: f64, c: f64) -> [f64; 3] {
        [a + b * self.xc + c * self.yc, b * self.hx, c * self.hy]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_of_rectangle() {
        let mut c = [[0.0; 2]; 9];
        for b in 0..3 {
            for a in 0..3 {
                c[a + 3 * b] = [1.0 + a as f64, 2.0 + 0.5 * b as f64];
            }
        }
        let f = P1Frame::from_corners(&c);
        assert_eq!(f, P1Frame { xc: 2.0, yc: 2.5, hx: 2.0, hy: 1.0 });
        assert_eq!(f.basis([3.0, 2.0]), [1.0, 0.5, -0.5]);
    }
}

//! The wall of the constricted channel and capillary (eq. 3-1).

use crate::fem::dual::Dual;

/// H(x) = (Hs + H0)/2 + (Hs − H0)/2 · cos(2πx/L): the half height (channel) or radius
/// (capillary) of the wall, Hs at the inlet and outlet, H0 = β Hs at the throat x = L/2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallProfile {
    /// Hs (m).
    pub inlet_half_height: f64,
    /// H0 = β Hs (m).
    pub throat_half_height: f64,
    /// L (m).
    pub length: f64,
}

impl WallProfile {
    fn mean_and_amplitude(&self) -> (f64, f64) {
        let (hs, h0) = (self.inlet_half_height, self.throat_half_height);
        (0.5 * (hs + h0), 0.5 * (hs - h0))
    }

    /// The wave number 2π/L (1/m).
    pub fn wave_number(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.length
    }

    /// H(x) (m).
    pub fn height(&self, x: f64) -> f64 {
        let (mean, amp) = self.mean_and_amplitude();
        mean + amp * (self.wave_number() * x).cos()
    }

    /// H'(x) = −(Hs − H0)/2 · (2π/L) sin(2πx/L).
    pub fn slope(&self, x: f64) -> f64 {
        let (_, amp) = self.mean_and_amplitude();
        let k = self.wave_number();
        -amp * k * (k * x).sin()
    }

    /// (H, H') as functions of a differentiated coordinate `x` (see [`Dual`]).
    pub fn height_and_slope_dual(&self, x: Dual) -> (Dual, Dual) {
        let (mean, amp) = self.mean_and_amplitude();
        let k = self.wave_number();
        let kx = x.scale(k);
        (kx.cos().scale(amp) + Dual::constant(mean), kx.sin().scale(-amp * k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inlet_throat_and_slope() {
        let w = WallProfile { inlet_half_height: 0.5e-3, throat_half_height: 0.215e-3, length: 4.5e-3 };
        assert!((w.height(0.0) - 0.5e-3).abs() < 1e-15);
        assert!((w.height(2.25e-3) - 0.215e-3).abs() < 1e-15);
        assert!((w.height(4.5e-3) - 0.5e-3).abs() < 1e-15);
        for x in [0.3e-3, 1.7e-3, 3.9e-3] {
            let h = 1e-9;
            let fd = (w.height(x + h) - w.height(x - h)) / (2.0 * h);
            assert!((w.slope(x) - fd).abs() < 1e-7 * w.slope(x).abs().max(1e-3), "{x}");
        }
        // descending into the throat, rising after it
        assert!(w.slope(1.0e-3) < 0.0 && w.slope(3.5e-3) > 0.0);
    }
}

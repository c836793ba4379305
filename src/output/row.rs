//! The row of `series.csv` as a type that owns its column names.

/// Define [`SeriesRow`]: one `f64` field per column, in column order, with its documentation;
/// `COLUMNS` and `values()` follow the same order, so the header and the rows cannot drift.
macro_rules! series_row {
    ($( $(#[doc = $doc:expr])+ $name:ident ),+ $(,)?) => {
        /// One row of `series.csv` (SPEC §5; units in each field's documentation).
        #[derive(Clone, Copy, Debug, Default, PartialEq)]
        pub struct SeriesRow {
            $( $(#[doc = $doc])+ pub $name: f64, )+
        }

        impl SeriesRow {
            /// The column names, in file order.
            pub const COLUMNS: &'static [&'static str] = &[$(stringify!($name)),+];

            /// The values, in the order of [`SeriesRow::COLUMNS`].
            pub fn values(&self) -> Vec<f64> {
                vec![$(self.$name),+]
            }
        }
    };
}

series_row! {
    /// Time step number (0: the steady solve of a steady case).
    step,
    /// Time t (s).
    t,
    /// Δt of the step (s).
    dt,
    /// ΔP = p_in − p_out with the imposed p_out = 0: the mean inlet pressure (Pa).
    dp,
    /// ΔP/ΔPc; 0 where ΔPc is undefined (shear box).
    dp_over_dpc,
    /// The measured mean outlet pressure (Pa; ≈ 0, the imposed traction condition holds weakly).
    p_out,
    /// Capsule centroid x (m).
    x_cg,
    /// Capsule speed dx_cg/dt over the step (m/s).
    u_cg,
    /// Enclosed area (planar, m² per unit depth) or volume (axisymmetric, m³ / 2π).
    area_or_volume,
    /// Enclosed area or volume relative to t = 0, minus 1.
    volume_change,
    /// Smallest membrane–wall gap (channel, capillary) or gap to the moving walls (shear box), m.
    h_min,
    /// Taylor deformation D_xy = (L − B)/(L + B) (shear box).
    d_xy,
    /// Inclination θ of the long axis (rad, shear box).
    theta,
    /// Newton iterations of the fluid step.
    newton_its,
    /// Linear iterations of the fluid step.
    ksp_its,
    /// Wall time of the fluid solve of the step (s).
    solve_s,
    /// Largest meridional stress T1 on the membrane (Pa).
    t1_max,
    /// Smallest T1 (Pa).
    t1_min,
    /// Normal shift applied by the area/volume correction (m).
    volume_shift,
    /// Membrane points after remeshing.
    membrane_points,
    /// Axial extent L_x of the capsule (m).
    l_x,
    /// Radial extent L_r (largest y) of the capsule (m).
    l_r,
    /// Front (largest x) of the capsule (m).
    x_front,
    /// Rear (smallest x) of the capsule (m).
    x_rear,
    /// Grid-scale oscillation of T1: max |T_{e+1} − 2T_e + T_{e−1}| / max |T1|.
    t1_oscillation,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_and_values_agree() {
        let r = SeriesRow { step: 3.0, t: 0.5, p_out: -2.0, t1_oscillation: 7.0, ..Default::default() };
        let v = r.values();
        assert_eq!(v.len(), SeriesRow::COLUMNS.len());
        let at = |name: &str| v[SeriesRow::COLUMNS.iter().position(|c| *c == name).unwrap()];
        assert_eq!((at("step"), at("t"), at("p_out"), at("t1_oscillation")), (3.0, 0.5, -2.0, 7.0));
    }
}

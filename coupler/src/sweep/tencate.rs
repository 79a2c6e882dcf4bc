//! Sweep `tencate-re4.1`: cells per diameter D/Δ and a time-step factor against the peak
//! settling speed and velocity-history errors of the Ten Cate et al. (2002) Re 4.1 sphere.

use super::{CaseSweep, ErrorAxis, Row, Setting};
use crate::CouplerError;
use crate::verify::Size;
use crate::verify::tencate::{RE4_1, Scheme, StepLimits, settle_with};

/// One line for `cosim bench sweep --list`.
pub const DESCRIPTION: &str = "Ten Cate Re 4.1 settling sphere: D/dx and the time-step factor (CFL) vs the peak-speed and velocity-history RMS errors against the experiment";

/// The verification case's step cap, s (scaled by the step factor).
const DT_MAX_S: f64 = 5e-3;

/// Runs the ladder. The step factor f scales all three step limits of the verification case
/// (CFL 0.8 f, viscous number 0.15 f, Δt_max 5 ms · f): at Re 4.1 the explicit viscous limit
/// binds, not the convective CFL, so scaling the CFL alone would change nothing.
pub fn sweep(size: Size, report: &mut dyn FnMut(&Row)) -> Result<CaseSweep, CouplerError> {
    let (ladder, t_end_s): (Vec<(f64, f64)>, f64) = match size {
        Size::Test => (vec![(4.0, 1.0), (4.0, 0.5)], 0.1),
        Size::Full => (
            vec![
                (4.0, 0.5),
                (4.0, 1.0),
                (4.0, 1.3),
                (6.0, 0.5),
                (6.0, 1.0),
                (6.0, 1.3),
                (8.0, 0.5),
                (8.0, 1.0),
                (8.0, 1.3),
                (12.0, 1.0),
                (12.0, 1.3),
                (16.0, 1.3),
            ],
            1.0,
        ),
    };
    let mut rows = Vec::new();
    for (d_over_h, f) in ladder {
        let limits = StepLimits { cfl: 0.8 * f, viscous_number: 0.15 * f };
        let s =
            settle_with(&RE4_1, d_over_h, Some(t_end_s), DT_MAX_S * f, limits, Scheme::default())?;
        let row = Row::new(
            format!("D/Δ={d_over_h} f={f}"),
            vec![("d_over_dx", Setting::Num(d_over_h)), ("step_factor", Setting::Num(f))],
            vec![
                ("peak_speed_rel_error", s.peak_error),
                ("velocity_rms_error", s.rms_error),
                ("peak_speed_m_s", s.peak_m_s),
                ("steps", s.steps as f64),
                ("cells", (s.cells[0] * s.cells[1] * s.cells[2]) as f64),
                ("compared_points", s.points as f64),
            ],
            s.wall_s,
        );
        report(&row);
        rows.push(row);
    }
    Ok(CaseSweep {
        case: "tencate-re4.1".into(),
        notes: vec![
            "verify::tencate Re 4.1 (D = 15 mm nylon sphere in a closed 100 x 160 x 100 mm box of oil, rho_f 965, mu 0.212 Pa s), handover overwrite, eq. 5 measured from the rigid motion, no reaction".into(),
            format!("SHORTENED: every run simulates t = 0 .. {t_end_s} s (the verification case runs to 2.51 s, the floor): the measured speed reaches its plateau (u_max = 0.05718 m/s) by 0.7 s, so the peak and the RMS over the digitized points up to {t_end_s} s are measured; the approach to the floor is not"),
            "ladder: D/dx x step factor f; f scales the verify case's three step limits: CFL 0.8 f, viscous number 0.15 f, dt_max 5 ms f (the explicit viscous limit binds at this Re, so f is the CFL knob that acts)".into(),
            "peak_speed_rel_error: (peak - u_max)/u_max against the measured 0.05718 m/s; velocity_rms_error: RMS of (v_sim - v_exp) over u_max at the digitized points".into(),
        ],
        errors: vec![
            ErrorAxis {
                metric: "peak_speed_rel_error".into(),
                label: "tencate-re4.1: |peak speed error| / u_max".into(),
                skip_reference: false,
            },
            ErrorAxis {
                metric: "velocity_rms_error".into(),
                label: format!("tencate-re4.1: RMS velocity error / u_max, t ≤ {t_end_s} s"),
                skip_reference: false,
            },
        ],
        rows,
    })
}

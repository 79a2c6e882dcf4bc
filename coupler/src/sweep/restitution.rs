//! Sweep `restitution`: DEM normal stiffness k_n and sub-steps per contact time C against the
//! restitution and contact-time errors of the spring–dashpot formula (verify::restitution).

use std::time::Instant;

use super::{CaseSweep, ErrorAxis, Row, Setting};
use crate::CouplerError;
use crate::verify::Size;
use crate::verify::restitution::impact_with;

/// One line for `cosim bench sweep --list`.
pub const DESCRIPTION: &str = "DEM stiffness k_n and sub-steps per contact time C: worst restitution and contact-time error of 6 impacts vs the spring-dashpot formula";

/// Repeats of each run; the fastest is its wall time.
const REPEATS: usize = 5;

/// Runs the ladder: k_n × C, each run the six impacts of the verification case
/// (sphere–sphere and sphere–wall, e = 0.3, 0.6, 0.9), worst relative errors.
pub fn sweep(size: Size, report: &mut dyn FnMut(&Row)) -> Result<CaseSweep, CouplerError> {
    let (stiffness, courants): (&[f64], &[f64]) = match size {
        Size::Test => (&[1.0e3], &[20.0, 50.0]),
        Size::Full => (&[1.0e3, 1.0e4, 1.0e5], &[10.0, 15.0, 20.0, 30.0, 50.0, 100.0]),
    };
    let mut rows = Vec::new();
    for &k in stiffness {
        for &c in courants {
            // Worst over the six impacts; a NaN (no contact seen) stays NaN. The runs take
            // well under a millisecond, so the wall time is the fastest of REPEATS (the
            // results are identical each time).
            let worst = |a: f64, b: f64| if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) };
            let (mut e_err, mut t_err, mut wall_s) = (0.0f64, 0.0f64, f64::INFINITY);
            for _ in 0..REPEATS {
                let t0 = Instant::now();
                (e_err, t_err) = (0.0, 0.0);
                for wall in [false, true] {
                    for e in [0.3, 0.6, 0.9] {
                        let r = impact_with(k, e, wall, c)?;
                        e_err = worst(e_err, ((r.e - e) / e).abs());
                        t_err =
                            worst(t_err, ((r.t_contact_s - r.t_formula_s) / r.t_formula_s).abs());
                    }
                }
                wall_s = wall_s.min(t0.elapsed().as_secs_f64());
            }
            let row = Row::new(
                format!("k={k:.0e} C={c}"),
                vec![("k_n_n_m", Setting::Num(k)), ("substeps_per_contact", Setting::Num(c))],
                vec![("restitution_rel_error", e_err), ("contact_time_rel_error", t_err)],
                wall_s,
            );
            report(&row);
            rows.push(row);
        }
    }
    Ok(CaseSweep {
        case: "restitution".into(),
        notes: vec![
            "ladder: normal stiffness k_n (N/m) x sub-steps per contact time C (DEM step t_c/C)".into(),
            "each run: 6 head-on impacts (sphere-sphere and sphere-wall, e = 0.3/0.6/0.9; r = 5 mm, 1318 kg/m3, 0.2 m/s); errors are the worst over the 6, relative, against the exact damped-oscillator solution".into(),
            format!("wall_s: the 6 impacts together (single thread: two particles), fastest of {REPEATS} repeats (sub-millisecond runs: single timings are noise)"),
        ],
        errors: vec![
            ErrorAxis {
                metric: "restitution_rel_error".into(),
                label: "restitution: worst relative error of e".into(),
                skip_reference: false,
            },
            ErrorAxis {
                metric: "contact_time_rel_error".into(),
                label: "restitution: worst relative error of t_c".into(),
                skip_reference: false,
            },
        ],
        rows,
    })
}

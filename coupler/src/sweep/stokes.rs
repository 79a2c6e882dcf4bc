//! Sweep `stokes-layer`: cells per Stokes-layer thickness δ/Δ and the convective CFL limit
//! against the amplitude and phase errors of the exact oscillatory boundary layer.

use super::{CaseSweep, ErrorAxis, Row, Setting};
use crate::CouplerError;
use crate::verify::Size;
use crate::verify::stokes_layer::measure;

/// One line for `cosim bench sweep --list`.
pub const DESCRIPTION: &str = "Stokes' second problem: cells per layer thickness delta/dx and CFL vs the amplitude and phase error of the exact u(y, t)";

/// Runs the ladder: δ/Δ × CFL (explicit viscosity; Δt from the stability limits, so at high
/// CFL the viscous limit ν Δt/Δ² ≤ 0.15 takes over — the achieved numbers are columns).
pub fn sweep(size: Size, report: &mut dyn FnMut(&Row)) -> Result<CaseSweep, CouplerError> {
    let (resolutions, cfls, periods): (&[usize], &[f64], usize) = match size {
        Size::Test => (&[4], &[0.4, 0.8], 2),
        Size::Full => (&[2, 4, 8, 16], &[0.2, 0.4, 0.8, 1.6], 3),
    };
    let mut rows = Vec::new();
    for &r in resolutions {
        for &cfl in cfls {
            let m = measure(r, periods, None, Some(cfl))?;
            let row = Row::new(
                format!("δ/Δ={r} CFL={cfl}"),
                vec![("delta_over_dx", Setting::Num(r as f64)), ("cfl_limit", Setting::Num(cfl))],
                vec![
                    ("amplitude_error", m.amplitude_error),
                    ("phase_error", m.phase_error),
                    ("wall_shear_lead_error_deg", m.wall_shear_lead_deg - 45.0),
                    ("steps_per_period", m.steps_per_period as f64),
                    ("courant", m.courant),
                    ("viscous_number", m.viscous_number),
                ],
                m.wall_s,
            );
            report(&row);
            rows.push(row);
        }
    }
    Ok(CaseSweep {
        case: "stokes-layer".into(),
        notes: vec![
            format!("verify::stokes_layer: water, T = 5 s, U = 0.05 m/s, domain 8 delta, explicit viscosity, {periods} periods from the exact profile, last period analysed"),
            "ladder: delta/dx x the CFL limit; dt = T/ceil(T/dt_stable) with dt_stable = min(CFL dx/U, 0.15 dx^2/nu): where the viscous limit binds the CFL setting has no effect (see the courant and viscous_number columns)".into(),
            "amplitude_error: max over cells |A - A_exact|/U of the first harmonic; phase_error: max |phase - exact| as a fraction of the period".into(),
        ],
        errors: vec![
            ErrorAxis {
                metric: "amplitude_error".into(),
                label: "stokes-layer: max amplitude error / U".into(),
                skip_reference: false,
            },
            ErrorAxis {
                metric: "phase_error".into(),
                label: "stokes-layer: max phase error / period".into(),
                skip_reference: false,
            },
        ],
        rows,
    })
}

//! Sweep `projection`: the variable-density pressure solver — Dodd–Ferrante or PCG at a
//! ladder of tolerances — against a tightly converged PCG (relative residual 1e-13).

use fluid::PressureSolver;

use super::{CaseSweep, ErrorAxis, Row, Setting};
use crate::CouplerError;
use crate::verify::Size;
use crate::verify::projection::{REFERENCE_SOLVER, relative_l2, settle_blob};

/// One line for `cosim bench sweep --list`.
pub const DESCRIPTION: &str = "variable-density projection: Dodd-Ferrante and PCG at tolerances 1e-2..1e-10 vs PCG 1e-13, settling blob of density ratio 3";

/// Density ratio of the settling blob.
const RATIO: f64 = 3.0;

/// Runs the ladder on the settling blob of verify::projection.
pub fn sweep(size: Size, report: &mut dyn FnMut(&Row)) -> Result<CaseSweep, CouplerError> {
    let (n, steps, tolerances): (usize, usize, &[f64]) = match size {
        Size::Test => (16, 5, &[1e-3, 1e-8]),
        Size::Full => (32, 20, &[1e-2, 1e-4, 1e-6, 1e-8, 1e-10]),
    };
    let reference = settle_blob(n, RATIO, REFERENCE_SOLVER, steps)?;
    let mut ref_row = Row::new(
        "PCG 1e-13 (reference)".into(),
        vec![("solver", Setting::Text("PCG".into())), ("tolerance", Setting::Num(1e-13))],
        vec![
            ("velocity_rel_l2_error", 0.0),
            ("max_divergence", reference.max_divergence),
            ("cg_iterations", reference.cg_iterations as f64),
        ],
        reference.wall_s,
    );
    ref_row.reference = true;
    report(&ref_row);
    let mut rows = vec![ref_row];
    let solvers = std::iter::once(PressureSolver::DoddFerrante).chain(
        tolerances.iter().map(|&t| PressureSolver::Pcg { tolerance: t, max_iterations: 500 }),
    );
    for solver in solvers {
        let b = settle_blob(n, RATIO, solver, steps)?;
        let (name, tol, label) = match solver {
            PressureSolver::DoddFerrante => ("Dodd-Ferrante", f64::NAN, "Dodd-Ferrante".into()),
            PressureSolver::Pcg { tolerance, .. } => {
                ("PCG", tolerance, format!("PCG {tolerance:.0e}"))
            }
        };
        let row = Row::new(
            label,
            vec![("solver", Setting::Text(name.into())), ("tolerance", Setting::Num(tol))],
            vec![
                ("velocity_rel_l2_error", relative_l2(&b.velocity_m_s, &reference.velocity_m_s)),
                ("max_divergence", b.max_divergence),
                ("cg_iterations", b.cg_iterations as f64),
            ],
            b.wall_s,
        );
        report(&row);
        rows.push(row);
    }
    Ok(CaseSweep {
        case: "projection".into(),
        notes: vec![
            format!("settling blob of verify::projection: {n}^3 cells, sphere of radius L/4 and density ratio {RATIO} sinking from rest, {steps} steps of 2 ms, sheet-flow boundaries"),
            "ladder: Dodd-Ferrante (constant-coefficient FFT solve with the extrapolated pressure 2p^n - p^(n-1)) and PCG at relative-residual tolerances (max 500 iterations)".into(),
            "reference: PCG at 1e-13 (the first row); error = relative L2 difference of the final velocity field to the reference".into(),
        ],
        errors: vec![ErrorAxis {
            metric: "velocity_rel_l2_error".into(),
            label: format!("projection: rel. L2 velocity difference to PCG 1e-13 after {steps} steps"),
            skip_reference: true,
        }],
        rows,
    })
}

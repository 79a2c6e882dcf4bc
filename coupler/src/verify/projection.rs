//! Pressure projection: divergence after projection at round-off for constant and variable
//! density (ratios 1.3 and 3), and the Dodd–Ferrante splitting and a loosely converged PCG
//! against a tightly converged PCG reference.
//!
//! Setup: sheet-flow boundaries (periodic x, z; no-slip bottom, free-slip top), a heavy sphere
//! of radius L/4 (density ratio r) in water. (1) A pseudo-random, non-solenoidal velocity field
//! is projected once: max|∇·u|Δ/max|u| ≤ 1e-10 (round-off; the tolerance) for the
//! direct solver (r = 1), Dodd–Ferrante and PCG (r = 1.3, 3). (2) From rest, the sphere region
//! sinks under gravity for a number of steps with each solver; the velocity field is compared
//! with the reference PCG (relative residual 1e-13) in the relative L2 norm. The Dodd–Ferrante
//! pressure carries an O(Δt) extrapolation error (p̂ = 2pⁿ − pⁿ⁻¹), so its difference is
//! reported with a loose bound of 5 %; PCG at 1e-8 must agree to 1e-6.

use std::time::Instant;

use fluid::{Boundaries, FaceField, FluidParams, FluidSolver, FluidState, Grid, PressureSolver};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "projection";

fn pseudo(i: usize) -> f64 {
    let x = (i as u64).wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5
}

fn setup(
    n: usize,
    ratio: f64,
    solver: PressureSolver,
) -> Result<(Grid, FluidSolver, FluidState), CouplerError> {
    let l = 0.04;
    let grid = Grid::new([n; 3], l / n as f64, [0.0; 3])?;
    let params = FluidParams { pressure_solver: solver, ..FluidParams::default() };
    let rho = params.density_kg_m3;
    let s = FluidSolver::new(grid, Boundaries::sheet_flow(), params)?;
    let mut state = FluidState::at_rest(&grid, rho);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let c = grid.cell_centre_m(i, j, k);
                let r2: f64 = c.iter().map(|x| (x - 0.5 * l).powi(2)).sum();
                if r2 < (0.25 * l).powi(2) {
                    state.density_kg_m3[grid.index(i, j, k)] = ratio * rho;
                }
            }
        }
    }
    Ok((grid, s, state))
}

const REFERENCE: PressureSolver = PressureSolver::Pcg { tolerance: 1e-13, max_iterations: 500 };
const LOOSE: PressureSolver = PressureSolver::Pcg { tolerance: 1e-8, max_iterations: 500 };
const TIGHT: PressureSolver = PressureSolver::Pcg { tolerance: 1e-12, max_iterations: 500 };

fn name(s: PressureSolver) -> String {
    match s {
        PressureSolver::DoddFerrante => "Dodd-Ferrante".into(),
        PressureSolver::Pcg { tolerance, .. } => format!("PCG tol {tolerance:e}"),
    }
}

/// The tight PCG reference of the settling-blob comparison (relative residual 1e-13).
pub const REFERENCE_SOLVER: PressureSolver = REFERENCE;

/// Result of [`settle_blob`].
#[derive(Debug, Clone)]
pub struct BlobRun {
    /// Velocity field after the last step, m/s.
    pub velocity_m_s: FaceField,
    /// Max relative divergence over the run.
    pub max_divergence: f64,
    /// CG iterations in all (0 for Dodd–Ferrante).
    pub cg_iterations: usize,
    /// Wall time, s.
    pub wall_s: f64,
}

/// The settling blob: `n`³ cells, a sphere of density ratio `ratio` sinking from rest for
/// `steps` steps of 2 ms with pressure solver `solver`.
pub fn settle_blob(
    n: usize,
    ratio: f64,
    solver: PressureSolver,
    steps: usize,
) -> Result<BlobRun, CouplerError> {
    let t0 = Instant::now();
    let (grid, mut s, mut state) = setup(n, ratio, solver)?;
    let force = FaceField::zeros(&grid);
    let dt = 2e-3;
    let mut max_div = 0.0_f64;
    let mut iters = 0;
    for _ in 0..steps {
        let d = s.step(&mut state, &force, dt)?;
        max_div = max_div.max(d.divergence_relative);
        iters += d.cg_iterations;
    }
    Ok(BlobRun {
        velocity_m_s: state.velocity_m_s,
        max_divergence: max_div,
        cg_iterations: iters,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// Relative L2 difference ‖a − b‖ / ‖b‖ over all three face components.
pub fn relative_l2(a: &FaceField, b: &FaceField) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for c in 0..3 {
        for (x, y) in a.c[c].iter().zip(&b.c[c]) {
            num += (x - y) * (x - y);
            den += y * y;
        }
    }
    (num / den).sqrt()
}

/// Runs the case: 16³ at [`Size::Test`], 32³ at [`Size::Full`].
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let (n, steps) = match size {
        Size::Test => (16, 10),
        Size::Full => (32, 20),
    };
    let mut checks = Vec::new();
    // (1) One projection of a random field.
    for (ratio, solver) in [
        (1.0, PressureSolver::DoddFerrante),
        (1.3, PressureSolver::DoddFerrante),
        (1.3, TIGHT),
        (3.0, PressureSolver::DoddFerrante),
        (3.0, TIGHT),
    ] {
        let t0 = Instant::now();
        let (grid, mut s, mut state) = setup(n, ratio, solver)?;
        state.velocity_m_s.set_from(&grid, |a, x| {
            let h = ((x[0] * 1e4) as usize) * 7919
                + ((x[1] * 1e4) as usize) * 104729
                + ((x[2] * 1e4) as usize) * 1299709;
            0.1 * pseudo(h + a.index())
        });
        let d = s.project(&mut state, 1e-3)?;
        let label =
            if ratio == 1.0 { "direct (constant density)".to_string() } else { name(solver) };
        checks.push(Check::within(CASE,
            format!("max relative divergence after one projection, density ratio {ratio}, {label}, {n}^3"),
            d.divergence_relative,
            0.0,
            1e-10,
            "1",
            t0.elapsed().as_secs_f64(),
        ));
    }
    // (2) Settling blob: solvers against the tight reference.
    for ratio in [1.3, 3.0] {
        let mut fields = Vec::new();
        for solver in [REFERENCE, PressureSolver::DoddFerrante, LOOSE] {
            let b = settle_blob(n, ratio, solver, steps)?;
            fields.push((solver, b.velocity_m_s, b.max_divergence, b.cg_iterations, b.wall_s));
        }
        let (_, reference, ..) = &fields[0];
        for (solver, vel, max_div, iters, wall) in &fields[1..] {
            let diff = relative_l2(vel, reference);
            let tol = if *solver == PressureSolver::DoddFerrante { 0.05 } else { 1e-6 };
            checks.push(Check::within(CASE,
                format!(
                    "relative L2 velocity difference to PCG 1e-13 after {steps} steps, ratio {ratio}, {} ({iters} CG iterations)",
                    name(*solver)
                ),
                diff,
                0.0,
                tol,
                "1",
                *wall,
            ));
            checks.push(Check::within(
                CASE,
                format!("max relative divergence over the run, ratio {ratio}, {}", name(*solver)),
                *max_div,
                0.0,
                if *solver == PressureSolver::DoddFerrante { 1e-10 } else { 1e-6 },
                "1",
                *wall,
            ));
        }
    }
    Ok(checks)
}

//! Laminar channel flow driven by a constant body force F (the coupler's force field):
//! plane Poiseuille profile between no-slip walls, and uniform acceleration between free-slip
//! walls.
//!
//! No-slip: u(y) = F y (H − y)/(2μ) (Navier–Stokes steady state). Water, H = 1 cm, F set for
//! u_max = 1 cm/s (Re = 100), run from rest for 12 H²/(π²ν) (the slowest transient mode has
//! decayed to e^{−12}). Tolerance 0.5 % of u_max (from the issue); the scheme's expected error
//! is a uniform offset (Δ/H)² u_max (0.39 % at 16 cells, 0.1 % at 32) from the mirrored ghost
//! at the wall. The same profile with Crank–Nicolson viscosity at ν = 1e-4 m²/s (Re = 1), where
//! Δt is set by the CFL limit alone (ν Δt/Δ² ≈ 13). Free-slip: u = F t/ρ for all y; the profile must stay uniform to round-off
//! (1e-12 relative) and match F t/ρ to 1e-10.

use std::time::Instant;

use fluid::{
    Boundaries, BoundaryKind, FaceField, FluidParams, FluidSolver, FluidState, Grid,
    ViscousTreatment,
};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "channel";

/// Runs the case: 16 cells across at [`Size::Test`], 16 and 32 at [`Size::Full`].
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let ns: &[usize] = match size {
        Size::Test => &[16],
        Size::Full => &[16, 32],
    };
    let mut checks = Vec::new();
    for &ny in ns {
        checks.extend(poiseuille(ny, ViscousTreatment::Explicit, 1e-6)?);
    }
    // Viscous-limited flow (ν = 1e-4 m²/s, Re = 1): Crank–Nicolson steps at the CFL limit,
    // ν Δt/Δ² ≈ 13, about 85× the explicit viscous step.
    checks.extend(poiseuille(16, ViscousTreatment::CrankNicolson, 1e-4)?);
    checks.extend(free_slip(16)?);
    Ok(checks)
}

fn setup(
    ny: usize,
    wall: BoundaryKind,
    viscous: ViscousTreatment,
    nu: f64,
) -> Result<(Grid, FluidSolver, FluidState, FaceField, f64, f64), CouplerError> {
    let h = 0.01;
    let grid = Grid::new([2, ny, 2], h / ny as f64, [0.0; 3])?;
    let params = FluidParams {
        kinematic_viscosity_m2_s: nu,
        gravity_m_s2: [0.0; 3],
        viscous,
        ..FluidParams::default()
    };
    let mu = params.dynamic_viscosity_pa_s();
    let rho = params.density_kg_m3;
    let mut b = Boundaries::periodic();
    b.low[1] = wall;
    b.high[1] = wall;
    let solver = FluidSolver::new(grid, b, params)?;
    let state = FluidState::at_rest(&grid, rho);
    let u_max = 0.01;
    let f = 8.0 * mu * u_max / (h * h);
    let mut force = FaceField::zeros(&grid);
    force.set_from(&grid, |a, _| if a == fluid::Axis::X { f } else { 0.0 });
    Ok((grid, solver, state, force, f, mu))
}

fn poiseuille(ny: usize, viscous: ViscousTreatment, nu: f64) -> Result<Vec<Check>, CouplerError> {
    let t0 = Instant::now();
    let (grid, mut solver, mut state, force, f, mu) = setup(ny, BoundaryKind::NoSlip, viscous, nu)?;
    let h = grid.extent_m()[1];
    let t_end = 12.0 * h * h / (std::f64::consts::PI.powi(2) * nu);
    let mut max_div = 0.0_f64;
    let mut steps = 0usize;
    while state.t_s < t_end {
        steps += 1;
        // Cap: the CFL limit at the final centreline speed (fluid starts at rest).
        let dt_cfl = 0.8 * grid.dx_m / (f * h * h / (8.0 * mu));
        let dt = solver.stable_dt(&state).min(dt_cfl).min(t_end - state.t_s).max(1e-9);
        max_div = max_div.max(solver.step(&mut state, &force, dt)?.divergence_relative);
    }
    let u_max = f * h * h / (8.0 * mu);
    let mut err = 0.0_f64;
    for j in 0..ny {
        let y = grid.cell_centre_m(0, j, 0)[1];
        let exact = f * y * (h - y) / (2.0 * mu);
        err = err.max((state.velocity_m_s.c[0][grid.index(0, j, 0)] - exact).abs() / u_max);
    }
    let wall = t0.elapsed().as_secs_f64();
    let tag = format!("{ny} cells across, nu = {nu:e} m2/s, {viscous:?} viscosity, {steps} steps");
    Ok(vec![
        Check::within(
            CASE,
            format!("Poiseuille: max |u − u_exact| / u_max, {tag}"),
            err,
            0.0,
            0.005,
            "1",
            wall,
        ),
        Check::within(
            CASE,
            format!("Poiseuille: max relative divergence, {tag}"),
            max_div,
            0.0,
            1e-10,
            "1",
            wall,
        ),
    ])
}

fn free_slip(ny: usize) -> Result<Vec<Check>, CouplerError> {
    let t0 = Instant::now();
    let (grid, mut solver, mut state, force, f, _) =
        setup(ny, BoundaryKind::FreeSlip, ViscousTreatment::Explicit, 1e-6)?;
    let dt = 0.05;
    for _ in 0..200 {
        solver.step(&mut state, &force, dt)?;
    }
    let expected = f * state.t_s / 1000.0;
    let us: Vec<f64> = (0..ny).map(|j| state.velocity_m_s.c[0][grid.index(0, j, 0)]).collect();
    let mean = us.iter().sum::<f64>() / ny as f64;
    let spread = us.iter().fold(0.0_f64, |a, u| a.max((u - mean).abs())) / mean.abs();
    let wall = t0.elapsed().as_secs_f64();
    Ok(vec![
        Check::within(
            CASE,
            "free-slip: max |u − mean| / mean across the channel".into(),
            spread,
            0.0,
            1e-12,
            "1",
            wall,
        ),
        Check::within(
            CASE,
            "free-slip: mean u / (F t / ρ)".into(),
            mean / expected,
            1.0,
            1e-10,
            "1",
            wall,
        ),
    ])
}

//! Smagorinsky model: eddy viscosity against a hand-computed strain field, van Driest damping
//! against its formula, and an under-resolved Taylor–Green vortex at Re 1600 that must stay
//! bounded with monotonically decaying kinetic energy.
//!
//! (1) A linear velocity field u_i = A_ij x_j with a traceless A has the uniform strain
//! S = (A + Aᵀ)/2, so ν_t = (C_s Δ)² √(2 S:S) exactly; the second-order differences are exact
//! for linear fields, so the tolerance is round-off (1e-12 relative). (2) With a no-slip y wall
//! and a uniform wall-parallel first-cell velocity u₀, u_τ = √(ν·2u₀/Δ) and ν_t at the first
//! cell must be (C_s Δ (1 − e^{−y⁺/26}))²|S|, y⁺ = (Δ/2)u_τ/ν. (3) Taylor–Green vortex
//! u = sin x cos y cos z, v = −cos x sin y cos z on [0, 2π]³, ν = 1/1600, C_s = 0.17, to t = 10
//! on 16³ (Test) or 32³ (Full): without a model such grids cannot dissipate the cascade; with
//! it the energy must never increase from step to step, stay finite, and end below the
//! no-model run (the model adds dissipation; Brachet et al. 1983 report the DNS energy
//! decaying monotonically).

use std::f64::consts::PI;
use std::time::Instant;

use fluid::{Axis, Boundaries, FaceField, FluidParams, FluidSolver, FluidState, Grid, Smagorinsky};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "sgs";

/// Runs the case.
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let mut checks = vec![hand_strain()?, van_driest()?];
    checks.extend(tgv(match size {
        Size::Test => 16,
        Size::Full => 32,
    })?);
    Ok(checks)
}

fn hand_strain() -> Result<Check, CouplerError> {
    let t0 = Instant::now();
    let grid = Grid::new([6, 5, 7], 0.01, [0.1, -0.2, 0.3])?;
    let a = [[0.3, 1.2, -0.4], [0.5, -0.9, 0.8], [-1.1, 0.25, 0.6]];
    let mut vel = FaceField::zeros(&grid);
    let p = grid.padded();
    for kp in 0..p[2] {
        for jp in 0..p[1] {
            for ip in 0..p[0] {
                let id = ip + p[0] * (jp + p[1] * kp);
                for c in 0..3 {
                    let mut x = [
                        grid.origin_m[0] + (ip as f64 - 0.5) * grid.dx_m,
                        grid.origin_m[1] + (jp as f64 - 0.5) * grid.dx_m,
                        grid.origin_m[2] + (kp as f64 - 0.5) * grid.dx_m,
                    ];
                    x[c] -= 0.5 * grid.dx_m;
                    vel.c[c][id] = (0..3).map(|j| a[c][j] * x[j]).sum();
                }
            }
        }
    }
    let cs = 0.17;
    let mut nu_t = vec![0.0; grid.len()];
    let mut partials = vec![0.0; grid.n[2] + 2];
    fluid::sgs::eddy_viscosity(&grid, &vel, cs, None, &mut nu_t, &mut partials);
    // Hand computation: S = (A + Aᵀ)/2, |S| = √(2 S:S).
    let mut ss = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let s = 0.5 * (a[i][j] + a[j][i]);
            ss += s * s;
        }
    }
    let expected = (cs * grid.dx_m).powi(2) * (2.0 * ss).sqrt();
    let mut err = 0.0_f64;
    for k in 0..grid.n[2] {
        for j in 0..grid.n[1] {
            for i in 0..grid.n[0] {
                err = err.max((nu_t[grid.index(i, j, k)] - expected).abs() / expected);
            }
        }
    }
    Ok(Check::within(
        CASE,
        "eddy viscosity of a uniform strain field vs (Cs Δ)^2 sqrt(2 S:S), max relative error"
            .into(),
        err,
        0.0,
        1e-12,
        "1",
        t0.elapsed().as_secs_f64(),
    ))
}

fn van_driest() -> Result<Check, CouplerError> {
    let t0 = Instant::now();
    let grid = Grid::new([4, 6, 4], 1e-3, [0.0; 3])?;
    let b = Boundaries::sheet_flow();
    let nu = 1e-6;
    let u0 = 0.02;
    let mut vel = FaceField::zeros(&grid);
    // Uniform shear layer u = γ y with first-cell value u0 (γ = u0/(Δ/2)).
    vel.set_from(&grid, |a, x| if a == Axis::X { u0 * x[1] / (0.5 * grid.dx_m) } else { 0.0 });
    for c in 0..3 {
        fluid::bc::fill_velocity(&grid, &b, c, &mut vel.c[c]);
    }
    let utau = fluid::sgs::friction_velocities(&grid, &b, &vel, nu);
    let cs = 0.1;
    // A⁺ = 25, not the default 26: the check also fails if the constant passed in is ignored.
    let a_plus = 25.0;
    let mut nu_t = vec![0.0; grid.len()];
    let mut partials = vec![0.0; grid.n[2] + 2];
    let damping = fluid::sgs::VanDriest {
        utau_m_s: utau,
        nu_m2_s: nu,
        walls: fluid::sgs::no_slip_y(&b),
        a_plus,
    };
    fluid::sgs::eddy_viscosity(&grid, &vel, cs, Some(damping), &mut nu_t, &mut partials);
    // Hand computation at the first cell: |S| = γ (averaging S12² over the 4 edges: two at the
    // wall with ∂u/∂y = 2u0/Δ = γ, two above with γ), u_τ = √(ν γ).
    let gamma = u0 / (0.5 * grid.dx_m);
    let ut = (nu * gamma).sqrt();
    let yplus = 0.5 * grid.dx_m * ut / nu;
    let damp = 1.0 - (-yplus / a_plus).exp();
    let expected = (cs * grid.dx_m * damp).powi(2) * gamma;
    let got = nu_t[grid.index(1, 0, 1)];
    Ok(Check::within(
        CASE,
        format!(
            "van Driest damped eddy viscosity at the first cell (y+ = {yplus:.2}), relative error"
        ),
        (got - expected).abs() / expected,
        0.0,
        1e-12,
        "1",
        t0.elapsed().as_secs_f64(),
    ))
}

/// Runs the TGV; returns (steps with an energy increase, steps, E(10)/E(first), max ν_t).
fn tgv_run(n: usize, model: Option<Smagorinsky>) -> Result<(usize, usize, f64, f64), CouplerError> {
    let grid = Grid::new([n; 3], 2.0 * PI / n as f64, [0.0; 3])?;
    let params = FluidParams {
        density_kg_m3: 1.0,
        kinematic_viscosity_m2_s: 1.0 / 1600.0,
        gravity_m_s2: [0.0; 3],
        smagorinsky: model,
        ..FluidParams::default()
    };
    let mut solver = FluidSolver::new(grid, Boundaries::periodic(), params)?;
    let mut state = FluidState::at_rest(&grid, 1.0);
    state.velocity_m_s.set_from(&grid, |a, x| match a {
        Axis::X => x[0].sin() * x[1].cos() * x[2].cos(),
        Axis::Y => -x[0].cos() * x[1].sin() * x[2].cos(),
        Axis::Z => 0.0,
    });
    let force = FaceField::zeros(&grid);
    let mut ke_prev = f64::INFINITY;
    let mut ke0 = None;
    let mut increases = 0usize;
    let mut steps = 0usize;
    let mut max_nut = 0.0_f64;
    let t_end = 10.0;
    while state.t_s < t_end - 1e-12 {
        let dt = solver.stable_dt(&state).min(t_end - state.t_s);
        let d = solver.step(&mut state, &force, dt)?;
        if d.kinetic_energy_j > ke_prev {
            increases += 1;
        }
        ke0.get_or_insert(d.kinetic_energy_j);
        ke_prev = d.kinetic_energy_j;
        max_nut = max_nut.max(d.max_eddy_viscosity_m2_s);
        steps += 1;
    }
    Ok((increases, steps, ke_prev / ke0.unwrap_or(f64::NAN), max_nut))
}

fn tgv(n: usize) -> Result<Vec<Check>, CouplerError> {
    let t0 = Instant::now();
    let (increases, steps, ratio, max_nut) =
        tgv_run(n, Some(Smagorinsky { cs: 0.17, ..Smagorinsky::default() }))?;
    let wall = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (_, _, ratio_none, _) = tgv_run(n, None)?;
    let wall_none = t1.elapsed().as_secs_f64();
    Ok(vec![
        Check::within(
            CASE,
            format!(
                "TGV Re 1600, {n}^3: E(10) with model / E(10) without (< 1: the model dissipates)"
            ),
            ratio / ratio_none,
            0.5,
            0.5,
            "1",
            wall + wall_none,
        ),
        Check::within(
            CASE,
            format!(
                "TGV Re 1600, {n}^3, Cs 0.17: steps in which kinetic energy increased (of {steps})"
            ),
            increases as f64,
            0.0,
            0.0,
            "steps",
            wall,
        ),
        Check::within(
            CASE,
            format!(
                "TGV Re 1600, {n}^3: E(t=10)/E(first step) bounded in (0, 1) (max nu_t/nu = {:.1})",
                max_nut * 1600.0
            ),
            ratio,
            0.5,
            0.5,
            "1",
            wall,
        ),
    ])
}

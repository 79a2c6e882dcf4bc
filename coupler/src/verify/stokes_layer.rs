//! Stokes' second problem: oscillatory flow over a no-slip wall driven by the forcing term
//! ρUΩcos(Ωt) of eq. 2; amplitude and phase of u(y) and the phase lead of the wall shear.
//!
//! Exact periodic solution: u(y,t) = U[sin Ωt − e^{−η} sin(Ωt − η)], η = y/δ, δ = √(2ν/Ω);
//! the wall shear ∝ sin(Ωt + π/4) leads the free stream by 45°. Water (ν = 1e-6 m²/s),
//! T = 5 s, U = 0.6 m/s (the sheet-flow numbers), δ/Δ = 8, domain height 8δ with a free-slip
//! top (the exact shear there is e^{−8} ≈ 3e-4 of the wall value). The run starts from the exact
//! profile at t = 0 and is analysed over its last period (after one or more periods in which
//! the start-up mismatch of the discrete solution decays); the first Fourier harmonic of u at
//! every cell centre is compared with the exact one. Tolerances (from the issue): amplitude
//! within 1 % of U, phase within 1 % of the period (3.6°), wall-shear lead 45° ± 1°. The wall
//! shear is the scheme's own wall momentum flux μ(u₀ − u_ghost)/Δ = 2μu₀/Δ, the stress the
//! discrete momentum balance applies. U = 0.05 m/s: the problem is linear (convection vanishes
//! identically for this 1-D flow), so U only sets the CFL-limited step count.

use std::f64::consts::PI;
use std::time::Instant;

use fluid::{
    Boundaries, FaceField, FluidParams, FluidSolver, FluidState, Grid, Oscillatory,
    ViscousTreatment,
};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "stokes-layer";

/// Runs the case: δ/Δ = 8 and 2 periods at [`Size::Test`]; δ/Δ = 8 and 16, 3 periods at Full.
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let (resolutions, periods): (&[usize], usize) = match size {
        Size::Test => (&[8], 2),
        Size::Full => (&[8, 16], 3),
    };
    let mut checks = Vec::new();
    for &per_delta in resolutions {
        checks.extend(run_one(per_delta, periods, None)?);
    }
    // Crank–Nicolson viscosity at 200 steps per period: ν Δt/Δ² = 1.0, 7× the explicit limit.
    checks.extend(run_one(8, periods, Some(200))?);
    Ok(checks)
}

/// Measured errors of one Stokes-layer run (see [`measure`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StokesRun {
    /// Max over the cells of |amplitude − exact| / U of the first harmonic of u(y).
    pub amplitude_error: f64,
    /// Max over the cells of |phase − exact| as a fraction of the period.
    pub phase_error: f64,
    /// Wall-shear phase lead over the free stream, degrees (exact 45).
    pub wall_shear_lead_deg: f64,
    /// Max relative divergence over the run.
    pub max_divergence: f64,
    /// Steps per period.
    pub steps_per_period: usize,
    /// Viscous number ν Δt/Δ² of the run.
    pub viscous_number: f64,
    /// Convective Courant number U Δt/Δ at the free-stream peak.
    pub courant: f64,
    /// Wall time, s.
    pub wall_s: f64,
}

fn run_one(
    per_delta: usize,
    periods: usize,
    cn_steps: Option<usize>,
) -> Result<Vec<Check>, CouplerError> {
    let m = measure(per_delta, periods, cn_steps, None)?;
    let (amp_err, phase_err, lead_deg, max_div) =
        (m.amplitude_error, m.phase_error, m.wall_shear_lead_deg, m.max_divergence);
    let (wall, steps, vn) = (m.wall_s, m.steps_per_period, m.viscous_number);
    let scheme = if cn_steps.is_some() { "Crank-Nicolson" } else { "explicit" };
    let tag = format!(
        "delta/dx = {per_delta}, {steps} steps/period, {scheme} viscosity (nu dt/dx^2 = {vn:.2})"
    );
    Ok(vec![
        Check::within(
            CASE,
            format!("max amplitude error of u(y) / U, {tag}"),
            amp_err,
            0.0,
            0.01,
            "1",
            wall,
        ),
        Check::within(
            CASE,
            format!("max phase error of u(y) as a fraction of the period, {tag}"),
            phase_err,
            0.0,
            0.01,
            "1",
            wall,
        ),
        Check::within(
            CASE,
            format!("wall-shear phase lead over the free stream, {tag}"),
            lead_deg,
            45.0,
            1.0,
            "deg",
            wall,
        ),
        Check::within(
            CASE,
            format!("max relative divergence, {tag}"),
            max_div,
            0.0,
            1e-10,
            "1",
            wall,
        ),
    ])
}

/// Runs the layer at δ/Δ = `per_delta` for `periods` periods and analyses the last one;
/// `cn_steps`: Crank–Nicolson viscosity at that many steps per period (else explicit, with
/// the step from the stability limits); `cfl`: the convective limit (None: the fluid's
/// default, 0.8).
pub fn measure(
    per_delta: usize,
    periods: usize,
    cn_steps: Option<usize>,
    cfl: Option<f64>,
) -> Result<StokesRun, CouplerError> {
    let t0 = Instant::now();
    let nu = 1.0e-6;
    let (u0, period) = (0.05, 5.0);
    let omega = 2.0 * PI / period;
    let delta = (2.0 * nu / omega).sqrt();
    let dx = delta / per_delta as f64;
    let ny = 8 * per_delta;
    let grid = Grid::new([2, ny, 2], dx, [0.0; 3])?;
    let params = FluidParams {
        kinematic_viscosity_m2_s: nu,
        gravity_m_s2: [0.0; 3],
        oscillatory: Some(Oscillatory { amplitude_m_s: u0, period_s: period }),
        viscous: if cn_steps.is_some() {
            ViscousTreatment::CrankNicolson
        } else {
            ViscousTreatment::Explicit
        },
        cfl: cfl.unwrap_or(FluidParams::default().cfl),
        ..FluidParams::default()
    };
    let rho = params.density_kg_m3;
    let mut solver = FluidSolver::new(grid, Boundaries::sheet_flow(), params)?;
    let mut state = FluidState::at_rest(&grid, rho);
    let exact = |y: f64, t: f64| {
        let eta = y / delta;
        u0 * ((omega * t).sin() - (-eta).exp() * (omega * t - eta).sin())
    };
    state
        .velocity_m_s
        .set_from(&grid, |a, x| if a == fluid::Axis::X { exact(x[1], 0.0) } else { 0.0 });
    let force = FaceField::zeros(&grid);
    // Δt from the stability limits at the peak free-stream speed (t = T/4).
    let mut peak = FluidState::at_rest(&grid, rho);
    peak.velocity_m_s
        .set_from(&grid, |a, x| if a == fluid::Axis::X { exact(x[1], period / 4.0) } else { 0.0 });
    let steps = cn_steps.unwrap_or((period / solver.stable_dt(&peak)).ceil() as usize);
    let dt = period / steps as f64;
    // First harmonic of u(y) and of the wall shear over the last period (trapezoid in time).
    let mut a = vec![0.0; ny];
    let mut b = vec![0.0; ny];
    let (mut sa, mut sb) = (0.0, 0.0);
    let mut max_div = 0.0_f64;
    let sample =
        |st: &FluidState, w: f64, a: &mut [f64], b: &mut [f64], sa: &mut f64, sb: &mut f64| {
            let (s, c) = ((omega * st.t_s).sin(), (omega * st.t_s).cos());
            for j in 0..ny {
                let u = st.velocity_m_s.c[0][grid.index(0, j, 0)];
                a[j] += w * u * s;
                b[j] += w * u * c;
            }
            // The scheme's own wall stress / μ: (u₀ − u_ghost)/Δ = 2u₀/Δ.
            let shear = 2.0 * st.velocity_m_s.c[0][grid.index(0, 0, 0)] / dx;
            *sa += w * shear * s;
            *sb += w * shear * c;
        };
    for n in 0..periods * steps {
        if n == (periods - 1) * steps {
            sample(&state, 0.5, &mut a, &mut b, &mut sa, &mut sb);
        }
        let d = solver.step(&mut state, &force, dt)?;
        max_div = max_div.max(d.divergence_relative);
        if n >= (periods - 1) * steps {
            let w = if n + 1 == periods * steps { 0.5 } else { 1.0 };
            sample(&state, w, &mut a, &mut b, &mut sa, &mut sb);
        }
    }
    let norm = 2.0 / steps as f64;
    let (mut amp_err, mut phase_err) = (0.0_f64, 0.0_f64);
    for j in 0..ny {
        let (aj, bj) = (a[j] * norm, b[j] * norm);
        let eta = (j as f64 + 0.5) * dx / delta;
        let (ae, be) = (u0 * (1.0 - (-eta).exp() * eta.cos()), u0 * (-eta).exp() * eta.sin());
        amp_err = amp_err.max(((aj * aj + bj * bj).sqrt() - (ae * ae + be * be).sqrt()).abs() / u0);
        let dphi = (bj.atan2(aj) - be.atan2(ae)) / (2.0 * PI);
        phase_err = phase_err.max(dphi.abs());
        if std::env::var("STOKES_DEBUG").is_ok() {
            eprintln!(
                "j {j} eta {eta:.3} amp {:.5} exact {:.5} dphi {dphi:.5}",
                (aj * aj + bj * bj).sqrt() / u0,
                (ae * ae + be * be).sqrt() / u0
            );
        }
    }
    let lead_deg = (sb * norm).atan2(sa * norm).to_degrees();
    Ok(StokesRun {
        amplitude_error: amp_err,
        phase_error: phase_err,
        wall_shear_lead_deg: lead_deg,
        max_divergence: max_div,
        steps_per_period: steps,
        viscous_number: dt * nu / (dx * dx),
        courant: u0 * dt / dx,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

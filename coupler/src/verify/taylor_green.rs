//! Taylor–Green vortex on a 3-D periodic grid: observed order of the velocity L2 error.
//!
//! The decaying vortex u = U sin x cos y e^{−2νt}, v = −U cos x sin y e^{−2νt}, w = 0 on
//! [0, 2π]³ (uniform along z) is an exact solution of the Navier–Stokes equations (the
//! convective term is balanced by the pressure p = ρU²(cos 2x + cos 2y)/4·e^{−4νt}).
//! Run to t = 1 with Δt from the stability limits (Δt ∝ Δ, RK3 time error O(Δt³) is below the
//! O(Δ²) space error); the order between successive grids must be ≥ 1.9. Also checks that the
//! discrete kinetic energy decays (never grows) and the divergence stays at round-off. The same
//! checks run with the AB2 integrator (cfl 0.3, viscous number 0.08: its time error O(Δt²)
//! is of the order of the space error, so the observed order is again that of the scheme).

use std::f64::consts::PI;
use std::time::Instant;

use fluid::{Axis, Boundaries, FaceField, FluidParams, FluidSolver, FluidState, Grid, Integrator};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "taylor-green";
const NU: f64 = 0.1;
const U0: f64 = 1.0;
const T_END: f64 = 1.0;

fn exact(a: Axis, x: [f64; 3], t: f64) -> f64 {
    let decay = (-2.0 * NU * t).exp();
    match a {
        Axis::X => U0 * x[0].sin() * x[1].cos() * decay,
        Axis::Y => -U0 * x[0].cos() * x[1].sin() * decay,
        Axis::Z => 0.0,
    }
}

/// Result of one resolution: L2 velocity error (relative), max relative divergence, whether
/// the energy decayed monotonically.
struct Run {
    error: f64,
    max_div_rel: f64,
    monotone: bool,
}

fn run_one(n: usize, integrator: Integrator) -> Result<Run, CouplerError> {
    let grid = Grid::new([n; 3], 2.0 * PI / n as f64, [0.0; 3])?;
    let mut params = FluidParams {
        density_kg_m3: 1.0,
        kinematic_viscosity_m2_s: NU,
        gravity_m_s2: [0.0; 3],
        integrator,
        ..FluidParams::default()
    };
    if integrator == Integrator::Ab2 {
        params.cfl = 0.3;
        params.viscous_number = integrator.viscous_number();
    }
    let mut solver = FluidSolver::new(grid, Boundaries::periodic(), params)?;
    let mut state = FluidState::at_rest(&grid, 1.0);
    state.velocity_m_s.set_from(&grid, |a, x| exact(a, x, 0.0));
    let force = FaceField::zeros(&grid);
    let mut ke_prev = f64::INFINITY;
    let mut monotone = true;
    let mut max_div_rel = 0.0_f64;
    while state.t_s < T_END - 1e-12 {
        let dt = solver.stable_dt(&state).min(T_END - state.t_s);
        let d = solver.step(&mut state, &force, dt)?;
        monotone &= d.kinetic_energy_j <= ke_prev;
        ke_prev = d.kinetic_energy_j;
        max_div_rel = max_div_rel.max(d.divergence_relative);
    }
    let (mut num, mut den) = (0.0, 0.0);
    for a in [Axis::X, Axis::Y, Axis::Z] {
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let id = grid.index(i, j, k);
                    let e = exact(a, grid.face_centre_m(a, i, j, k), state.t_s);
                    num += (state.velocity_m_s.c[a.index()][id] - e).powi(2);
                    den += e * e;
                }
            }
        }
    }
    Ok(Run { error: (num / den).sqrt(), max_div_rel, monotone })
}

/// Runs the case: 8³/16³/32³ at [`Size::Test`], 16³/32³/64³ at [`Size::Full`].
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let sizes: [usize; 3] = match size {
        Size::Test => [8, 16, 32],
        Size::Full => [16, 32, 64],
    };
    let mut checks = Vec::new();
    for integrator in [Integrator::Rk3, Integrator::Ab2] {
        checks.extend(run_integrator(&sizes, integrator)?);
    }
    Ok(checks)
}

fn run_integrator(sizes: &[usize], integrator: Integrator) -> Result<Vec<Check>, CouplerError> {
    // RK3's metrics keep their names; AB2's carry the integrator.
    let tag = match integrator {
        Integrator::Rk3 => String::new(),
        other => format!(" ({})", other.name()),
    };
    let mut checks = Vec::new();
    let mut runs = Vec::new();
    for &n in sizes {
        let t = Instant::now();
        let r = run_one(n, integrator)?;
        let wall = t.elapsed().as_secs_f64();
        checks.push(Check {
            case: CASE.into(),
            metric: format!("relative L2 velocity error at t = 1, {n}^3 (reported){tag}"),
            value: r.error,
            reference: 0.0,
            tolerance: 0.05,
            unit: "1".into(),
            pass: r.error < 0.05,
            wall_s: wall,
        });
        checks.push(Check {
            case: CASE.into(),
            metric: format!("max relative divergence |div u|·Δ/max|u|, {n}^3{tag}"),
            value: r.max_div_rel,
            reference: 0.0,
            tolerance: 1e-10,
            unit: "1".into(),
            pass: r.max_div_rel <= 1e-10,
            wall_s: wall,
        });
        checks.push(Check {
            case: CASE.into(),
            metric: format!("kinetic energy never increases, {n}^3 (1 = true){tag}"),
            value: if r.monotone { 1.0 } else { 0.0 },
            reference: 1.0,
            tolerance: 0.0,
            unit: "bool".into(),
            pass: r.monotone,
            wall_s: wall,
        });
        runs.push((n, r.error, wall));
    }
    for w in runs.windows(2) {
        let order = (w[0].1 / w[1].1).ln() / 2f64.ln();
        checks.push(Check {
            case: CASE.into(),
            metric: format!(
                "observed order of the L2 error, {}^3 -> {}^3 (>= 1.9){tag}",
                w[0].0, w[1].0
            ),
            value: order,
            reference: 2.0,
            tolerance: 0.1,
            unit: "1".into(),
            pass: order >= 1.9,
            wall_s: w[0].2 + w[1].2,
        });
    }
    Ok(checks)
}

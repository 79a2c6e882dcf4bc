//! The AB2 integrator on the Taylor–Green vortex (exact decaying solution of the
//! Navier–Stokes equations): on a fixed grid its time error falls as Δt² (observed order ≥ 1.8
//! against a converged RK3 solution on the same grid, with constant and with alternating step
//! sizes, which exercise the variable-step coefficients), and the fluid acceleration it
//! reports, Dũ/Dt = (uⁿ⁺¹ − uⁿ)/Δt + β₀C(uⁿ) + β₁C(uⁿ⁻¹), is the analytic material derivative
//! −∇p/ρ + ν∇²u at mid-step to the accuracy of the scheme: within 2 % in L2, the space error
//! at 32 cells per 2π (measured 1.51 %, the same as RK3's), and within 1e-3 of RK3's own
//! Dũ/Dt on the same grid (measured 1.0e-5); leaving out the β₁C(uⁿ⁻¹) term makes the first
//! error 46 %.

use std::f64::consts::PI;

use fluid::{Axis, Boundaries, FaceField, FluidParams, FluidSolver, FluidState, Grid, Integrator};

const NU: f64 = 0.1;

fn velocity(a: Axis, x: [f64; 3], t: f64) -> f64 {
    let d = (-2.0 * NU * t).exp();
    match a {
        Axis::X => x[0].sin() * x[1].cos() * d,
        Axis::Y => -x[0].cos() * x[1].sin() * d,
        Axis::Z => 0.0,
    }
}

/// −∇p/ρ + ν∇²u of the vortex (p = (cos 2x + cos 2y)/4·e^{−4νt}, ρ = 1).
fn material_derivative(a: Axis, x: [f64; 3], t: f64) -> f64 {
    let p = (-4.0 * NU * t).exp();
    match a {
        Axis::X => 0.5 * (2.0 * x[0]).sin() * p - 2.0 * NU * velocity(a, x, t),
        Axis::Y => 0.5 * (2.0 * x[1]).sin() * p - 2.0 * NU * velocity(a, x, t),
        Axis::Z => 0.0,
    }
}

fn setup(n: usize, integrator: Integrator) -> (Grid, FluidSolver, FluidState) {
    let grid = Grid::new([n, n, 4], 2.0 * PI / n as f64, [0.0; 3]).expect("grid");
    let params = FluidParams {
        density_kg_m3: 1.0,
        kinematic_viscosity_m2_s: NU,
        gravity_m_s2: [0.0; 3],
        integrator,
        cfl: 0.3,
        viscous_number: integrator.viscous_number(),
        threads: 1,
        ..FluidParams::default()
    };
    let solver = FluidSolver::new(grid, Boundaries::periodic(), params).expect("solver");
    let mut state = FluidState::at_rest(&grid, 1.0);
    state.velocity_m_s.set_from(&grid, |a, x| velocity(a, x, 0.0));
    (grid, solver, state)
}

/// The velocity at `t_end` after steps of the sizes `dts` repeated.
fn run(n: usize, integrator: Integrator, dts: &[f64], t_end: f64) -> FaceField {
    let (_, mut solver, mut state) = setup(n, integrator);
    let force = FaceField::zeros(solver.grid());
    let mut k = 0;
    while state.t_s < t_end - 1e-12 {
        let dt = dts[k % dts.len()].min(t_end - state.t_s);
        solver.step(&mut state, &force, dt).expect("step");
        k += 1;
    }
    state.velocity_m_s
}

fn l2(a: &FaceField, b: &FaceField) -> f64 {
    (0..3)
        .map(|c| a.c[c].iter().zip(&b.c[c]).map(|(x, y)| (x - y) * (x - y)).sum::<f64>())
        .sum::<f64>()
        .sqrt()
}

#[test]
fn ab2_is_second_order_in_time() {
    let (n, t_end) = (16, 0.48);
    let reference = run(n, Integrator::Rk3, &[0.48 / 512.0], t_end);
    // Constant steps, then steps alternating between Δt and Δt/2 (ratio r = 2 and 1/2).
    for pattern in [&[1.0][..], &[1.0, 0.5][..]] {
        let errors: Vec<f64> = [0.04, 0.02, 0.01]
            .iter()
            .map(|&dt| {
                let dts: Vec<f64> = pattern.iter().map(|f| f * dt).collect();
                l2(&run(n, Integrator::Ab2, &dts, t_end), &reference)
            })
            .collect();
        for w in errors.windows(2) {
            let order = (w[0] / w[1]).log2();
            assert!(order >= 1.8, "pattern {pattern:?}: errors {errors:?}, order {order}");
        }
    }
}

#[test]
fn ab2_acceleration_is_the_material_derivative() {
    let n = 32;
    let mut accels = Vec::new();
    for integrator in [Integrator::Rk3, Integrator::Ab2] {
        let (grid, mut solver, mut state) = setup(n, integrator);
        let force = FaceField::zeros(&grid);
        let dt = 0.01;
        for _ in 0..20 {
            solver.step(&mut state, &force, dt).expect("step");
        }
        let t_mid = state.t_s - 0.5 * dt;
        let acc = solver.acceleration().clone();
        let (mut num, mut den) = (0.0, 0.0);
        for a in [Axis::X, Axis::Y] {
            for k in 0..grid.n[2] {
                for j in 0..n {
                    for i in 0..n {
                        let id = grid.index(i, j, k);
                        let e = material_derivative(a, grid.face_centre_m(a, i, j, k), t_mid);
                        num += (acc.c[a.index()][id] - e).powi(2);
                        den += e * e;
                    }
                }
            }
        }
        // The space error of the second-order scheme at 32 cells per 2π: 1.5 % for both.
        let rel = (num / den).sqrt();
        assert!(rel < 0.02, "{}: relative L2 error of Dũ/Dt {rel}", integrator.name());
        accels.push((acc, den.sqrt()));
    }
    // On the same grid the two integrators' accelerations differ only by their time errors.
    let diff = l2(&accels[0].0, &accels[1].0) / accels[0].1;
    assert!(diff < 1e-3, "AB2 against RK3: {diff}");
}

#[test]
fn a_history_of_the_wrong_size_is_an_error_not_a_panic() {
    let (grid, mut solver, mut state) = setup(8, Integrator::Ab2);
    let force = FaceField::zeros(&grid);
    solver.step(&mut state, &force, 0.01).expect("first step");
    if let Some(h) = state.ab2.as_mut() {
        h.convection_m_s2.c[1].pop();
    }
    let e = solver.step(&mut state, &force, 0.01).expect_err("refused");
    assert!(e.to_string().contains("state.ab2.convection_m_s2.y"), "{e}");
}

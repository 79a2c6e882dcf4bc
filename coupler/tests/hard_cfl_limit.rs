//! Hard case 4 of issue 8: a requested Courant number above the stable limit of the time
//! integrator. The fluid's explicit RK3 with central convection is linearly stable up to
//! Δt·(|u|+|v|+|w|)/Δ = √3 ≈ 1.73; a scene may ask for at most 1 (validate.rs `MAX_CFL`).
//! Expected: `coupling.cfl` = 1.8 (above √3) and 1.2 (above the scene cap) are refused up front
//! naming √3 and the allowed range. At the cap, cfl = 1, in an oscillatory flow started at
//! full amplitude (U = 0.5 m/s, T = 0.5 s, a 4 mm sphere on the floor, dt_max = 0.01 s), the
//! adaptive Δt holds the limit only after the start-up: the step is sized from the velocity
//! at its start (zero at t = 0, so the first step is dt_max), and the flow gains speed within
//! it, so the Courant number measured after the step (`/fluid/diagnostics` cfl) overshoots the
//! cap during the first steps — measured 1.55 and 1.66 for steps 0 and 1, then 1.21, 1.15, …
//! — but stays below the integrator's √3 (which is why scenes are capped at 1, not 1.7), decays
//! to ≤ 1.25 from step 2 and to within 5 % of the cap from step 12 on, with most steps
//! CFL-limited (Δt < dt_max) and the divergence at round-off. Thread and process mode alike.

mod hard_common;

use coupler::scene::MAX_CFL;
use hard_common::{assert_refused, box_scene, run_both_modes, scratch, sphere};

fn scene(cfl: f64) -> String {
    box_scene(
        "hard-cfl",
        0.001,
        [16, 16, 16],
        1e-3,
        &sphere(1, 0.004, 2500.0, [0.0081, 0.002, 0.0079]),
        &format!("duration_s = 0.06\ndt_max_s = 0.01\ncfl = {cfl}"),
        "[forcing.oscillatory]\nperiod_s = 0.5\nvelocity_amplitude_m_s = 0.5\n",
    )
    .replace("gravity = true", "gravity = true\noscillatory = true")
    .replace("y_max = \"no_slip\"", "y_max = \"free_slip\"")
}

#[test]
fn a_courant_number_above_the_integrator_limit_is_refused_with_the_limit() {
    let dir = scratch("cfl");
    for cfl in [1.8, 1.2] {
        let msg = assert_refused(
            &dir,
            &format!("cfl-{cfl}"),
            &scene(cfl),
            &["coupling.cfl", &format!("= {cfl} is out of range (0, {MAX_CFL}]"), "√3 ≈ 1.73"],
        );
        println!("{msg}");
    }
}

#[test]
fn at_the_cap_the_adaptive_step_holds_the_courant_limit() {
    let dir = scratch("cfl-cap");
    let (log, _) = run_both_modes(&dir, "cfl-1", &scene(MAX_CFL));
    let cfl: Vec<f64> = log.fluid.iter().map(|d| d.cfl).collect();
    let max = cfl.iter().copied().fold(0.0, f64::max);
    let limited = log.steps.iter().filter(|s| s.dt_s < 0.01 * (1.0 - 1e-9)).count();
    let div = log.fluid.iter().map(|d| d.max_div_1_s).fold(0.0, f64::max);
    println!(
        "{} steps, {limited} CFL-limited; measured Courant number per step {cfl:.3?}; max \
         {max:.4}; max divergence {div:.3e} 1/s",
        log.steps.len()
    );
    assert!(max < 3f64.sqrt(), "the start-up overshoot {max} stays below RK3's √3");
    let after = |n: usize| cfl.iter().skip(n).copied().fold(0.0, f64::max);
    assert!(after(2) <= MAX_CFL * 1.25, "the overshoot decays: {}", after(2));
    assert!(after(12) <= MAX_CFL * 1.05, "after the start-up the cap holds: {}", after(12));
    assert!(limited * 10 >= log.steps.len() * 8, "most steps CFL-limited: {limited}");
    assert!(cfl.iter().filter(|c| **c > 0.95 * MAX_CFL).count() > 10, "the limit is reached");
    // Divergence after projection at round-off: |∇·u|·Δ/U below 1e-9.
    assert!(div * 0.001 / 0.5 < 1e-9, "divergence {div} 1/s");
}

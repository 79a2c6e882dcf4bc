//! Hard case 3 of issue 8: the oscillatory forcing started impulsively at full amplitude.
//! What the code does: the fluid solver applies ρUΩcos(Ωt) from t = 0 with no ramp, to a fluid
//! at rest, so the driving acceleration jumps from 0 to its peak UΩ at the first step while the
//! free stream, U sin(Ωt), starts from rest (impulsive in acceleration, continuous in
//! velocity). `forcing.oscillatory.phase_rad` ≠ 0 is refused (the solver has no phase; before
//! this it was silently ignored). Case: U = 0.6 m/s, T = 0.5 s (UΩ = 7.5 m/s², 0.77 g), water,
//! 24 × 16 × 16 cells of 1 mm, periodic x and z, no-slip floor, free-slip lid, eight 4 mm
//! spheres of ρ_p = 2650 kg/m³ resting on the floor, over a quarter period (0 → U).
//! Expected: stable (no fault, exit 0, thread and process mode alike); divergence after each
//! projection at round-off (|∇·u|Δ/U < 1e-9); the fluid's kinetic energy follows the free
//! stream's ½ρ V (U sin Ωt)² within 10 % (the Stokes layer, δ = √(2ν/Ω) = 0.4 mm, holds back a
//! fraction δ/H ≈ 3 % of the column, the resting spheres ≈ 2 % of the volume); the spheres move
//! with the flow but no faster than the free stream.

mod hard_common;

use hard_common::{assert_refused, box_scene, run_both_modes, scratch, sphere};

const U: f64 = 0.6;
const T: f64 = 0.5;

fn scene() -> String {
    let mut particles = String::new();
    for i in 0..4 {
        for k in 0..2 {
            let x = 0.003 + 0.006 * i as f64;
            let z = 0.004 + 0.008 * k as f64;
            particles += &sphere(1 + 2 * i + k, 0.004, 2650.0, [x, 0.002, z]);
        }
    }
    box_scene(
        "hard-impulsive",
        0.001,
        [24, 16, 16],
        1e-3,
        &particles,
        &format!("duration_s = {}\ndt_max_s = 1e-3", T / 4.0),
        &format!("[forcing.oscillatory]\nperiod_s = {T}\nvelocity_amplitude_m_s = {U}\n"),
    )
    .replace("gravity = true", "gravity = true\noscillatory = true")
    .replace("y_max = \"no_slip\"", "y_max = \"free_slip\"")
}

#[test]
fn a_full_amplitude_start_of_the_oscillatory_forcing_is_stable() {
    let dir = scratch("impulsive");
    let (log, _) = run_both_modes(&dir, "impulsive", &scene());
    let omega = 2.0 * std::f64::consts::PI / T;
    let volume = 0.024 * 0.016 * 0.016;
    let mut worst: f64 = 0.0;
    for (s, d) in log.steps.iter().zip(&log.fluid) {
        let t = s.t_s + s.dt_s;
        let ke = 0.5 * 1000.0 * volume * (U * (omega * t).sin()).powi(2);
        if t > 0.2 * T / 4.0 {
            worst = worst.max((d.ke_j / ke - 1.0).abs());
        }
    }
    let div = log.fluid.iter().map(|d| d.max_div_1_s).fold(0.0, f64::max);
    let vmax = log
        .kinematics
        .iter()
        .flat_map(|k| k.velocities_m_s.as_slice().chunks(3).map(|v| v[0].abs()).collect::<Vec<_>>())
        .fold(0.0, f64::max);
    let first = &log.fluid[0];
    println!(
        "{} steps; first step: KE {:.3e} J; worst |KE/KE_free − 1| after 0.2 of the run {:.3}; \
         max divergence {div:.3e} 1/s; fastest sphere {vmax:.4} m/s (U = {U})",
        log.steps.len(),
        first.ke_j,
        worst
    );
    assert!(worst < 0.10, "kinetic energy off the free stream by {worst}");
    assert!(div * 0.001 / U < 1e-9, "divergence {div} 1/s");
    assert!(vmax > 0.0 && vmax <= U, "spheres move with the flow, no faster: {vmax}");
}

#[test]
fn a_phase_the_solver_cannot_apply_is_refused() {
    let dir = scratch("impulsive-phase");
    let s =
        scene().replace("velocity_amplitude_m_s", "phase_rad = 1.5707963\nvelocity_amplitude_m_s");
    assert_refused(&dir, "phase", &s, &["forcing.oscillatory.phase_rad", "not supported"]);
}

//! `[fluid] viscous = "crank_nicolson"` reaches the fluid solver and lifts the viscous step
//! limit. Scene: ν = 1e-4 m²/s on Δ = 1.25 mm, so explicit RK3 viscosity limits the step to
//! 0.15 Δ²/ν = 2.34 ms, below the 10 ms `dt_max_s` and the CFL limit of the slow start.
//! Expected: the explicit run's steps stay within that limit; the Crank–Nicolson run takes
//! steps at least 1.5× as long (here only the CFL and `dt_max_s` limit it) and reaches the same
//! simulated time in fewer steps, with a finite state (the coupler stops on any NaN).

use coupler::backend::build::{build_dem, build_fluid, setup_from_scene};
use coupler::driver::Coupling;
use coupler::exchange::Handover;
use coupler::scene::types::ParticleSpec;

const SCENE: &str = r#"name = "viscous"
[physics]
fluid = true
contacts = true
oscillatory = true
gravity = true
recording = false
[domain]
cell_size_m = 0.00125
cells = [16, 16, 12]
[domain.boundary]
x_min = "periodic"
x_max = "periodic"
y_min = "no_slip"
y_max = "free_slip"
z_min = "periodic"
z_max = "periodic"
[fluid]
viscosity_pa_s = 0.1
[forcing.oscillatory]
period_s = 1.0
velocity_amplitude_m_s = 0.05
[coupling]
duration_s = 1.0
dt_max_s = 0.01
"#;

/// Runs the scene (with `extra` appended to `[fluid]`) to 0.05 s; returns the steps taken and
/// the largest step.
fn run(extra: &str) -> (u64, f64) {
    let text = SCENE.replace("viscosity_pa_s = 0.1\n", &format!("viscosity_pa_s = 0.1\n{extra}"));
    let loaded =
        coupler::scene::from_text(&text, coupler::scene::SceneOrigin::Text, &std::env::temp_dir())
            .expect("scene is valid");
    let particles = vec![ParticleSpec {
        id: 1,
        diameter_m: 0.005,
        density_kg_m3: 1318.0,
        position_m: [0.01, 0.006, 0.0075],
        velocity_m_s: [0.0; 3],
        angular_velocity_rad_s: [0.0; 3],
    }];
    let (setup, opts) = setup_from_scene(&loaded, &particles, Handover::Overwrite).expect("setup");
    let f = build_fluid(&setup).expect("fluid");
    let d = build_dem(&setup).expect("dem");
    let mut c = Coupling::start(f, d, opts, None).expect("starts");
    let mut largest = 0.0f64;
    while c.t_s() < 0.05 {
        let dt = c.next_dt(0.05).expect("dt");
        largest = largest.max(dt);
        c.step(dt).expect("step");
    }
    (c.steps(), largest)
}

#[test]
fn crank_nicolson_scene_lifts_the_viscous_step_limit() {
    let limit = 0.15 * 0.00125f64.powi(2) / 1e-4;
    let (n_exp, dt_exp) = run("");
    let (n_cn, dt_cn) = run("viscous = \"crank_nicolson\"\n");
    assert!(dt_exp <= limit * (1.0 + 1e-9), "explicit step {dt_exp} above the limit {limit}");
    assert!(dt_cn >= 1.5 * dt_exp, "Crank–Nicolson step {dt_cn} against explicit {dt_exp}");
    assert!(n_cn < n_exp, "Crank–Nicolson took {n_cn} steps, explicit {n_exp}");
    eprintln!(
        "explicit: {n_exp} steps, largest {dt_exp:e} s; Crank–Nicolson: {n_cn} steps, largest {dt_cn:e} s"
    );
}

//! Hard case 2 of issue 8: very stiff contacts. Three 8 mm glass-density spheres in water (16³
//! cells, D/Δ = 4), two thrown at the floor and at each other, one falling onto them, with the
//! scene stiffness k_n = 1e4 N/m and 100× that. Expected: the sub-step count follows
//! automatically — n_sub = ceil(Δt/(t_c/C)) with t_c ∝ 1/√k_n (DESIGN §4), so 100× the
//! stiffness gives 10× the sub-steps (±1 from the ceiling) at the same Δt, read from
//! `/coupling/step` and `/dem/diagnostics` — and the run stays stable: no fault, the largest
//! overlap ratio bounded (below 1 % of the radius, and at least 5× smaller than with the
//! scene's stiffness: impact overlaps scale as 1/√k_n, 10× here), no particle faster than it
//! was thrown plus free fall. A fixed sub-step count whose DEM step Δt_max/count exceeds the
//! stable limit t_c/C is refused up front naming the limit and the least count (validate.rs);
//! that least count is accepted and used at every step. Thread and process mode alike.

mod hard_common;

use hard_common::{assert_refused, box_scene, check, read_log, run, run_both_modes, scratch};

const PARTICLES: &str = r#"
[[particles.list]]
id = 3
diameter_m = 0.008
density_kg_m3 = 2500.0
position_m = [0.008, 0.0045, 0.016]
velocity_m_s = [0.1, -0.2, 0.0]

[[particles.list]]
id = 7
diameter_m = 0.008
density_kg_m3 = 2500.0
position_m = [0.0165, 0.0045, 0.016]
velocity_m_s = [-0.1, -0.2, 0.0]

[[particles.list]]
id = 11
diameter_m = 0.008
density_kg_m3 = 2500.0
position_m = [0.016, 0.014, 0.016]
velocity_m_s = [0.0, -0.3, 0.0]
"#;

fn scene(name: &str, stiffness_n_m: f64, substeps: &str) -> String {
    box_scene(
        name,
        0.002,
        [16, 16, 16],
        1e-3,
        PARTICLES,
        &format!("duration_s = 0.04\ndt_max_s = 1e-3\n{substeps}"),
        &format!(
            "[dem]\nnormal_stiffness_n_m = {stiffness_n_m}\nrestitution = 0.5\nfriction = 0.4\n"
        ),
    )
}

/// (n_sub per step, Δt per step, largest overlap ratio, largest particle speed) of a log.
fn summary(log: &hard_common::Log) -> (Vec<u32>, Vec<f64>, f64, f64) {
    let n: Vec<u32> = log.steps.iter().map(|s| s.n_sub).collect();
    let dt: Vec<f64> = log.steps.iter().map(|s| s.dt_s).collect();
    let dem_n: Vec<u32> = log.dem.iter().map(|d| d.n_sub).collect();
    assert_eq!(n, dem_n, "/coupling/step and /dem/diagnostics agree on n_sub");
    let overlap = log.dem.iter().map(|d| d.max_overlap_ratio).fold(0.0, f64::max);
    let speed = log
        .kinematics
        .iter()
        .flat_map(|k| {
            k.velocities_m_s
                .as_slice()
                .chunks(3)
                .map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt())
                .collect::<Vec<_>>()
        })
        .fold(0.0, f64::max);
    (n, dt, overlap, speed)
}

#[test]
fn stiff_contacts_get_more_substeps_automatically_and_stay_stable() {
    let dir = scratch("stiff");
    let o = run(&dir, "base", &scene("base", 1e4, ""), "thread");
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let base = read_log(&o.log());
    let (stiff, _) = run_both_modes(&dir, "stiff", &scene("stiff", 1e6, ""));
    let (n0, dt0, ov0, v0) = summary(&base);
    let (n1, dt1, ov1, v1) = summary(&stiff);
    println!(
        "k_n 1e4: n_sub {}..{}, max overlap ratio {ov0:.3e}, max speed {v0:.3} m/s\n\
         k_n 1e6: n_sub {}..{}, max overlap ratio {ov1:.3e}, max speed {v1:.3} m/s",
        n0.iter().min().expect("steps"),
        n0.iter().max().expect("steps"),
        n1.iter().min().expect("steps"),
        n1.iter().max().expect("steps")
    );
    let mut compared = 0;
    for (i, (a, b)) in n0.iter().zip(&n1).enumerate() {
        if dt0[i] == dt1[i] {
            let r = *b as f64 / *a as f64;
            assert!((r - 10.0).abs() <= 10.0 / *a as f64 + 1e-9, "step {i}: {a} → {b}");
            compared += 1;
        }
    }
    assert!(compared > 10, "steps of equal Δt compared: {compared}");
    assert!(stiff.dem.iter().any(|d| d.contact_count > 0), "the spheres do collide");
    assert!(ov1 > 0.0 && ov1 < 0.01, "stiff overlap ratio {ov1}");
    assert!(ov1 * 5.0 < ov0, "stiffer contacts overlap less: {ov1} vs {ov0}");
    // Thrown at 0.3 m/s at most, falling < 0.02 m for 0.04 s: v < 0.3 + g·0.04 < 0.7 m/s.
    assert!(v1 < 0.7 && v0 < 0.7, "no energy gain: {v0} {v1} m/s");
}

#[test]
fn a_fixed_substep_count_above_the_stable_dem_step_is_refused_with_the_limit() {
    let dir = scratch("stiff-fixed");
    let fixed = "substep_policy = \"fixed\"\nsubstep_count = 40";
    let msg = assert_refused(
        &dir,
        "fixed-low",
        &scene("fixed-low", 1e6, fixed),
        &["coupling.substep_count", "= 40 gives a DEM step of 2.500e-5 s", "stable limit t_c/C"],
    );
    // The least count the refusal names is accepted, and used at every step.
    let least: u32 = msg
        .split("use at least ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("the refusal names the least count: {msg}"));
    let ok = format!("substep_policy = \"fixed\"\nsubstep_count = {least}");
    let c = check(&dir, "fixed-least", &scene("fixed-least", 1e6, &ok));
    assert_eq!(c.code, Some(0), "{least} sub-steps are enough: {}", c.stderr);
    let below = format!("substep_policy = \"fixed\"\nsubstep_count = {}", least - 1);
    assert_refused(&dir, "fixed-below", &scene("fixed-below", 1e6, &below), &["use at least"]);
    let (log, _) = run_both_modes(&dir, "fixed-least", &scene("fixed-least", 1e6, &ok));
    assert!(log.steps.iter().all(|s| s.n_sub == least), "fixed count used at every step");
    println!("least fixed count {least}: {msg}");
}

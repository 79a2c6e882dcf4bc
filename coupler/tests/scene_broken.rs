//! Broken scenes through the real `cosim scene check`: each mistake must exit with status 2,
//! name the field (or the file and position) in the message, and never panic.

use std::path::PathBuf;
use std::process::Command;

/// A minimal valid scene (a particle-free closed box) that each case breaks in one way.
const BASE: &str = r#"
name = "base"
[physics]
fluid = true
turbulence = false
contacts = false
gravity = true
recording = false
[domain]
cell_size_m = 0.01
cells = [8, 8, 8]
[fluid]
density_kg_m3 = 1000.0
viscosity_pa_s = 1.0e-3
[coupling]
duration_s = 1.0
"#;

/// BASE with an explicit particle list appended.
fn with_particles(extra: &str) -> String {
    format!("{}\n{extra}", BASE.replace("contacts = false", "contacts = true"))
}

fn scratch(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cosim-scene-broken-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir is writable");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("temp file is writable");
    path
}

/// Runs `cosim scene check PATH`; returns (status, stdout, stderr).
fn check(path: &std::path::Path) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["scene", "check"])
        .arg(path)
        .output()
        .expect("cosim runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn expect_invalid(name: &str, text: &str, must_contain: &[&str]) {
    let path = scratch(&format!("{name}.toml"), text);
    let (code, stdout, stderr) = check(&path);
    println!("--- {name}: exit {code}\n{stderr}");
    assert_eq!(code, 2, "{name}: expected exit 2, stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{name}: cosim panicked:\n{stderr}");
    assert!(!stdout.starts_with("ok"), "{name}: printed ok for an invalid scene");
    for m in must_contain {
        assert!(stderr.contains(m), "{name}: message lacks {m:?}:\n{stderr}");
    }
}

#[test]
fn base_scene_is_valid() {
    let path = scratch("base.toml", BASE);
    let (code, stdout, stderr) = check(&path);
    assert_eq!(code, 0, "base scene must be valid:\n{stdout}\n{stderr}");
    assert!(stdout.starts_with("ok"), "{stdout}");
}

#[test]
fn malformed_toml_reports_line_and_column() {
    let text = BASE.replace("cells = [8, 8, 8]", "cells = [8, 8, 8");
    expect_invalid("malformed", &text, &["TOML syntax error", "line "]);
}

#[test]
fn empty_file() {
    expect_invalid("empty", "", &["empty"]);
}

#[test]
fn missing_file() {
    let path = std::env::temp_dir().join("cosim-no-such-dir/no-such-scene.toml");
    let (code, _, stderr) = check(&path);
    println!("{stderr}");
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("no-such-scene.toml") && !stderr.contains("panicked"), "{stderr}");
}

#[test]
fn unknown_name_is_not_a_scene() {
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["scene", "check", "sheet-flw"])
        .output()
        .expect("cosim runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("sheet-flow-quick"), "lists the embedded scenes: {stderr}");
}

#[test]
fn unknown_key_names_path_and_allowed_keys() {
    let text = BASE.replace("cell_size_m = 0.01", "cell_size = 0.01");
    expect_invalid(
        "unknown-key",
        &text,
        &["domain.cell_size", "allowed keys in [domain]", "cell_size_m", "did you mean"],
    );
}

#[test]
fn wrong_type() {
    let text = BASE.replace("density_kg_m3 = 1000.0", "density_kg_m3 = \"water\"");
    expect_invalid("wrong-type", &text, &["fluid.density_kg_m3", "must be a number"]);
}

#[test]
fn unknown_log_compression_names_the_key_and_the_choices() {
    let text = format!("{BASE}\n[recording]\ncompression = \"zstd:40\"\n");
    expect_invalid(
        "bad-compression",
        &text,
        &["recording.compression", "'zstd:40' is not a log compression", "\"lz4\""],
    );
    // A valid choice passes.
    let ok = format!("{BASE}\n[recording]\ncompression = \"lz4\"\n");
    let (code, _, stderr) = check(&scratch("ok-compression.toml", &ok));
    assert_eq!(code, 0, "lz4 is a valid compression: {stderr}");
}

#[test]
fn negative_viscosity() {
    let text = BASE.replace("viscosity_pa_s = 1.0e-3", "viscosity_pa_s = -1.0e-3");
    expect_invalid("negative-viscosity", &text, &["fluid.viscosity_pa_s", "-0.001", "> 0"]);
}

#[test]
fn grid_too_coarse() {
    let text = with_particles(
        "[[particles.list]]\nid = 1\ndiameter_m = 0.02\ndensity_kg_m3 = 1100.0\nposition_m = [0.04, 0.04, 0.04]\n",
    );
    expect_invalid(
        "grid-too-coarse",
        &text,
        &["domain.cell_size_m", "grid too coarse", "spans 2.0 cells", "at least 4"],
    );
}

#[test]
fn overlapping_particles_named_by_id() {
    let text = with_particles(
        "[[particles.list]]\nid = 7\ndiameter_m = 0.04\ndensity_kg_m3 = 1100.0\nposition_m = [0.03, 0.03, 0.04]\n\
         [[particles.list]]\nid = 9\ndiameter_m = 0.04\ndensity_kg_m3 = 1100.0\nposition_m = [0.05, 0.03, 0.04]\n",
    );
    expect_invalid(
        "overlap",
        &text,
        &["particles 7 and 9 overlap", "particles.list[1].position_m"],
    );
}

#[test]
fn particle_outside_domain() {
    let text = with_particles(
        "[[particles.list]]\nid = 3\ndiameter_m = 0.04\ndensity_kg_m3 = 1100.0\nposition_m = [0.04, 0.01, 0.04]\n",
    );
    expect_invalid("outside", &text, &["particles.list[0].position_m[1]", "particle 3", "outside"]);
}

#[test]
fn impossible_time_steps() {
    let text =
        BASE.replace("duration_s = 1.0", "duration_s = 1.0\ndt_min_s = 0.01\ndt_max_s = 0.001");
    expect_invalid("dt", &text, &["coupling.dt_min_s", "larger than coupling.dt_max_s"]);
}

#[test]
fn time_step_below_viscous_limit() {
    // ν = 1 m²/s on Δ = 1 cm: Δ²/(6ν) ≈ 1.7e-5 s, below dt_min_s = 1e-4 s.
    let text = BASE
        .replace("viscosity_pa_s = 1.0e-3", "viscosity_pa_s = 1000.0")
        .replace("duration_s = 1.0", "duration_s = 1.0\ndt_min_s = 1.0e-4");
    expect_invalid("viscous", &text, &["coupling.dt_min_s", "impossible time step", "viscous"]);
}

#[test]
fn bad_boundary_name() {
    let text = BASE.replace("[fluid]", "[domain.boundary]\nx_min = \"wall\"\n[fluid]");
    expect_invalid(
        "boundary-name",
        &text,
        &["domain.boundary.x_min", "\"wall\"", "\"periodic\"", "\"no_slip\"", "\"free_slip\""],
    );
}

#[test]
fn half_periodic_axis() {
    let text = BASE.replace("[fluid]", "[domain.boundary]\nz_min = \"periodic\"\n[fluid]");
    expect_invalid("half-periodic", &text, &["domain.boundary.z_max", "both"]);
}

#[test]
fn shields_and_amplitude_both_given() {
    let text = BASE.replace("[fluid]", "[forcing.oscillatory]\nperiod_s = 5.0\nvelocity_amplitude_m_s = 0.5\nshields_number = 0.3\n[fluid]")
        .replace("[physics]", "[physics]\noscillatory = true")
        .replace("[domain]", "[domain.boundary]\nx_min = \"periodic\"\nx_max = \"periodic\"\n[domain]");
    expect_invalid("shields-both", &text, &["forcing.oscillatory.shields_number", "exactly one"]);
}

#[test]
fn every_error_is_reported_at_once() {
    let text = BASE
        .replace("viscosity_pa_s = 1.0e-3", "viscosity_pa_s = -1.0")
        .replace("density_kg_m3 = 1000.0", "density_kg_m3 = 0.0")
        .replace("duration_s = 1.0", "duration_s = 1.0\ncfl = 3.0");
    expect_invalid(
        "many",
        &text,
        &["3 problems", "fluid.viscosity_pa_s", "fluid.density_kg_m3", "coupling.cfl"],
    );
    let text = BASE.replace("cell_size_m", "cellsize_m").replace("duration_s", "duratoin_s");
    expect_invalid(
        "many-keys",
        &text,
        &["domain.cellsize_m", "coupling.duratoin_s", "missing required key `cell_size_m`"],
    );
}

#[test]
fn integer_field_given_a_float() {
    let text = BASE.replace("cells = [8, 8, 8]", "cells = [8, 8.5, 8]");
    expect_invalid("float-int", &text, &["domain.cells[1]", "must be an integer"]);
}

#[test]
fn fixed_substeps_above_stable_limit() {
    let text = with_particles(
        "[[particles.list]]\nid = 1\ndiameter_m = 0.04\ndensity_kg_m3 = 1100.0\nposition_m = [0.04, 0.04, 0.04]\n",
    )
    .replace("duration_s = 1.0", "duration_s = 1.0\nsubstep_policy = \"fixed\"\nsubstep_count = 1")
    .replace("[coupling]", "[dem]\nnormal_stiffness_n_m = 1.0e6\n[coupling]");
    expect_invalid(
        "fixed-substeps",
        &text,
        &["coupling.substep_count", "stable limit", "at least"],
    );
}

#[test]
fn ab2_with_a_courant_number_above_half() {
    let text = BASE
        .replace("[fluid]", "[fluid]\nintegrator = \"ab2\"")
        .replace("[coupling]", "[coupling]\ncfl = 0.8");
    expect_invalid("ab2-cfl", &text, &["coupling.cfl", "0.8", "ab2", "rk3"]);
    let ok = BASE
        .replace("[fluid]", "[fluid]\nintegrator = \"ab2\"")
        .replace("[coupling]", "[coupling]\ncfl = 0.4");
    let (code, _, stderr) = check(&scratch("ok-ab2.toml", &ok));
    assert_eq!(code, 0, "ab2 at cfl 0.4 is valid: {stderr}");
}

#[test]
fn oscillation_period_shorter_than_twenty_steps() {
    // Period 1 ms with a velocity amplitude of 0.1 m/s on Δ = 1 cm: the CFL step 0.5·0.01/0.1
    // = 0.05 s is capped by dt_max_s = 0.01 s, and 1 ms holds a tenth of one step.
    let text = BASE
        .replace("gravity = true", "gravity = true\noscillatory = true")
        .replace("duration_s = 1.0", "duration_s = 1.0\ndt_max_s = 0.01")
        .replace(
            "[coupling]",
            "[forcing.oscillatory]\nperiod_s = 0.001\nvelocity_amplitude_m_s = 0.1\n[coupling]",
        )
        .replace(
            "[fluid]",
            "[domain.boundary]\nx_min = \"periodic\"\nx_max = \"periodic\"\n[fluid]",
        );
    expect_invalid(
        "period",
        &text,
        &["forcing.oscillatory.period_s", "at least 20 steps", "coupling.dt_max_s to ≤ 5e-5"],
    );
}

#[test]
fn particle_wider_than_the_walls() {
    // An 8 cm box between no-slip walls cannot hold a 10 cm sphere, wherever it is.
    let text = with_particles(
        "[[particles.list]]\nid = 5\ndiameter_m = 0.1\ndensity_kg_m3 = 1100.0\nposition_m = [0.04, 0.04, 0.04]\n",
    );
    expect_invalid("too-wide", &text, &["particle 5", "does not fit between the walls"]);
}

/// The embedded dry bed with `(from, to)` replacements, each checked to apply.
fn bed_dry_with(edits: &[(&str, &str)]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["scene", "show", "bed-dry"])
        .output()
        .expect("cosim runs");
    let mut text = String::from_utf8(out.stdout).expect("UTF-8");
    for (from, to) in edits {
        assert!(text.contains(from), "bed-dry has {from}");
        text = text.replace(from, to);
    }
    text
}

#[test]
fn contacts_too_soft_for_the_bed_drop() {
    // The embedded dry bed in a 16 m box: a 15 mm grain inserted 16 m up lands at 17.7 m/s,
    // and k_n = 1000 N/m lets it sink 2.7 radii into the floor (it used to fail minutes into
    // settling, "outside the domain"). The same scene with its own 0.1 m box is valid.
    const BOX: (&str, &str) = ("cell_size_m = 0.00125", "cell_size_m = 0.2");
    const TALL: (&str, &str) =
        ("region_max_m = [0.1, 0.095, 0.1]", "region_max_m = [16.0, 16.0, 16.0]");
    expect_invalid(
        "drop",
        &bed_dry_with(&[BOX, TALL]),
        &["dem.normal_stiffness_n_m", "too soft", "17.709 m/s", "2.7 times its radius", "y_min"],
    );
    // The drop is to the wall, not to the bottom of the region: a 10 cm region at the top of
    // the box falls as far (it passed as a 10 cm drop before).
    let raised = bed_dry_with(&[
        BOX,
        ("region_min_m = [0.0, 0.0, 0.0]", "region_min_m = [0.0, 15.9, 0.0]"),
        ("region_max_m = [0.1, 0.095, 0.1]", "region_max_m = [0.1, 16.0, 0.1]"),
    ]);
    expect_invalid("drop-raised", &raised, &["17.709 m/s", "lower particles.bed.region_max_m[1]"]);
    // Gravity along +y: the grains fall onto the y_max wall, from the region's lower edge.
    let up = bed_dry_with(&[
        BOX,
        ("gravity_m_s2 = [0.0, -9.81, 0.0]", "gravity_m_s2 = [0.0, 9.81, 0.0]"),
    ]);
    expect_invalid(
        "drop-up",
        &up,
        &["onto the y_max wall", "17.709 m/s", "raise particles.bed.region_min_m[1]"],
    );
    // Hertz: the factor is for E (δ_max ∝ E^(−2/5)); the 5 mm grains sink 1.5 radii.
    let hertz = bed_dry_with(&[
        BOX,
        TALL,
        ("model = \"linear\"", "model = \"hertz\"\nyoung_modulus_pa = 1.0e6\npoisson_ratio = 0.3"),
        ("normal_stiffness_n_m = 1000.0", ""),
    ]);
    expect_invalid("drop-hertz", &hertz, &["dem.young_modulus_pa", "too soft", "1.5 times", "17×"]);
    // Gravity tilted 30° along the periodic x: only its y part drives grains into a wall, so
    // a 16 m long, 9.5 cm high region is valid (it was refused as an 8 m drop before).
    let tilted = bed_dry_with(&[
        BOX,
        ("gravity_m_s2 = [0.0, -9.81, 0.0]", "gravity_m_s2 = [4.905, -8.496, 0.0]"),
        ("region_max_m = [0.1, 0.095, 0.1]", "region_max_m = [16.0, 0.095, 0.1]"),
    ]);
    let (code, _, err) = check(&scratch("drop-tilted.toml", &tilted));
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = check(&scratch("bed-dry.toml", &bed_dry_with(&[])));
    assert_eq!(code, 0, "{err}");
}

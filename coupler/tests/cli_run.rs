//! `cosim run` of a small dry bed scene: the output folder holds the scene copy, the settled
//! bed (every particle inserted, all resting inside the box, below the insertion region's top)
//! and summary.json naming the stage that ran; an invalid scene exits 2 before writing; a run
//! that fails in a folder holding an earlier run leaves no summary.json or log of the earlier
//! one beside its own files; an `--out` that is a file is refused with exit 2.

use std::process::Command;

const BED: &str = r#"
name = "tiny-bed"
description = "40 spheres settled dry"
[physics]
fluid = false
contacts = true
gravity = true
recording = false
[domain]
cell_size_m = 0.005
cells = [8, 16, 8]
[domain.boundary]
x_min = "periodic"
x_max = "periodic"
z_min = "periodic"
z_max = "periodic"
[particles.bed]
seed = 7
region_min_m = [0.0, 0.0, 0.0]
region_max_m = [0.04, 0.08, 0.04]
[[particles.bed.classes]]
name = "small"
diameter_m = 0.006
count = 30
density_kg_m3 = 2500.0
[[particles.bed.classes]]
name = "large"
diameter_m = 0.01
count = 10
density_kg_m3 = 2500.0
[particles.bed.settle]
max_time_s = 5.0
ke_threshold_j_per_kg = 1.0e-6
"#;

#[test]
fn dry_bed_scene_runs_and_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("cosim-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let scene = dir.join("tiny-bed.toml");
    std::fs::write(&scene, BED).expect("write scene");
    let out_dir = dir.join("out");
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .expect("cosim runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}\n{stderr}");
    assert_eq!(out.status.code(), Some(0), "{stderr}");

    assert_eq!(std::fs::read_to_string(out_dir.join("scene.toml")).expect("scene copy"), BED);
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out_dir.join("summary.json")).expect("summary.json"),
    )
    .expect("summary.json is JSON");
    let stages = summary["stages"].as_array().expect("stages");
    assert_eq!(stages.len(), 1, "a dry scene has only the bed stage: {stages:?}");
    assert_eq!(stages[0]["name"], "bed");
    assert_eq!(stages[0]["status"], "done");
    assert!(stages[0]["steps"].as_u64().expect("steps") > 0);
    assert!(summary["wall_s"].as_f64().expect("wall_s") > 0.0);

    let bed = std::fs::read_to_string(out_dir.join("bed.csv")).expect("bed.csv");
    let rows: Vec<Vec<f64>> = bed
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("id,"))
        .map(|l| l.split(',').map(|f| f.parse().expect("number")).collect())
        .collect();
    assert_eq!(rows.len(), 40);
    let mut top: f64 = 0.0;
    for r in &rows {
        let (radius, y) = (r[2], r[5]);
        assert!(y - radius >= -1e-4, "particle below the floor: {r:?}");
        top = top.max(y + radius);
    }
    // Settled: 40 spheres (9.4 cm³ solid) on a 16 cm² floor pile up < 2.5 cm, far below the
    // 8 cm top of the insertion region.
    assert!(top < 0.03, "bed top {top} m: not settled");
}

#[test]
fn invalid_scene_exits_2_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("cosim-run-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let scene = dir.join("bad.toml");
    std::fs::write(&scene, BED.replace("count = 10", "count = -10")).expect("write");
    let out_dir = dir.join("out");
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .expect("cosim runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("particles.bed.classes[1].count"), "{stderr}");
    assert!(!out_dir.exists(), "an invalid scene must not create the output folder");
}

#[test]
fn a_failed_run_leaves_no_summary_of_the_earlier_run_and_a_file_is_no_folder() {
    let dir = std::env::temp_dir().join(format!("cosim-run-again-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let (good, bad) = (dir.join("good.toml"), dir.join("unsettled.toml"));
    std::fs::write(&good, BED).expect("write");
    // Valid, but the bed cannot settle in 1 ms: the bed stage fails at run time.
    let unsettled = BED.replace("max_time_s = 5.0", "max_time_s = 0.001");
    std::fs::write(&bad, &unsettled).expect("write");
    let out_dir = dir.join("out");
    let run = |scene: &std::path::Path, out: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_cosim"))
            .arg("run")
            .arg(scene)
            .arg("--out")
            .arg(out)
            .arg("--quiet")
            .output()
            .expect("cosim runs")
    };
    let first = run(&good, &out_dir);
    assert_eq!(first.status.code(), Some(0), "{}", String::from_utf8_lossy(&first.stderr));
    assert!(out_dir.join("summary.json").is_file());
    let second = run(&bad, &out_dir);
    let stdout = String::from_utf8_lossy(&second.stdout);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(3), "{stdout}\n{stderr}");
    assert!(stderr.contains("did not settle"), "{stderr}");
    assert!(stdout.contains("replacing the previous run") && stdout.contains("summary.json"));
    assert!(!out_dir.join("summary.json").exists(), "the earlier run's summary must be gone");
    let copy = std::fs::read_to_string(out_dir.join("scene.toml")).expect("scene copy");
    assert_eq!(copy, unsettled, "the folder holds the scene that ran last");
    // A file where the folder should be: exit 2, naming --out, the file untouched.
    let file = dir.join("a-file");
    std::fs::write(&file, "keep me").expect("write");
    let third = run(&good, &file);
    let stderr = String::from_utf8_lossy(&third.stderr);
    assert_eq!(third.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--out") && stderr.contains("not a folder"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&file).expect("file"), "keep me");
    let _ = std::fs::remove_dir_all(&dir);
}

//! `cosim run --resume DIR` after a real `kill -9`: a small coupled bed scene (generated bed,
//! LES, oscillatory flow, contacts) is killed right after its first checkpoint and resumed; the
//! resumed run ends with every fluid and DEM array and the centroid series bitwise equal to a
//! run that was never interrupted, the killed run's log is kept and the new segment is a
//! separate file. A folder without a checkpoint, and a damaged checkpoint, are refused with
//! exit status 2 and a message that names the file and the fix.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use coupler::checkpoint::Checkpoint;

const SCENE: &str = r#"name = "resume-bed"
[physics]
fluid = true
turbulence = true
rotation = true
contacts = true
oscillatory = true
gravity = true
recording = true
[domain]
cell_size_m = 0.0015
cells = [20, 40, 20]
[domain.boundary]
x_min = "periodic"
x_max = "periodic"
y_min = "no_slip"
y_max = "free_slip"
z_min = "periodic"
z_max = "periodic"
[forcing.oscillatory]
period_s = 1.0
velocity_amplitude_m_s = 0.15
[particles.bed]
seed = 11
region_min_m = [0.0, 0.0, 0.0]
region_max_m = [0.03, 0.055, 0.03]
[[particles.bed.classes]]
name = "small"
diameter_m = 0.006
count = 30
density_kg_m3 = 1318.0
[[particles.bed.classes]]
name = "large"
diameter_m = 0.009
count = 8
density_kg_m3 = 1318.0
[particles.bed.settle]
max_time_s = 5.0
ke_threshold_j_per_kg = 1.0e-6
[coupling]
duration_s = 0.3
[recording]
policy = "every_n"
every_n = 10
[output]
checkpoint_every_steps = 25
"#;

const STEPS: u64 = 300;

fn cosim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cosim"))
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cosim-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn run_to_end(scene: &Path, out: &Path) {
    let o =
        cosim().arg("run").arg(scene).arg("--out").arg(out).arg("--quiet").output().expect("runs");
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_killed_run_resumes_bitwise() {
    kill_and_resume("kill", &[]);
}

/// The same in process mode (each side a `cosim worker` child, saving and restoring its state
/// through the protocol's `save_state` / `restore_state`), against the straight thread-mode
/// run: thread and process mode are bitwise the same too.
#[test]
fn a_killed_process_mode_run_resumes_bitwise() {
    kill_and_resume("kill-process", &["--mode", "process"]);
}

/// Runs the scene straight (thread mode), and again with `mode` until its first checkpoint,
/// kills that, resumes it with `mode`, and compares.
fn kill_and_resume(name: &str, mode: &[&str]) {
    let dir = temp_dir(name);
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, SCENE).expect("scene");
    let (straight, killed) = (dir.join("straight"), dir.join("killed"));
    run_to_end(&scene, &straight);

    // Killed with SIGKILL as soon as its first checkpoint exists (step 25 of 300).
    let mut child = cosim()
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&killed)
        .arg("--quiet")
        .args(mode)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawns");
    let ckpt = killed.join("checkpoint.bin");
    let t0 = Instant::now();
    while !ckpt.is_file() {
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint appeared");
        if let Some(s) = child.try_wait().expect("waits") {
            panic!("the run ended ({s}) before its first checkpoint");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().expect("kills");
    child.wait().expect("reaped");
    let at = Checkpoint::read(&ckpt).expect("the checkpoint left by the killed run is whole");
    assert!(at.header.step < STEPS, "killed too late: checkpoint at step {}", at.header.step);
    println!("killed after the checkpoint of step {}", at.header.step);
    assert!(killed.join("run.mcap").is_file());

    let o = cosim()
        .arg("run")
        .arg("--resume")
        .arg(&killed)
        .arg("--quiet")
        .args(mode)
        .output()
        .expect("resumes");
    let stdout = String::from_utf8_lossy(&o.stdout);
    println!("{stdout}");
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains(&format!("from step {}", at.header.step)), "{stdout}");

    let a = Checkpoint::read(&straight.join("checkpoint.bin")).expect("straight checkpoint");
    let b = Checkpoint::read(&ckpt).expect("resumed checkpoint");
    assert_eq!((a.header.step, b.header.step), (STEPS, STEPS));
    assert_eq!(a.header.t_s.to_bits(), b.header.t_s.to_bits());
    assert_eq!(a.header.substeps_total, b.header.substeps_total);
    let mut diff = a.fluid.differences(&b.fluid);
    diff.extend(a.dem.differences(&b.dem));
    assert!(diff.is_empty(), "resumed run differs:\n{}", diff.join("\n"));
    let centroids = |d: &Path| std::fs::read(d.join("figures/centroids.csv")).expect("centroids");
    assert_eq!(centroids(&straight), centroids(&killed), "centroid series differ");

    // The killed run's log stays; the resumed segment is its own file, listed in the summary.
    let segment = format!("run-part2-from-step-{}.mcap", at.header.step);
    assert!(killed.join(&segment).is_file(), "no {segment}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(killed.join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    let detail = &summary["stages"][0]["detail"];
    assert_eq!(detail["resumed_from_step"], at.header.step);
    assert_eq!(detail["logs"], serde_json::json!(["run.mcap", segment]));
    let o = cosim().arg("inspect").arg(killed.join("run.mcap")).output().expect("inspects");
    assert_eq!(
        o.status.code(),
        Some(0),
        "the killed run's log reads: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn missing_or_damaged_checkpoints_are_refused() {
    let dir = temp_dir("refuse");
    let o = cosim().arg("run").arg("--resume").arg(&dir).output().expect("runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("checkpoint.bin") && err.contains("cosim run"), "{err}");

    // A checkpoint cut short (a disk that filled up, a copy interrupted).
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, SCENE.replace("duration_s = 0.3", "duration_s = 0.01")).expect("scene");
    let out = dir.join("out");
    run_to_end(&scene, &out);
    let ckpt = out.join("checkpoint.bin");
    let bytes = std::fs::read(&ckpt).expect("checkpoint");
    std::fs::write(&ckpt, &bytes[..bytes.len() / 2]).expect("truncate");
    let o = cosim().arg("run").arg("--resume").arg(&out).output().expect("runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("checkpoint.bin") && err.contains("damaged"), "{err}");
}

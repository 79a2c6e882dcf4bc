//! Each child side runs in its own process group, and the coupler kills the whole group when
//! the child times out, fails or ends: a grandchild the child started (`sleep 30` under a
//! `sh -c` side) does not outlive a real `cosim run`, whether the run stops at a timeout
//! (exit 3, "the child was stopped"), at a child that exits early (exit 3), or ends cleanly
//! (exit 0, the side being `cosim worker dem` exec'd by that shell).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// One sphere in a walled box, 5 steps of 1 ms.
const SCENE: &str = r#"name = "group"
[physics]
fluid = true
turbulence = false
rotation = true
contacts = true
oscillatory = false
gravity = true
recording = true

[domain]
cell_size_m = 0.00125
cells = [16, 16, 16]

[fluid]
density_kg_m3 = 1000.0
viscosity_pa_s = 1.0e-3

[[particles.list]]
id = 1
diameter_m = 0.005
density_kg_m3 = 1318.0
position_m = [0.01, 0.01, 0.01]

[dem]
normal_stiffness_n_m = 1000.0

[coupling]
duration_s = 0.005

[recording]
policy = "all"

[transport]
handshake_timeout_s = 1.0
step_timeout_s = 20.0
"#;

fn dir_for(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("process-guard-group").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Runs the scene with the DEM side `sh -c SCRIPT` (started in the scene's folder); returns
/// the exit code, stderr and the pid the script wrote to `grandchild.pid`.
fn run(name: &str, script: &str) -> (Option<i32>, String, u32) {
    let dir = dir_for(name);
    let cmd = ["sh", "-c", script];
    let scene = format!("{SCENE}\n[transport.dem]\nprocess = {cmd:?}\n");
    let path = dir.join("scene.toml");
    std::fs::write(&path, scene).expect("scene");
    let o = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["run", "--quiet", "--out"])
        .arg(dir.join("out"))
        .arg(&path)
        .output()
        .expect("cosim runs");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    println!("{name}: exit {:?}\n{stderr}", o.status.code());
    let pid = std::fs::read_to_string(dir.join("grandchild.pid")).expect("the script wrote a pid");
    (o.status.code(), stderr, pid.trim().parse().expect("a pid"))
}

/// Whether `pid` is a live `sleep` (not gone, not a zombie waiting for its reaper).
fn sleep_alive(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { return false };
    // "PID (COMM) STATE …"
    let Some(rest) = stat.rsplit_once(") ") else { return false };
    stat.contains("(sleep)") && !rest.1.starts_with('Z')
}

/// The grandchild must be dead within a few seconds of cosim's exit (SIGKILL is sent before
/// cosim exits; the reaper may take a moment).
fn assert_gone(pid: u32, what: &str) {
    let t0 = Instant::now();
    while sleep_alive(pid) {
        if t0.elapsed() > Duration::from_secs(5) {
            // Do not leave it behind for the next test run either.
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
            panic!("{what}: the grandchild `sleep 30` (pid {pid}) outlived the run");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_timed_out_child_is_stopped_with_its_grandchildren() {
    // The audit's `sh -c "sleep 30; true"`, with the sleep's pid written down.
    let (code, err, pid) = run("timeout", "sleep 30 & echo $! > grandchild.pid; wait $!; true");
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("no reply to `hello` within 1 s"), "{err}");
    assert!(err.contains("the child was stopped"), "{err}");
    assert_gone(pid, "timeout");
}

#[test]
fn a_child_that_exits_early_takes_its_grandchildren_with_it() {
    let (code, err, pid) =
        run("exit", "sleep 30 >/dev/null 2>&1 & echo $! > grandchild.pid; echo bye >&2; exit 7");
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("dem side") && err.contains("step 0"), "{err}");
    assert_gone(pid, "exit");
}

#[test]
fn a_clean_end_leaves_no_grandchild_behind() {
    let script = format!(
        "sleep 30 >/dev/null 2>&1 & echo $! > grandchild.pid; exec {:?} worker dem",
        env!("CARGO_BIN_EXE_cosim")
    );
    let (code, err, pid) = run("clean", &script);
    assert_eq!(code, Some(0), "{err}");
    assert_gone(pid, "clean end");
}

#[test]
fn an_interrupted_run_takes_its_children_with_it() {
    // The children are in groups of their own, so the terminal's Ctrl-C reaches only cosim:
    // on SIGINT it kills their groups (the worker and the `sleep` it left running), then dies
    // of the signal.
    use std::os::unix::process::ExitStatusExt;
    let dir = dir_for("interrupt");
    let script = format!(
        "sleep 30 >/dev/null 2>&1 & echo $! > grandchild.pid; echo $$ > child.pid; exec {:?} worker dem",
        env!("CARGO_BIN_EXE_cosim")
    );
    let cmd = ["sh", "-c", script.as_str()];
    // Long enough (20 s of 1 ms steps) to be interrupted mid-run.
    let scene = format!(
        "{}\n[transport.dem]\nprocess = {cmd:?}\n",
        SCENE.replace("duration_s = 0.005", "duration_s = 20.0")
    );
    let path = dir.join("scene.toml");
    std::fs::write(&path, scene).expect("scene");
    let mut run = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["run", "--quiet", "--out"])
        .arg(dir.join("out"))
        .arg(&path)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("cosim runs");
    let t0 = Instant::now();
    let read_pid = |name: &str| -> Option<u32> {
        std::fs::read_to_string(dir.join(name)).ok()?.trim().parse().ok()
    };
    let (grandchild, child) = loop {
        if let (Some(g), Some(c)) = (read_pid("grandchild.pid"), read_pid("child.pid")) {
            break (g, c);
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "the DEM side never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    // Let the run get going, then interrupt it as Ctrl-C would.
    std::thread::sleep(Duration::from_millis(500));
    let sent = Command::new("kill").args(["-INT", &run.id().to_string()]).status();
    assert!(sent.is_ok_and(|s| s.success()), "kill -INT");
    let status = run.wait().expect("cosim ends");
    assert_eq!(status.signal(), Some(2), "cosim dies of SIGINT: {status:?}");
    assert_gone(grandchild, "interrupt");
    let t1 = Instant::now();
    while std::path::Path::new(&format!("/proc/{child}")).exists()
        && !std::fs::read_to_string(format!("/proc/{child}/stat"))
            .unwrap_or_default()
            .contains(") Z")
    {
        assert!(t1.elapsed() < Duration::from_secs(5), "the worker (pid {child}) outlived the run");
        std::thread::sleep(Duration::from_millis(20));
    }
}

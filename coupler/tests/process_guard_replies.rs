//! The coupler checks every reply of a child process against the protocol: a `cosim worker`
//! behind a Python proxy that corrupts one field of one reply (a NaN, zero or negative stable
//! Δt, an infinite diagnostic, a reply step off by 5, a start whose two states disagree on
//! the step, a changed particle id, a particle far outside the walls, a negative mass in
//! `welcome`) stops a real `cosim run` with exit 3 and an error naming the side, the step,
//! the reply and the field (and the particle), the log is finalized with a fault record
//! saying the same, and the proxy with no corruption runs clean.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Forwards frames between cosim and `COSIM worker SIDE` (base64 bulk arrays only, so each
/// frame is one line) and corrupts the reply to the NTH (0-based) request of type REQUEST:
///   set PATH JSON        sets the field at PATH (dots) to the JSON value
///   add PATH N           adds N to the integer field at PATH
///   f64 PATH I VALUE     sets value I of the base64 f64 array at PATH
///   u32 PATH I VALUE     sets value I of the base64 u32 array at PATH
const PROXY: &str = r#"
import base64, json, struct, subprocess, sys
cosim, side, request, nth, op, path = sys.argv[1:7]
args = sys.argv[7:]
nth = int(nth)
child = subprocess.Popen([cosim, "worker", side], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
seen = {}

def edit(frame):
    keys = path.split(".")
    obj = frame
    for k in keys[:-1]:
        obj = obj[k]
    last = keys[-1]
    if op == "set":
        obj[last] = json.loads(args[0])
    elif op == "add":
        obj[last] = obj[last] + int(args[0])
    elif op in ("f64", "u32"):
        code = "d" if op == "f64" else "I"
        raw = base64.b64decode(obj[last])
        n = len(raw) // struct.calcsize(code)
        values = list(struct.unpack("<%d%s" % (n, code), raw))
        values[int(args[0])] = float(args[1]) if op == "f64" else int(args[1])
        obj[last] = base64.b64encode(struct.pack("<%d%s" % (n, code), *values)).decode()
    return frame

for line in sys.stdin.buffer:
    req = json.loads(line)
    kind = req["type"]
    if kind == "hello":
        req["bulk"] = ["base64"]
        line = (json.dumps(req) + "\n").encode()
    child.stdin.write(line)
    child.stdin.flush()
    reply = child.stdout.readline()
    if not reply:
        break
    count = seen.get(kind, 0)
    seen[kind] = count + 1
    if kind == request and count == nth:
        reply = (json.dumps(edit(json.loads(reply))) + "\n").encode()
    sys.stdout.buffer.write(reply)
    sys.stdout.buffer.flush()
    if kind == "shutdown":
        break
child.stdin.close()
sys.exit(child.wait())
"#;

/// Two spheres in a walled 20 mm box, 10 steps of 1 ms.
const SCENE: &str = r#"name = "guard"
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

[[particles.list]]
id = 2
diameter_m = 0.005
density_kg_m3 = 1318.0
position_m = [0.01, 0.0035, 0.01]

[dem]
normal_stiffness_n_m = 1000.0

[coupling]
duration_s = 0.01

[recording]
policy = "all"

[transport]
handshake_timeout_s = 20.0
step_timeout_s = 20.0
"#;

struct Run {
    code: Option<i32>,
    stderr: String,
    out: PathBuf,
}

fn dir_for(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("process-guard-replies").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Runs the scene with `side` behind the proxy, corrupting as `corrupt` says
/// (REQUEST NTH OP PATH ARGS…).
fn run(name: &str, side: &str, corrupt: &[&str]) -> Run {
    let dir = dir_for(name);
    let proxy = dir.join("proxy.py");
    std::fs::write(&proxy, PROXY).expect("proxy");
    let mut cmd = vec![
        "python3".to_string(),
        proxy.display().to_string(),
        env!("CARGO_BIN_EXE_cosim").to_string(),
        side.to_string(),
    ];
    cmd.extend(corrupt.iter().map(|s| s.to_string()));
    let scene = format!("{SCENE}\n[transport.{side}]\nprocess = {cmd:?}\n");
    let path = dir.join("scene.toml");
    std::fs::write(&path, scene).expect("scene");
    let out = dir.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["run", "--quiet", "--out"])
        .arg(&out)
        .arg(&path)
        .output()
        .expect("cosim runs");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    println!("{name}: exit {:?}\n{stderr}", o.status.code());
    Run { code: o.status.code(), stderr, out }
}

/// `cosim inspect --json` of the run's log: it must be complete; returns its first fault.
fn first_fault(r: &Run) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .arg("inspect")
        .arg(r.out.join("run.mcap"))
        .arg("--json")
        .output()
        .expect("inspect runs");
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("inspect JSON");
    assert_eq!(j["complete"], true, "the log is finalized: {j}");
    j["first_fault"].clone()
}

/// Exit 3, one `error:` line holding every piece of `texts`, and a fault record of `side`,
/// `step` and `kind`.
fn expect_fault(r: &Run, side: &str, step: u64, kind: &str, texts: &[&str]) -> serde_json::Value {
    assert_eq!(r.code, Some(3), "{}", r.stderr);
    let line = r.stderr.lines().find(|l| l.starts_with("error:")).unwrap_or_default();
    assert!(line.contains(&format!("{side} side")), "names the side: {line}");
    assert!(line.contains(&format!("step {step}")), "names the step: {line}");
    for t in texts {
        assert!(line.contains(t), "{t:?} missing in: {line}");
    }
    let f = first_fault(r);
    assert_eq!(f["side"], side, "{f}");
    assert_eq!(f["step"], step, "{f}");
    assert_eq!(f["kind"], kind, "{f}");
    f
}

#[test]
fn a_nan_stable_dt_from_the_fluid_child_stops_the_run() {
    // The exchange of step 0 reports the Δt of step 1 as NaN: before, the run went on with
    // dt_max_s (f64::min drops a NaN) and exited 0 with a clean log.
    let r = run("dt-nan", "fluid", &["exchange", "0", "set", "report.stable_dt_s", "\"NaN\""]);
    let f = expect_fault(&r, "fluid", 0, "non_finite", &["report.stable_dt_s is NaN", "exchanged"]);
    assert_eq!(f["field"], "report.stable_dt_s", "{f}");
}

#[test]
fn a_zero_or_negative_stable_dt_names_the_fluid_side_and_the_field() {
    // Before: "coupled run unstable … the flow is blowing up", naming neither side nor field.
    for (tag, value) in [("dt-zero", "0.0"), ("dt-negative", "-1.0")] {
        let r = run(tag, "fluid", &["exchange", "1", "set", "report.stable_dt_s", value]);
        let f = expect_fault(&r, "fluid", 1, "non_finite", &["report.stable_dt_s is", "> 0"]);
        assert!(!r.stderr.contains("blowing up"), "{tag}: {}", r.stderr);
        assert_eq!(f["field"], "report.stable_dt_s", "{tag}: {f}");
    }
}

#[test]
fn every_numeric_field_of_the_fluid_replies_is_checked() {
    // A diagnostic the coupler only records, and the step of the loads.
    let r =
        run("cfl-inf", "fluid", &["advance_fluid", "2", "set", "diagnostics.cfl", "\"Infinity\""]);
    let f =
        expect_fault(&r, "fluid", 2, "non_finite", &["diagnostics.cfl is inf", "fluid_advanced"]);
    assert_eq!(f["field"], "diagnostics.cfl", "{f}");
    let r = run("loads-step", "fluid", &["advance_fluid", "2", "add", "loads.step", "3"]);
    expect_fault(&r, "fluid", 2, "protocol", &["loads.step is 5", "step 2"]);
}

#[test]
fn a_dem_reply_for_the_wrong_step_is_refused() {
    // Before: accepted, exit 0.
    let r = run("kin-step", "dem", &["advance_dem", "2", "add", "kinematics.step", "5"]);
    expect_fault(&r, "dem", 2, "protocol", &["kinematics.step is 8", "must be 3", "dem_advanced"]);
    // A start that is not a resumed run's is step 0, in both of its states, and the fault
    // names the run's step (0), not the one the reply claims.
    for field in ["kinematics.step", "occupancy.step"] {
        let r = run(&format!("start-{field}"), "dem", &["start_dem", "0", "add", field, "4"]);
        expect_fault(&r, "dem", 0, "protocol", &[&format!("{field} is 4, it must be 0")]);
        assert!(r.stderr.contains("dem_started"), "{field}: {}", r.stderr);
    }
}

#[test]
fn a_changed_particle_id_is_refused_naming_the_dem_side_and_the_particle() {
    // Before: the DEM worker complained a step later about the fluid side's `loads.ids`.
    let r = run("kin-ids", "dem", &["advance_dem", "2", "u32", "kinematics.ids", "0", "777"]);
    expect_fault(&r, "dem", 2, "protocol", &["kinematics.ids", "777", "particle 1"]);
    assert!(!r.stderr.contains("loads.ids"), "{}", r.stderr);
}

#[test]
fn a_particle_outside_the_walls_is_refused_naming_it() {
    // Before: no check; the run failed a step later as "the flow is blowing up".
    let r =
        run("kin-far", "dem", &["advance_dem", "2", "f64", "kinematics.positions_m", "0", "1e6"]);
    let f = expect_fault(
        &r,
        "dem",
        2,
        "non_finite",
        &["kinematics.positions_m of particle 1 is 1000000", "outside the fluid domain"],
    );
    assert_eq!(f["particle"], 1, "{f}");
    assert_eq!(f["field"], "kinematics.positions_m", "{f}");
    assert!(!r.stderr.contains("blowing up"), "{}", r.stderr);
}

#[test]
fn the_handshake_properties_are_checked() {
    let r = run("mass-negative", "dem", &["hello", "0", "f64", "properties.mass_kg", "1", "-2.0"]);
    let f = expect_fault(&r, "dem", 0, "non_finite", &["properties.mass_kg of particle 2 is -2"]);
    assert_eq!(f["particle"], 2, "{f}");
}

#[test]
fn the_proxy_without_corruption_runs_clean() {
    for side in ["fluid", "dem"] {
        let r = run(&format!("clean-{side}"), side, &["none", "0", "set", "x", "0"]);
        assert_eq!(r.code, Some(0), "{side}: {}", r.stderr);
        assert!(first_fault(&r).is_null(), "{side}: no fault");
    }
}

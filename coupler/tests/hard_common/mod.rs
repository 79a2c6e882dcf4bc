//! Helpers shared by the hard-case tests (`hard_*.rs`): write a scene to a scratch folder, run
//! the real `cosim` binary on it in thread or process mode, and read the run's log back.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use coupler::record::read_messages;
use coupler::schema::{
    DemDiagnostics, Fault, FluidDiagnostics, HydroLoads, Message, Occupancy, ParticleKinematics,
    StepControl,
};

/// The transport modes every hard case runs in (`cosim run --mode`).
pub const MODES: [&str; 2] = ["thread", "process"];

/// A fresh, empty scratch folder for test `name`.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cosim_hard_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir is writable");
    d
}

/// What one `cosim` invocation returned.
#[derive(Debug)]
pub struct Outcome {
    /// Exit status (None when killed by a signal).
    pub code: Option<i32>,
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
    /// The output folder of a run (`--out`).
    pub out_dir: PathBuf,
}

impl Outcome {
    /// The log of the run.
    pub fn log(&self) -> PathBuf {
        self.out_dir.join("run.mcap")
    }
}

fn cosim(args: &[&str], out_dir: PathBuf) -> Outcome {
    let out = Command::new(env!("CARGO_BIN_EXE_cosim")).args(args).output().expect("cosim runs");
    Outcome {
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        out_dir,
    }
}

/// Writes `scene` as `dir/<tag>.toml` and returns its path.
pub fn write_scene(dir: &Path, tag: &str, scene: &str) -> PathBuf {
    let path = dir.join(format!("{tag}.toml"));
    std::fs::write(&path, scene).expect("write scene");
    path
}

/// `cosim run SCENE --out DIR --quiet --mode MODE` of `scene` in a fresh folder under `dir`.
pub fn run(dir: &Path, tag: &str, scene: &str, mode: &str) -> Outcome {
    let path = write_scene(dir, tag, scene);
    let out_dir = dir.join(format!("{tag}-{mode}"));
    let _ = std::fs::remove_dir_all(&out_dir);
    let p = path.display().to_string();
    let o = out_dir.display().to_string();
    cosim(&["run", &p, "--out", &o, "--quiet", "--mode", mode], out_dir)
}

/// `cosim scene check SCENE` of `scene`.
pub fn check(dir: &Path, tag: &str, scene: &str) -> Outcome {
    let path = write_scene(dir, tag, scene);
    let p = path.display().to_string();
    cosim(&["scene", "check", &p], dir.to_path_buf())
}

/// `cosim inspect LOG --json`, parsed.
pub fn inspect_json(log: &Path) -> serde_json::Value {
    let o = cosim(&["inspect", &log.display().to_string(), "--json"], PathBuf::new());
    assert_eq!(o.code, Some(0), "cosim inspect {}: {}", log.display(), o.stderr);
    serde_json::from_str(&o.stdout).expect("inspect --json prints JSON")
}

/// The messages of a run's log, by kind, in log order.
#[derive(Debug, Default)]
pub struct Log {
    /// `/coupling/step`.
    pub steps: Vec<StepControl>,
    /// `/dem/kinematics` (the first one is the initial state, step 0 at t = 0).
    pub kinematics: Vec<ParticleKinematics>,
    /// `/dem/occupancy` (the first one is the initial state).
    pub occupancy: Vec<Occupancy>,
    /// `/fluid/loads`.
    pub loads: Vec<HydroLoads>,
    /// `/fluid/diagnostics`.
    pub fluid: Vec<FluidDiagnostics>,
    /// `/dem/diagnostics`.
    pub dem: Vec<DemDiagnostics>,
    /// `/fault`.
    pub faults: Vec<Fault>,
    /// Whether the log ends cleanly (no truncation).
    pub complete: bool,
}

/// Reads and sorts the messages of `log`.
pub fn read_log(log: &Path) -> Log {
    let (messages, outcome) =
        read_messages(log).unwrap_or_else(|e| panic!("{} is readable: {e}", log.display()));
    let mut l = Log { complete: outcome.truncation.is_none(), ..Log::default() };
    for m in messages {
        match m.message {
            Message::Step(s) => l.steps.push(s),
            Message::Kinematics(k) => l.kinematics.push(k),
            Message::Occupancy(o) => l.occupancy.push(o),
            Message::Loads(x) => l.loads.push(x),
            Message::FluidDiagnostics(d) => l.fluid.push(d),
            Message::DemDiagnostics(d) => l.dem.push(d),
            Message::Fault(f) => l.faults.push(f),
            _ => {}
        }
    }
    l
}

/// Component `axis` of particle `k`'s vector in a flat xyz array.
pub fn comp(flat: &[f64], k: usize, axis: usize) -> f64 {
    flat[3 * k + axis]
}

/// Runs `scene` in every mode of [`MODES`], asserts exit 0, and checks that process mode
/// reproduces thread mode bit for bit (DESIGN §3: the transports give identical results):
/// same number of steps, same final kinematics. Returns the thread-mode log and its outcome.
pub fn run_both_modes(dir: &Path, tag: &str, scene: &str) -> (Log, Outcome) {
    let mut first: Option<(Log, Outcome)> = None;
    for mode in MODES {
        let o = run(dir, tag, scene, mode);
        println!("[{tag} --mode {mode}] exit {:?}\n{}{}", o.code, o.stdout, o.stderr);
        assert_eq!(o.code, Some(0), "{tag} --mode {mode} must run: {}", o.stderr);
        let log = read_log(&o.log());
        assert!(log.faults.is_empty(), "{tag} --mode {mode}: faults {:?}", log.faults);
        match &first {
            None => first = Some((log, o)),
            Some((l0, _)) => {
                assert_eq!(l0.steps.len(), log.steps.len(), "{tag}: step count per mode");
                let (a, b) = (
                    l0.kinematics.last().expect("kinematics"),
                    log.kinematics.last().expect("kinematics"),
                );
                assert_eq!(a, b, "{tag}: process mode must reproduce thread mode bit for bit");
            }
        }
    }
    first.expect("at least one mode")
}

/// A box periodic in x and z with no-slip floor and lid, fluid of density 1000 kg/m³ and
/// viscosity `viscosity_pa_s`, gravity on, recording policy "all", and the particles of
/// `particles_toml` (`[[particles.list]]` tables); `coupling_toml` is appended to
/// `[coupling]` (duration, dt_max, …) and `extra_toml` at the end.
pub fn box_scene(
    name: &str,
    cell_size_m: f64,
    cells: [u32; 3],
    viscosity_pa_s: f64,
    particles_toml: &str,
    coupling_toml: &str,
    extra_toml: &str,
) -> String {
    format!(
        r#"name = "{name}"
[physics]
fluid = true
contacts = true
gravity = true
recording = true

[domain]
cell_size_m = {cell_size_m}
cells = [{}, {}, {}]

[domain.boundary]
x_min = "periodic"
x_max = "periodic"
y_min = "no_slip"
y_max = "no_slip"
z_min = "periodic"
z_max = "periodic"

[fluid]
density_kg_m3 = 1000.0
viscosity_pa_s = {viscosity_pa_s}

{particles_toml}

[coupling]
{coupling_toml}

[recording]
policy = "all"

{extra_toml}
"#,
        cells[0], cells[1], cells[2]
    )
}

/// One `[[particles.list]]` sphere at rest.
pub fn sphere(id: u32, diameter_m: f64, density_kg_m3: f64, position_m: [f64; 3]) -> String {
    format!(
        "[[particles.list]]\nid = {id}\ndiameter_m = {diameter_m}\ndensity_kg_m3 = \
         {density_kg_m3}\nposition_m = [{}, {}, {}]\n",
        position_m[0], position_m[1], position_m[2]
    )
}

/// Asserts that `cosim scene check` and `cosim run` in every mode refuse `scene` with exit 2,
/// that stderr names every string of `needles`, and that no output folder is created.
/// Returns the refusal message.
pub fn assert_refused(dir: &Path, tag: &str, scene: &str, needles: &[&str]) -> String {
    let c = check(dir, tag, scene);
    println!("[{tag}: scene check] exit {:?}\n{}", c.code, c.stderr);
    assert_eq!(c.code, Some(2), "{tag}: scene check must refuse (exit 2): {}", c.stderr);
    for mode in MODES {
        let o = run(dir, tag, scene, mode);
        assert_eq!(o.code, Some(2), "{tag} --mode {mode} must be refused: {}", o.stderr);
        assert_eq!(o.stderr, c.stderr, "{tag} --mode {mode}: the same refusal as scene check");
        assert!(!o.out_dir.exists(), "{tag} --mode {mode}: a refused scene writes nothing");
        assert!(!o.stderr.contains("panicked"), "{tag}: no panic: {}", o.stderr);
    }
    for n in needles {
        assert!(c.stderr.contains(n), "{tag}: the refusal must say {n:?}: {}", c.stderr);
    }
    c.stderr
}

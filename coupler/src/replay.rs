//! Replay of one side of a coupling log (`cosim replay`): feeds the recorded inputs of the DEM or
//! the fluid side, step by step, to a freshly built backend of that side and compares its
//! outputs with the log through the [`crate::compare`] engine.
//!
//! A log written by `cosim run` rebuilds both backends on its own: it carries the scene
//! ([`SCENE_ATTACHMENT`]), the resolved initial particles ([`PARTICLES_ATTACHMENT`]) and the
//! metadata keys `policy` and `handover`. A replacement scene (`--scene`) changes the parameters
//! (friction, stiffness, viscosity …); the particles always come from the log.
//!
//! One coupling step n of the log is, in file order, the step control, the loads and fluid
//! diagnostics of step n, the kinematics and occupancy at t^{n+1}, and the DEM diagnostics of
//! step n; the initial kinematics and occupancy come before the first step control.
//!
//! - `--drive dem`: `start(grid)`, then per step `advance(recorded control, recorded loads)`;
//!   compared: kinematics, occupancy and (when recorded) the DEM diagnostics.
//! - `--drive fluid`: `start(properties, recorded initial kinematics and occupancy)`, then per
//!   step `advance(recorded control)` → compared: loads and (when recorded) fluid diagnostics;
//!   then `exchange(recorded kinematics, recorded occupancy)`.
//!
//! Steps are numbered as in the messages and in `cosim diff`: the kinematics and occupancy of
//! step n are the state at t^n (the initial state is step 0). The log is streamed: a step's
//! messages are held until the next step control arrives, then replayed and dropped.
//!
//! The log is input, and checked as such before a backend sees it (exit status 2, naming the
//! log, the channel, the step and the field): every step number follows the step sequence
//! (the kinematics and occupancy after step control n carry n + 1); every particle array has
//! one entry (three, four) per particle of the log's `particles.json`; every occupancy entry
//! names a particle of the run, a cell of its location's grid and a fraction in (0, 1]; a step
//! control has 0 < Δt ≤ 1.01 × `coupling.dt_max_s` (the longest last step the driver takes)
//! and 1 ≤ n_sub ≤ what the log's own scene could ask for at that Δt: ceil(Δt / Δt_dem) with
//! Δt_dem = t_c / [`MAX_SUBSTEP_SAFETY_FACTOR`], the stiffest contact of its particles at the
//! largest safety factor a scene may set (or `coupling.substep_count` when that is larger).
//!
//! A damaged log (a chunk that fails its CRC, see [`crate::record::reader::Damage`]) is
//! replayed up to the damage; the steps from there on cannot be, so the report is incomplete
//! ([`ReplayReport::identical`] is false, exit status 1) and says which steps were left out.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::backend::{DemBackend, FluidBackend, GridDescription, ParticleProperties, build};
use crate::compare::{Comparator, CompareOptions, CompareReport, Tolerance};
use crate::exchange::Handover;
use crate::occupancy::{GridSpec, LOCATIONS, Location};
use crate::record::reader::Damage;
use crate::record::writer::{METADATA_NAME, PARTICLES_ATTACHMENT, SCENE_ATTACHMENT};
use crate::record::{LogEvent, ReadOutcome, RecordPolicy, read_log};
use crate::scene::types::ParticleSpec;
use crate::scene::{LoadedScene, SceneOrigin};
use crate::schema::{
    Channel, DemDiagnostics, Fault, FluidDiagnostics, HydroLoads, Message, Occupancy,
    ParticleKinematics, Side, SparseFractions, StepControl,
};
use crate::substep::SubstepRequest;
use crate::transport::process::{DemProcess, FluidProcess, ProcessSpec, RunContext};

/// Which side of the log is replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Drive {
    /// The DEM side: recorded step control and loads in, kinematics/occupancy/diagnostics out.
    Dem,
    /// The fluid side: recorded step control in, loads/diagnostics out; recorded kinematics and
    /// occupancy into the exchange.
    Fluid,
}

impl Drive {
    /// `dem` or `fluid`.
    pub fn name(self) -> &'static str {
        match self {
            Drive::Dem => "dem",
            Drive::Fluid => "fluid",
        }
    }
    /// The channels its outputs are compared on, with or without the diagnostics.
    fn channels(self, diagnostics: bool) -> Vec<Channel> {
        let mut c = match self {
            Drive::Dem => vec![Channel::Kinematics, Channel::Occupancy],
            Drive::Fluid => vec![Channel::Loads],
        };
        if diagnostics {
            c.push(match self {
                Drive::Dem => Channel::DemDiagnostics,
                Drive::Fluid => Channel::FluidDiagnostics,
            });
        }
        c
    }
}

/// Which implementation of the replayed side is built.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// The in-process adapter of this build (`backend::fluid::FluidAdapter` or
    /// `backend::dem::DemAdapter`), built from the scene. The default.
    #[default]
    InProcess,
    /// This build's `cosim worker <side>` as a child process (exercises the process protocol).
    Worker,
    /// An external program speaking coupler/PROTOCOL.md: program and arguments.
    Command(Vec<String>),
}

impl BackendChoice {
    /// A short name for reports.
    pub fn name(&self) -> String {
        match self {
            BackendChoice::InProcess => "in-process".to_string(),
            BackendChoice::Worker => "cosim worker (process)".to_string(),
            BackendChoice::Command(c) => format!("process: {}", c.join(" ")),
        }
    }
}

/// What to replay and how.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// The side to replay.
    pub drive: Drive,
    /// A scene file (or embedded scene name) replacing the scene attached to the log; the
    /// particles still come from the log. Default none.
    pub scene: Option<PathBuf>,
    /// The backend to build. Default in-process.
    pub backend: BackendChoice,
    /// Tolerance of the comparison. Default bit-exact.
    pub tolerance: Tolerance,
}

impl ReplayOptions {
    /// Bit-exact replay of `drive` with the attached scene and the in-process backend.
    pub fn new(drive: Drive) -> Self {
        Self { drive, scene: None, backend: BackendChoice::InProcess, tolerance: Tolerance::EXACT }
    }
}

/// Everything a backend of either side is built from.
#[derive(Debug, Clone)]
pub struct ReplayInputs {
    /// The scene (attached, or the replacement).
    pub scene: LoadedScene,
    /// The initial particles of the run (from the log).
    pub particles: Vec<ParticleSpec>,
    /// Handover mode of eqs. 7–8 (from the log's metadata).
    pub handover: Handover,
    /// The log's recording policy.
    pub policy: RecordPolicy,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayReport {
    /// The log.
    pub log: String,
    /// The replayed side.
    pub drive: Drive,
    /// The backend that was built (`in-process`, …).
    pub backend: String,
    /// The replacement scene, if one was given.
    pub scene: Option<String>,
    /// Coupling steps replayed (advance calls).
    pub steps: u64,
    /// Messages of the log compared with the replay's.
    pub messages: u64,
    /// The log was cut off (a killed writer); the complete steps before the cut were replayed.
    pub truncated: bool,
    /// The log is damaged: it was replayed up to the damage, and the steps after it are listed
    /// in the comparison's `not_compared` (the replay is then not identical).
    #[serde(default)]
    pub damaged: bool,
    /// The comparison (labels `log` and `replay`), notes included.
    pub compare: CompareReport,
}

impl ReplayReport {
    /// Whether the replay reproduced the log (within the tolerance), every step of it.
    pub fn identical(&self) -> bool {
        self.compare.equal
    }

    /// Whether nothing differs but steps could not be replayed (a damaged log).
    pub fn incomplete(&self) -> bool {
        self.compare.verdict == crate::compare::Verdict::Incomplete
    }

    /// The human-readable report: one line when identical (plus notes), else the comparison.
    pub fn to_text(&self) -> String {
        let what = format!(
            "replay of the {} side ({} backend) of {}",
            self.drive.name(),
            self.backend,
            self.log
        );
        let tol = if self.compare.tolerance.is_exact() {
            "bit-exact".to_string()
        } else {
            format!("abs {:e}, rel {:e}", self.compare.tolerance.abs, self.compare.tolerance.rel)
        };
        if self.identical() {
            let mut o = format!(
                "identical: {} steps, {} messages ({tol}; {what}{})\n",
                self.steps,
                self.messages,
                if self.truncated { "; the log is truncated" } else { "" }
            );
            for n in &self.compare.notes {
                o.push_str(&format!("note: {n}\n"));
            }
            o
        } else if self.incomplete() {
            let mut o = format!(
                "incomplete: {} steps, {} messages replayed identical ({tol}; {what}), but the \
                 log is damaged and the steps below could not be replayed (exit status 1)\n",
                self.steps, self.messages
            );
            o.push_str(&self.compare.to_text());
            o
        } else {
            format!(
                "differs: {what}, {} steps, {} messages replayed\n{}",
                self.steps,
                self.messages,
                self.compare.to_text()
            )
        }
    }

    /// The JSON form of the comparison (`--json`).
    pub fn to_json(&self) -> String {
        self.compare.to_json()
    }
}

/// Builds the DEM backend that is replayed. Process backends plug in here.
pub fn build_dem_backend(
    choice: &BackendChoice,
    inputs: &ReplayInputs,
) -> Result<Box<dyn DemBackend>, CouplerError> {
    match choice {
        BackendChoice::InProcess => Ok(Box::new(build::build_dem(&inputs.setup()?)?)),
        _ => {
            let spec = inputs.process_spec(Side::Dem, choice)?;
            Ok(Box::new(DemProcess::spawn(&spec, &inputs.run_context())?))
        }
    }
}

/// Builds the fluid backend that is replayed. Process backends plug in here.
pub fn build_fluid_backend(
    choice: &BackendChoice,
    inputs: &ReplayInputs,
) -> Result<Box<dyn FluidBackend>, CouplerError> {
    match choice {
        BackendChoice::InProcess => Ok(Box::new(build::build_fluid(&inputs.setup()?)?)),
        _ => {
            let spec = inputs.process_spec(Side::Fluid, choice)?;
            Ok(Box::new(FluidProcess::spawn(&spec, &inputs.run_context())?))
        }
    }
}

impl ReplayInputs {
    /// What a process backend is told in its `hello`.
    pub fn run_context(&self) -> RunContext {
        RunContext {
            scene_toml: self.scene.text.clone(),
            particles: self.particles.clone(),
            handover: self.handover.name().into(),
        }
    }

    /// How to start the process backend `choice` of `side` (timeouts from the scene).
    fn process_spec(
        &self,
        side: Side,
        choice: &BackendChoice,
    ) -> Result<ProcessSpec, CouplerError> {
        let mut spec = match choice {
            BackendChoice::Command(c) => ProcessSpec::new(c.clone()),
            _ => ProcessSpec::worker(side)?,
        };
        // The child starts in the user's folder: a relative `--backend` path is theirs.
        spec.handshake_timeout_s = self.scene.scene.transport.handshake_timeout_s;
        spec.step_timeout_s = self.scene.scene.transport.step_timeout_s;
        spec.bulk = self.scene.scene.transport.bulk;
        Ok(spec)
    }

    /// The in-process build description of the scene and particles.
    pub fn setup(&self) -> Result<build::Setup, CouplerError> {
        Ok(build::setup_from_scene(&self.scene, &self.particles, self.handover)?.0)
    }

    /// What the absent fluid side sends the DEM at the handshake: the grid of the scene's
    /// fluid adapter.
    pub fn fluid_grid(&self) -> Result<GridDescription, CouplerError> {
        Ok(build::build_fluid(&self.setup()?)?.grid())
    }

    /// What the absent DEM side sends the fluid at the handshake: the particle properties of
    /// the scene's DEM adapter.
    pub fn dem_properties(&self) -> Result<ParticleProperties, CouplerError> {
        Ok(build::build_dem(&self.setup()?)?.properties())
    }
}

/// Replays `opts.drive` of the log at `log` and compares. Errors: bad input (missing or
/// unreadable log, missing attachment or metadata, a policy that did not record every step,
/// an invalid replacement scene; exit status 2 in the CLI) or a failure of the replayed backend
/// (exit status 3). A difference is not an error: see [`ReplayReport::identical`].
pub fn replay(log: &Path, opts: &ReplayOptions) -> Result<ReplayReport, CouplerError> {
    opts.tolerance.validate()?;
    if !log.is_file() {
        return Err(CouplerError::InvalidInput {
            what: format!("log {}", log.display()),
            detail: if log.exists() {
                "it is not a file; give the path of a .mcap log written by `cosim run`".into()
            } else {
                "no such file; give the path of a .mcap log written by `cosim run`".into()
            },
        });
    }
    let replacement = match &opts.scene {
        Some(p) => Some(crate::scene::load(&p.display().to_string())?),
        None => None,
    };
    let mut r = Replayer {
        log,
        opts,
        replacement,
        header: Header::default(),
        machine: None,
        current: Bundle::default(),
        in_initial: true,
        faults: Vec::new(),
        pending_damage: None,
        damage: None,
        steps_after_damage: None,
        messages_after_damage: 0,
    };
    let outcome = read_log(log, |event| r.event(event))?;
    r.finish(&outcome)
}

// ---------------------------------------------------------------------------------------------
// The streaming replayer.

/// What the log says before its messages.
#[derive(Default)]
struct Header {
    metadata: Option<BTreeMap<String, String>>,
    scene: Option<String>,
    particles: Option<Vec<u8>>,
}

/// The messages of the initial state or of one coupling step.
#[derive(Default)]
struct Bundle {
    control: Option<StepControl>,
    loads: Option<HydroLoads>,
    fluid: Option<FluidDiagnostics>,
    kinematics: Option<ParticleKinematics>,
    occupancy: Option<Occupancy>,
    dem: Option<DemDiagnostics>,
}

impl Bundle {
    /// The topics of the messages a step (or the initial state) needs but lacks.
    fn missing(&self, initial: bool, diagnostics: bool) -> Vec<&'static str> {
        let mut m = Vec::new();
        let mut need = |present: bool, c: Channel| {
            if !present {
                m.push(c.topic());
            }
        };
        if !initial {
            need(self.control.is_some(), Channel::Step);
            need(self.loads.is_some(), Channel::Loads);
            need(!diagnostics || self.fluid.is_some(), Channel::FluidDiagnostics);
        }
        need(self.kinematics.is_some(), Channel::Kinematics);
        need(self.occupancy.is_some(), Channel::Occupancy);
        if !initial {
            need(!diagnostics || self.dem.is_some(), Channel::DemDiagnostics);
        }
        m
    }
}

/// The state at t^n of the log and of the replay (DEM drive): compared together with the DEM
/// diagnostics of step n once step n is replayed.
struct DemState {
    log: (ParticleKinematics, Occupancy),
    replay: (ParticleKinematics, Occupancy),
}

/// The backend under replay.
enum Replayed {
    Dem {
        backend: Box<dyn DemBackend>,
        grid: GridDescription,
        /// Boxed: the two states are large.
        state: Box<Option<DemState>>,
    },
    Fluid {
        backend: Box<dyn FluidBackend>,
        props: ParticleProperties,
    },
}

/// The backend, the comparison so far and the step counters.
struct Machine {
    side: Replayed,
    cmp: Comparator,
    /// Whether the log records diagnostics (compared when it does).
    diagnostics: bool,
    /// The log's recording policy.
    policy: RecordPolicy,
    /// The step control expected next.
    next_step: u64,
    /// Steps replayed (advance calls).
    steps: u64,
    /// Messages of the log compared.
    messages: u64,
    /// Particles of the run (from the log's particles attachment).
    particles: usize,
    /// The fluid grid (the occupancy's cells).
    grid: GridSpec,
    /// Bounds of the step controls.
    limits: StepLimits,
}

/// The largest `coupling.substep_safety_factor` a scene may set (scene validation refuses a
/// larger one): a DEM sub-step is never shorter than t_c / this, so no step of a log needs
/// more than ceil(Δt · this / t_c) sub-steps.
pub const MAX_SUBSTEP_SAFETY_FACTOR: f64 = 1000.0;

/// What the scene a log was recorded with allows a step control to say.
struct StepLimits {
    /// `coupling.dt_max_s`.
    dt_max_s: f64,
    /// `coupling.substep_count` of a fixed sub-step policy.
    fixed: Option<u32>,
    /// The shortest DEM sub-step the scene can ask for: t_c / [`MAX_SUBSTEP_SAFETY_FACTOR`].
    dt_sub_min_s: f64,
    /// The run's DEM side was an external program (`transport.dem.process`): its stable
    /// sub-step, and so the sub-step counts it was asked for, are its own, not bounded by the
    /// built-in DEM's contact time.
    external_dem: bool,
}

impl StepLimits {
    fn of(scene: &LoadedScene, inputs: &ReplayInputs) -> Result<StepLimits, CouplerError> {
        let (mut setup, opts) = build::setup_from_scene(scene, &inputs.particles, inputs.handover)?;
        setup.dem.courant = MAX_SUBSTEP_SAFETY_FACTOR;
        let dt_sub_min_s = build::build_dem(&setup)?.properties().stable_dt_sub_s;
        let fixed = match opts.substeps {
            SubstepRequest::Fixed(n) => Some(n),
            SubstepRequest::Auto => None,
        };
        let external_dem = scene.scene.transport.dem.process.is_some();
        Ok(StepLimits { dt_max_s: opts.dt_max_s, fixed, dt_sub_min_s, external_dem })
    }

    /// The problem with a step control, if any: (field, what is wrong).
    fn problem(&self, c: &StepControl) -> Option<(&'static str, String)> {
        if !(c.dt_s.is_finite() && c.dt_s > 0.0) {
            return Some(("dt_s", format!("{} is not a positive finite time step", c.dt_s)));
        }
        // The driver stretches the last step to at most 1.01 Δt_max.
        let dt_cap = self.dt_max_s * 1.01 * (1.0 + 1e-9);
        if c.dt_s > dt_cap {
            return Some((
                "dt_s",
                format!(
                    "{} s is longer than any step of the log's scene (at most 1.01 × \
                     coupling.dt_max_s = {} s)",
                    c.dt_s,
                    self.dt_max_s * 1.01
                ),
            ));
        }
        let most = if self.external_dem {
            u32::MAX
        } else {
            crate::substep::stable_count(c.dt_s, self.dt_sub_min_s)
                .unwrap_or(u32::MAX)
                .max(self.fixed.unwrap_or(0))
        };
        if c.n_sub == 0 || c.n_sub > most {
            return Some((
                "n_sub",
                format!(
                    "{} DEM sub-steps is not what the log's scene can ask for at Δt = {} s: \
                     between 1 and {most} (the stiffest contact of its particles at the largest \
                     substep_safety_factor, {MAX_SUBSTEP_SAFETY_FACTOR}{})",
                    c.n_sub,
                    c.dt_s,
                    match self.fixed {
                        Some(n) => format!(", or its substep_count {n}"),
                        None => String::new(),
                    }
                ),
            ));
        }
        None
    }
}

const CORRUPT: &str = "the log is corrupt (damaged or edited after `cosim run` wrote it); \
                       record the run again";

/// The first non-finite value of a per-particle array: (particle id or index, value).
fn non_finite(ids: &[u32], values: &[f64], width: usize) -> Option<(String, f64)> {
    let i = values.iter().position(|v| !v.is_finite())?;
    let p = i / width.max(1);
    let who = ids.get(p).map_or_else(|| format!("index {p}"), |id| format!("id {id}"));
    Some((who, values[i]))
}

/// Checks one per-particle message: one entry of `width` values per particle, all finite.
fn particle_arrays(
    n: usize,
    ids: &[u32],
    arrays: &[(&'static str, usize, &[f64])],
) -> Option<(&'static str, String)> {
    if ids.len() != n {
        return Some(("ids", format!("{} ids for the {n} particles of the run", ids.len())));
    }
    for &(field, width, values) in arrays {
        if values.len() != width * n {
            return Some((
                field,
                format!(
                    "{} values for {n} particles (expected {}: {width} per particle)",
                    values.len(),
                    width * n
                ),
            ));
        }
        if let Some((who, v)) = non_finite(ids, values, width) {
            return Some((field, format!("{v} for particle {who} is not finite")));
        }
    }
    None
}

/// Checks one location of an occupancy message against the run's grid and particles.
fn sparse_problem(
    grid: &GridSpec,
    loc: Location,
    name: &'static str,
    s: &SparseFractions,
    n: usize,
) -> Option<(String, String)> {
    let dims = grid.dims(loc).map(|d| d as u32);
    if s.dims != dims {
        return Some((
            format!("{name}.dims"),
            format!("{:?}, the run's grid has {dims:?}", s.dims),
        ));
    }
    let len = s.fraction.len();
    if s.particle.len() != len || s.cell.len() != len {
        return Some((
            name.to_string(),
            format!(
                "{} particles, {} cells and {len} fractions (one of each per entry)",
                s.particle.len(),
                s.cell.len()
            ),
        ));
    }
    let cells = grid.len(loc);
    let (p, c, f) = (s.particle.as_slice(), s.cell.as_slice(), s.fraction.as_slice());
    for e in 0..len {
        if p[e] as usize >= n {
            return Some((
                format!("{name}.particle"),
                format!("entry {e} names particle index {}; the run has {n} particles", p[e]),
            ));
        }
        if c[e] as usize >= cells {
            return Some((
                format!("{name}.cell"),
                format!("entry {e} names cell {}; the {name} grid has {cells} cells", c[e]),
            ));
        }
        if !(f[e] > 0.0 && f[e] <= 1.0) {
            return Some((
                format!("{name}.fraction"),
                format!("entry {e} is {}, not in (0, 1]", f[e]),
            ));
        }
    }
    None
}

impl Machine {
    /// Checks a message of the log before a backend is given it or it is compared: the
    /// lengths, indices and values a `cosim run` log always has (see the module docs).
    fn check(&self, log: &Path, message: &Message, now: Option<u64>) -> Result<(), CouplerError> {
        let n = self.particles;
        let problem: Option<(String, String)> = match message {
            Message::Step(c) => self.limits.problem(c).map(|(f, d)| (f.to_string(), d)),
            Message::Kinematics(k) => particle_arrays(
                n,
                k.ids.as_slice(),
                &[
                    ("positions_m", 3, k.positions_m.as_slice()),
                    ("velocities_m_s", 3, k.velocities_m_s.as_slice()),
                    ("angular_velocities_rad_s", 3, k.angular_velocities_rad_s.as_slice()),
                    ("orientations", 4, k.orientations.as_slice()),
                ],
            )
            .map(|(f, d)| (f.to_string(), d)),
            Message::Loads(l) => particle_arrays(
                n,
                l.ids.as_slice(),
                &[("force_n", 3, l.force_n.as_slice()), ("torque_n_m", 3, l.torque_n_m.as_slice())],
            )
            .map(|(f, d)| (f.to_string(), d)),
            Message::Occupancy(o) => {
                let parts = [&o.centre, &o.face_x, &o.face_y, &o.face_z];
                let names = ["centre", "face_x", "face_y", "face_z"];
                LOCATIONS
                    .into_iter()
                    .zip(names)
                    .zip(parts)
                    .find_map(|((loc, name), s)| sparse_problem(&self.grid, loc, name, s, n))
            }
            _ => None,
        };
        let Some((field, detail)) = problem else { return Ok(()) };
        let step = message.step().map_or_else(String::new, |s| format!(" of step {s}"));
        let within = match (message, now) {
            (Message::Step(_), _) | (_, None) => String::new(),
            (_, Some(s)) => format!(" (after the step control of step {s})"),
        };
        Err(bad_log(
            log,
            format!(
                "the {} message{step}{within}, field {field}: {detail}; {CORRUPT}",
                message.channel().topic()
            ),
        ))
    }
}

/// Checks the step of a kinematics or occupancy message: the state after step control n is
/// that of step n + 1 (the initial state, before any step control, is step 0).
fn check_state_step(
    log: &Path,
    channel: Channel,
    got: u64,
    now: Option<u64>,
) -> Result<(), CouplerError> {
    let expected = now.map_or(Some(0), |s| s.checked_add(1));
    if Some(got) == expected {
        return Ok(());
    }
    let place = match now {
        Some(s) => format!(
            "after the step control of step {s}, where the state of step {} belongs",
            s.saturating_add(1)
        ),
        None => {
            "before the first step control, where the initial state (step 0) belongs".to_string()
        }
    };
    Err(bad_log(
        log,
        format!(
            "a {} message of step {got} {place}: the step sequence is broken; {CORRUPT}",
            channel.topic()
        ),
    ))
}

struct Replayer<'a> {
    log: &'a Path,
    opts: &'a ReplayOptions,
    replacement: Option<LoadedScene>,
    header: Header,
    machine: Option<Machine>,
    current: Bundle,
    /// No step control seen yet: messages belong to the initial state.
    in_initial: bool,
    faults: Vec<Fault>,
    /// A damaged stretch before the summary, read past: the first break of the step
    /// sequence after it is what it lost, and the replay stops there.
    pending_damage: Option<Damage>,
    /// The damage at which the replay stopped.
    damage: Option<Damage>,
    /// The first and last step control read after the replay stopped (not replayed).
    steps_after_damage: Option<[u64; 2]>,
    /// Messages read after the pending damage.
    messages_after_damage: u64,
}

/// Why a message was not taken.
enum Refusal {
    /// The log is invalid, or the backend failed: the replay stops with this error.
    Error(CouplerError),
    /// The step sequence is broken (a step, or a message of a step, is missing or out of
    /// place): after damage, that is what the damage lost; otherwise the log is invalid.
    Gap(CouplerError),
}

impl From<CouplerError> for Refusal {
    fn from(e: CouplerError) -> Self {
        Refusal::Error(e)
    }
}

fn bad_log(log: &Path, detail: impl Into<String>) -> CouplerError {
    CouplerError::InvalidInput { what: format!("log {}", log.display()), detail: detail.into() }
}

const NOT_BY_RUN: &str = "the log was written by an older cosim or not by `cosim run` (record \
                          it again with this version's `cosim run`)";

const RECORD_ALL: &str = "record with [recording] policy = \"all\" or \"exchange\" to replay";

/// What to do about a missing message: re-record, unless the policy should have kept it.
fn missing_hint(policy: Option<RecordPolicy>) -> String {
    match policy {
        Some(p @ (RecordPolicy::All | RecordPolicy::Exchange | RecordPolicy::Every(1))) => format!(
            "its policy {p} records every step, so the log was damaged or edited, or {NOT_BY_RUN}"
        ),
        _ => RECORD_ALL.to_string(),
    }
}

impl Replayer<'_> {
    fn event(&mut self, event: LogEvent<'_>) -> Result<(), CouplerError> {
        if self.damage.is_some() {
            // Past the damage nothing is replayed: only the step numbers are noted, to say which
            // steps were left out.
            if let LogEvent::Message { channel, data, .. } = event
                && Channel::from_topic(&channel.topic) == Some(Channel::Step)
                && let Ok(Message::Step(c)) = Message::decode_json(Channel::Step, data)
            {
                let [first, last] = self.steps_after_damage.get_or_insert([c.step, c.step]);
                *first = (*first).min(c.step);
                *last = (*last).max(c.step);
            }
            return Ok(());
        }
        match event {
            LogEvent::Damaged(d) if !d.in_summary && self.pending_damage.is_none() => {
                self.pending_damage = Some(d.clone());
            }
            LogEvent::Damaged(_) => {}
            LogEvent::Metadata { name, entries } if name == METADATA_NAME => {
                crate::record::check_log_schema(self.log, entries)?;
                let m = self.header.metadata.get_or_insert_with(BTreeMap::new);
                m.extend(entries.iter().map(|(k, v)| (k.clone(), v.clone())));
            }
            LogEvent::Attachment(a) if a.name == SCENE_ATTACHMENT => {
                self.header.scene = Some(String::from_utf8_lossy(&a.data).into_owned());
            }
            LogEvent::Attachment(a) if a.name == PARTICLES_ATTACHMENT => {
                self.header.particles = Some(a.data.clone());
            }
            LogEvent::Message { channel, sequence, data, .. } => {
                let Some(c) = Channel::from_topic(&channel.topic) else { return Ok(()) };
                let wanted = matches!(
                    c,
                    Channel::Step
                        | Channel::Loads
                        | Channel::FluidDiagnostics
                        | Channel::Kinematics
                        | Channel::Occupancy
                        | Channel::DemDiagnostics
                        | Channel::Fault
                );
                if wanted {
                    let message = Message::decode_json(c, data).map_err(|e| {
                        bad_log(
                            self.log,
                            format!("message sequence {sequence} on {}: {e}", channel.topic),
                        )
                    })?;
                    let control = if let Message::Step(c) = &message { Some(c.step) } else { None };
                    if self.pending_damage.is_some() {
                        self.messages_after_damage += 1;
                    }
                    match self.message(message) {
                        Ok(()) => {}
                        Err(Refusal::Error(e)) => return Err(e),
                        Err(Refusal::Gap(e)) => {
                            let Some(d) = self.pending_damage.take() else { return Err(e) };
                            // The damage cost this: replay stops here.
                            self.damage = Some(d);
                            self.steps_after_damage = control.map(|s| [s, s]);
                        }
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Files one message into the current bundle; a step control closes the previous one.
    fn message(&mut self, message: Message) -> Result<(), Refusal> {
        if self.machine.is_none() {
            self.machine = Some(self.start_machine()?);
        }
        let now = self.current.control.as_ref().map(|c| c.step);
        let log = self.log;
        let dup = |what: &str| {
            let at = now.map_or_else(|| "the initial state".to_string(), |s| format!("step {s}"));
            bad_log(
                log,
                format!("two {what} messages for {at}: the log is not one run's recording"),
            )
        };
        let policy = self.machine.as_ref().map(|m| m.policy);
        if let Some(m) = &self.machine {
            m.check(log, &message, now)?;
        }
        if let Message::Step(ctl) = message {
            let expected = now.map_or(0, |s| s + 1);
            if ctl.step != expected {
                let detail = if self.in_initial {
                    let why = match policy {
                        Some(RecordPolicy::Flight(k)) => {
                            format!(" (policy flight:{k} keeps only the last {k} steps)")
                        }
                        _ => String::new(),
                    };
                    format!(
                        "it starts at step {}, not 0: the start of the run is missing{why}",
                        ctl.step
                    )
                } else {
                    format!("step {} follows step {}: steps are missing", ctl.step, expected - 1)
                };
                return Err(Refusal::Gap(bad_log(
                    log,
                    format!("{detail}; {}", missing_hint(policy)),
                )));
            }
            self.close_bundle()?;
            self.current = Bundle { control: Some(ctl), ..Bundle::default() };
            return Ok(());
        }
        let b = &mut self.current;
        let first = |slot_taken: bool, what: &str| {
            if slot_taken { Err(Refusal::Gap(dup(what))) } else { Ok(()) }
        };
        match message {
            Message::Fault(f) => self.faults.push(f),
            Message::Loads(m) => {
                check_step(log, "loads", m.step, now, policy).map_err(Refusal::Gap)?;
                first(b.loads.replace(m).is_some(), "loads")?;
            }
            Message::FluidDiagnostics(m) => {
                check_step(log, "fluid diagnostics", m.step, now, policy).map_err(Refusal::Gap)?;
                first(b.fluid.replace(m).is_some(), "fluid diagnostics")?;
            }
            Message::DemDiagnostics(m) => {
                check_step(log, "DEM diagnostics", m.step, now, policy).map_err(Refusal::Gap)?;
                first(b.dem.replace(m).is_some(), "DEM diagnostics")?;
            }
            Message::Kinematics(m) => {
                check_state_step(log, Channel::Kinematics, m.step, now).map_err(Refusal::Gap)?;
                first(b.kinematics.replace(m).is_some(), "kinematics")?;
            }
            Message::Occupancy(m) => {
                check_state_step(log, Channel::Occupancy, m.step, now).map_err(Refusal::Gap)?;
                first(b.occupancy.replace(m).is_some(), "occupancy")?;
            }
            _ => {}
        }
        Ok(())
    }

    /// Replays the current bundle (the initial state or one step), which must be complete.
    fn close_bundle(&mut self) -> Result<(), Refusal> {
        let initial = self.in_initial;
        let b = std::mem::take(&mut self.current);
        let Some(m) = self.machine.as_mut() else { return Ok(()) };
        let missing = b.missing(initial, m.diagnostics);
        if !missing.is_empty() {
            let at = b.control.as_ref().map_or_else(
                || "the initial state (before the first step control)".to_string(),
                |c| format!("step {}", c.step),
            );
            return Err(Refusal::Gap(bad_log(
                self.log,
                format!("{at} lacks {}; {}", missing.join(", "), missing_hint(Some(m.policy))),
            )));
        }
        self.in_initial = false;
        if initial {
            m.initial(b)?
        } else {
            m.step(b)?
        }
        Ok(())
    }

    /// Checks the header and builds the backend under replay.
    fn start_machine(&mut self) -> Result<Machine, CouplerError> {
        let inputs = self.inputs()?;
        let diagnostics = match inputs.policy {
            RecordPolicy::All | RecordPolicy::Flight(_) | RecordPolicy::Every(1) => true,
            RecordPolicy::Exchange => false,
            RecordPolicy::Every(_) | RecordPolicy::Off => {
                return Err(bad_log(
                    self.log,
                    format!(
                        "it was recorded with policy {}, which does not keep every step's \
                         exchange messages, and replay needs them all; {RECORD_ALL}",
                        inputs.policy
                    ),
                ));
            }
        };
        let options = CompareOptions {
            tolerance: self.opts.tolerance,
            channels: self.opts.drive.channels(diagnostics),
            require_same_steps: true,
            label_a: "log".to_string(),
            label_b: "replay".to_string(),
        };
        let mut cmp = Comparator::new(options)?;
        if !diagnostics {
            cmp.note(format!(
                "the log was recorded with policy {}: it has no diagnostics, so only the \
                 exchange messages are compared",
                inputs.policy
            ));
        }
        if let Some(s) = &self.opts.scene {
            cmp.note(format!("scene replaced by {} (particles from the log)", s.display()));
        }
        // The bounds of a step control come from the scene the log was recorded with, also
        // when a replacement scene is replayed.
        let own = match (&self.opts.scene, &self.header.scene) {
            (Some(_), Some(text)) => self.attached_scene(text).ok(),
            _ => None,
        };
        let limits = StepLimits::of(own.as_ref().unwrap_or(&inputs.scene), &inputs)?;
        let (side, grid) = match self.opts.drive {
            Drive::Dem => {
                let grid = inputs.fluid_grid()?;
                let side = Replayed::Dem {
                    backend: build_dem_backend(&self.opts.backend, &inputs)?,
                    grid: grid.clone(),
                    state: Box::new(None),
                };
                (side, grid)
            }
            Drive::Fluid => {
                let backend = build_fluid_backend(&self.opts.backend, &inputs)?;
                let grid = backend.grid();
                (Replayed::Fluid { backend, props: inputs.dem_properties()? }, grid)
            }
        };
        Ok(Machine {
            side,
            cmp,
            diagnostics,
            policy: inputs.policy,
            next_step: 0,
            steps: 0,
            messages: 0,
            particles: inputs.particles.len(),
            grid: grid.spec(),
            limits,
        })
    }

    /// The scene attached to the log.
    fn attached_scene(&self, text: &str) -> Result<LoadedScene, CouplerError> {
        let base = self.log.parent().map(Path::to_path_buf).unwrap_or_default();
        let origin = SceneOrigin::File(self.log.join(SCENE_ATTACHMENT));
        crate::scene::from_text(text, origin, &base)
    }

    /// The scene, particles, handover and policy of the log (the scene possibly replaced).
    fn inputs(&mut self) -> Result<ReplayInputs, CouplerError> {
        let log = self.log;
        let Some(meta) = &self.header.metadata else {
            return Err(bad_log(
                log,
                format!(
                    "it has no '{METADATA_NAME}' metadata record before its first message: \
                     {NOT_BY_RUN}"
                ),
            ));
        };
        let key = |k: &str| {
            meta.get(k).ok_or_else(|| {
                bad_log(
                    log,
                    format!("its metadata has no '{k}' key, which replay needs: {NOT_BY_RUN}"),
                )
            })
        };
        let policy: RecordPolicy = key("policy")?
            .parse()
            .map_err(|e| bad_log(log, format!("its metadata key 'policy': {e}")))?;
        let handover_name = key("handover")?;
        let handover = Handover::from_name(handover_name).ok_or_else(|| {
            bad_log(
                log,
                format!(
                    "its metadata key 'handover' is '{handover_name}'; this build knows \
                     'overwrite' and 'source'"
                ),
            )
        })?;
        let attachment = |name: &str| {
            bad_log(log, format!("it has no '{name}' attachment, which replay needs: {NOT_BY_RUN}"))
        };
        let particles_json =
            self.header.particles.as_deref().ok_or_else(|| attachment(PARTICLES_ATTACHMENT))?;
        let particles: Vec<ParticleSpec> = serde_json::from_slice(particles_json).map_err(|e| {
            bad_log(
                log,
                format!(
                    "its '{PARTICLES_ATTACHMENT}' attachment is not a JSON array of particles: {e}"
                ),
            )
        })?;
        let scene = match self.replacement.take() {
            Some(s) => s,
            None => {
                let text =
                    self.header.scene.as_deref().ok_or_else(|| attachment(SCENE_ATTACHMENT))?;
                self.attached_scene(text)?
            }
        };
        if !scene.scene.physics.fluid {
            return Err(CouplerError::InvalidInput {
                what: format!("scene {}", scene.origin),
                detail: "physics.fluid = false: replay needs a coupled scene".into(),
            });
        }
        Ok(ReplayInputs { scene, particles, handover, policy })
    }

    /// Replays the last step (if complete), compares the final state and builds the report.
    fn finish(mut self, outcome: &ReadOutcome) -> Result<ReplayReport, CouplerError> {
        let truncation = outcome.truncation.as_ref().map(|t| t.detail.clone());
        let truncated = truncation.is_some();
        // Damage that broke no step sequence but lost messages: they were at the end (after
        // the last one read), or not replayed ones; either way the replay is incomplete.
        let mut lost_silently = None;
        if self.damage.is_none()
            && outcome.messages_lost()
            && let Some(d) = self.pending_damage.take()
        {
            if self.messages_after_damage == 0 {
                self.damage = Some(d);
            } else {
                lost_silently = Some(d);
            }
        }
        let mut dropped = None;
        if self.machine.is_some() {
            let missing = {
                let m = self.machine.as_ref().is_some_and(|m| m.diagnostics);
                self.current.missing(self.in_initial, m)
            };
            if !missing.is_empty() && self.damage.is_none() && !truncated {
                // The last step lacks messages: lost to damage, if there was some.
                self.damage = self.pending_damage.take();
            }
            if missing.is_empty() || !(truncated || self.damage.is_some()) {
                // Complete; or a complete file whose last step lacks messages (refused).
                self.close_bundle().map_err(|r| match r {
                    Refusal::Error(e) | Refusal::Gap(e) => e,
                })?;
            } else {
                dropped = Some((self.current.control.as_ref().map(|c| c.step), missing));
            }
        }
        let log = self.log;
        let damaged = self.damage.as_ref().map(Damage::describe);
        let Some(mut m) = self.machine.take() else {
            let why = match (&damaged, &truncation) {
                (Some(d), _) => format!("the log is damaged before its first message ({d})"),
                (None, Some(t)) => format!("it is truncated before its first message ({t})"),
                (None, None) => {
                    // A log without messages still has to be one `cosim run` wrote.
                    self.inputs()?;
                    "it has no coupling messages".to_string()
                }
            };
            return Err(bad_log(log, format!("nothing to replay: {why}")));
        };
        if self.in_initial {
            let why = match (&damaged, &truncation) {
                (Some(d), _) => format!("the log is damaged: {d}"),
                (None, Some(t)) => t.clone(),
                (None, None) => "the run took no step".to_string(),
            };
            return Err(bad_log(
                log,
                format!("nothing to replay: no complete coupling step ({why})"),
            ));
        }
        m.final_state();
        let incomplete_step = match &dropped {
            Some((Some(s), missing)) => {
                format!(
                    "; step {s} is incomplete (it lacks {}) and was not replayed",
                    missing.join(", ")
                )
            }
            _ => String::new(),
        };
        if let Some(t) = &truncation {
            m.cmp.note(format!(
                "the log is truncated ({t}): the {} complete steps before the cut were replayed{}",
                m.steps,
                if damaged.is_none() { incomplete_step.as_str() } else { "" }
            ));
        }
        if let Some(d) = &damaged {
            // The steps from the first one not replayed to the last step control read after
            // the damage could not be replayed.
            let from = m.next_step;
            let last = self.steps_after_damage.map(|[_, l]| l).filter(|&l| l >= from);
            let (steps, which) = match (last, &dropped) {
                (Some(l), _) if l > from => (vec![[from, l]], format!("steps {from}..={l}")),
                (Some(_), _) | (None, Some((Some(_), _))) => {
                    (vec![[from, from]], format!("step {from}"))
                }
                (None, _) => (
                    Vec::new(),
                    format!(
                        "the steps after step {}, if the run took any,",
                        from.saturating_sub(1)
                    ),
                ),
            };
            m.cmp.not_compared("log", &steps, d);
            m.cmp.note(format!(
                "the log is damaged ({d}): the {} complete steps before the damage were replayed; \
                 {which} could not be replayed{}, so the replay is incomplete (exit status 1)",
                m.steps,
                if last.is_some() {
                    " (the log has them after the damage, but a replay cannot skip steps)"
                } else {
                    ""
                }
            ));
        }
        if let Some(d) = &lost_silently {
            let lost = outcome.indexed_messages.unwrap_or(0).saturating_sub(outcome.messages);
            let d = d.describe();
            m.cmp.not_compared("log", &[], &d);
            m.cmp.note(format!(
                "the log is damaged ({d}): {lost} messages are lost; no replayed step lacks one, \
                 so they are messages replay does not compare, but the replay cannot show it \
                 (exit status 1)"
            ));
        }
        for d in outcome.damage.iter().filter(|d| d.in_summary) {
            m.cmp.note(format!(
                "the log's summary section is damaged ({}); every message was read",
                d.describe()
            ));
        }
        for f in &self.faults {
            m.cmp.note(format!(
                "the log records a fault ({} side, {:?}): {}",
                f.side, f.kind, f.detail
            ));
        }
        Ok(ReplayReport {
            log: log.display().to_string(),
            drive: self.opts.drive,
            backend: self.opts.backend.name(),
            scene: self.opts.scene.as_ref().map(|p| p.display().to_string()),
            steps: m.steps,
            messages: m.messages,
            truncated,
            damaged: damaged.is_some() || lost_silently.is_some(),
            compare: m.cmp.finish(),
        })
    }
}

fn check_step(
    log: &Path,
    what: &str,
    got: u64,
    now: Option<u64>,
    policy: Option<RecordPolicy>,
) -> Result<(), CouplerError> {
    match now {
        Some(s) if s == got => Ok(()),
        Some(s) => Err(bad_log(
            log,
            format!(
                "a {what} message of step {got} inside step {s}: the messages are out of order"
            ),
        )),
        None => Err(bad_log(
            log,
            format!(
                "a {what} message of step {got} before the first step control: the start of the \
                 run is missing; {}",
                missing_hint(policy)
            ),
        )),
    }
}

impl Machine {
    /// The initial state: the DEM starts on the grid; the fluid starts from the log's state.
    fn initial(&mut self, b: Bundle) -> Result<(), CouplerError> {
        let (Some(kin), Some(occ)) = (b.kinematics, b.occupancy) else { return Ok(()) };
        match &mut self.side {
            Replayed::Dem { backend, grid, state } => {
                let replay = backend.start(grid)?;
                **state = Some(DemState { log: (kin, occ), replay });
            }
            Replayed::Fluid { backend, props } => {
                backend.start(props, &kin, &occ)?;
            }
        }
        Ok(())
    }

    /// One coupling step with the log's inputs; compares its outputs.
    fn step(&mut self, b: Bundle) -> Result<(), CouplerError> {
        let (Some(ctl), Some(loads), Some(kin), Some(occ)) =
            (b.control, b.loads, b.kinematics, b.occupancy)
        else {
            return Ok(());
        };
        let n = ctl.step;
        match &mut self.side {
            Replayed::Dem { backend, state, .. } => {
                let (k, o, d) = backend.advance(&ctl, &loads)?;
                let Some(prev) = (**state).replace(DemState { log: (kin, occ), replay: (k, o) })
                else {
                    return Ok(());
                };
                let mut a: Vec<Message> = vec![prev.log.0.into(), prev.log.1.into()];
                let mut r: Vec<Message> = vec![prev.replay.0.into(), prev.replay.1.into()];
                if self.diagnostics
                    && let Some(ld) = b.dem
                {
                    a.push(ld.into());
                    r.push(d.into());
                }
                self.messages += a.len() as u64;
                self.cmp.compare_step(n, &a, &r);
            }
            Replayed::Fluid { backend, .. } => {
                let (l, d) = backend.advance(&ctl)?;
                let mut a: Vec<Message> = vec![loads.into()];
                let mut r: Vec<Message> = vec![l.into()];
                if self.diagnostics
                    && let Some(ld) = b.fluid
                {
                    a.push(ld.into());
                    r.push(d.into());
                }
                self.messages += a.len() as u64;
                self.cmp.compare_step(n, &a, &r);
                backend.exchange(&kin, &occ)?;
            }
        }
        self.steps += 1;
        self.next_step = n + 1;
        Ok(())
    }

    /// DEM drive: the state after the last replayed step (step N's kinematics and occupancy).
    fn final_state(&mut self) {
        if let Replayed::Dem { state, .. } = &mut self.side
            && let Some(s) = (**state).take()
        {
            let a: Vec<Message> = vec![s.log.0.into(), s.log.1.into()];
            let r: Vec<Message> = vec![s.replay.0.into(), s.replay.1.into()];
            self.messages += a.len() as u64;
            self.cmp.compare_step(self.next_step, &a, &r);
        }
    }
}

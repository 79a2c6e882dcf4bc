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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::backend::{DemBackend, FluidBackend, GridDescription, ParticleProperties, build};
use crate::compare::{Comparator, CompareOptions, CompareReport, Tolerance};
use crate::exchange::Handover;
use crate::record::writer::{METADATA_NAME, PARTICLES_ATTACHMENT, SCENE_ATTACHMENT};
use crate::record::{LogEvent, RecordPolicy, read_log};
use crate::scene::types::ParticleSpec;
use crate::scene::{LoadedScene, SceneOrigin};
use crate::schema::{
    Channel, DemDiagnostics, Fault, FluidDiagnostics, HydroLoads, Message, Occupancy,
    ParticleKinematics, Side, StepControl,
};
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
    /// The comparison (labels `log` and `replay`), notes included.
    pub compare: CompareReport,
}

impl ReplayReport {
    /// Whether the replay reproduced the log (within the tolerance).
    pub fn identical(&self) -> bool {
        self.compare.equal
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
    };
    let outcome = read_log(log, |event| r.event(event))?;
    r.finish(outcome.truncation.map(|t| t.detail))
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
        match event {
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
                    self.message(message)?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Files one message into the current bundle; a step control closes the previous one.
    fn message(&mut self, message: Message) -> Result<(), CouplerError> {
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
                return Err(bad_log(log, format!("{detail}; {}", missing_hint(policy))));
            }
            self.close_bundle()?;
            self.current = Bundle { control: Some(ctl), ..Bundle::default() };
            return Ok(());
        }
        let b = &mut self.current;
        let first = |slot_taken: bool, what: &str| if slot_taken { Err(dup(what)) } else { Ok(()) };
        match message {
            Message::Fault(f) => self.faults.push(f),
            Message::Loads(m) => {
                check_step(log, "loads", m.step, now, policy)?;
                first(b.loads.replace(m).is_some(), "loads")?;
            }
            Message::FluidDiagnostics(m) => {
                check_step(log, "fluid diagnostics", m.step, now, policy)?;
                first(b.fluid.replace(m).is_some(), "fluid diagnostics")?;
            }
            Message::DemDiagnostics(m) => {
                check_step(log, "DEM diagnostics", m.step, now, policy)?;
                first(b.dem.replace(m).is_some(), "DEM diagnostics")?;
            }
            Message::Kinematics(m) => first(b.kinematics.replace(m).is_some(), "kinematics")?,
            Message::Occupancy(m) => first(b.occupancy.replace(m).is_some(), "occupancy")?,
            _ => {}
        }
        Ok(())
    }

    /// Replays the current bundle (the initial state or one step), which must be complete.
    fn close_bundle(&mut self) -> Result<(), CouplerError> {
        let initial = self.in_initial;
        let b = std::mem::take(&mut self.current);
        let Some(m) = self.machine.as_mut() else { return Ok(()) };
        let missing = b.missing(initial, m.diagnostics);
        if !missing.is_empty() {
            let at = b.control.as_ref().map_or_else(
                || "the initial state (before the first step control)".to_string(),
                |c| format!("step {}", c.step),
            );
            return Err(bad_log(
                self.log,
                format!("{at} lacks {}; {}", missing.join(", "), missing_hint(Some(m.policy))),
            ));
        }
        self.in_initial = false;
        if initial { m.initial(b) } else { m.step(b) }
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
        let side = match self.opts.drive {
            Drive::Dem => Replayed::Dem {
                backend: build_dem_backend(&self.opts.backend, &inputs)?,
                grid: inputs.fluid_grid()?,
                state: Box::new(None),
            },
            Drive::Fluid => Replayed::Fluid {
                backend: build_fluid_backend(&self.opts.backend, &inputs)?,
                props: inputs.dem_properties()?,
            },
        };
        Ok(Machine {
            side,
            cmp,
            diagnostics,
            policy: inputs.policy,
            next_step: 0,
            steps: 0,
            messages: 0,
        })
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
                let base = log.parent().map(Path::to_path_buf).unwrap_or_default();
                let origin = SceneOrigin::File(log.join(SCENE_ATTACHMENT));
                crate::scene::from_text(text, origin, &base)?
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
    fn finish(mut self, truncation: Option<String>) -> Result<ReplayReport, CouplerError> {
        let truncated = truncation.is_some();
        let mut dropped = None;
        if self.machine.is_some() {
            let missing = {
                let m = self.machine.as_ref().is_some_and(|m| m.diagnostics);
                self.current.missing(self.in_initial, m)
            };
            if missing.is_empty() {
                self.close_bundle()?;
            } else if truncated {
                dropped = Some((self.current.control.as_ref().map(|c| c.step), missing));
            } else {
                // A complete file whose last step lacks messages.
                self.close_bundle()?;
            }
        }
        let log = self.log;
        let Some(mut m) = self.machine.take() else {
            let why = match &truncation {
                Some(t) => format!("it is truncated before its first message ({t})"),
                None => {
                    // A log without messages still has to be one `cosim run` wrote.
                    self.inputs()?;
                    "it has no coupling messages".to_string()
                }
            };
            return Err(bad_log(log, format!("nothing to replay: {why}")));
        };
        if self.in_initial {
            let why = truncation.as_deref().unwrap_or("the run took no step");
            return Err(bad_log(
                log,
                format!("nothing to replay: no complete coupling step ({why})"),
            ));
        }
        m.final_state();
        if let Some(t) = &truncation {
            let cut = match &dropped {
                Some((Some(s), missing)) => {
                    format!(
                        "; step {s} is incomplete (it lacks {}) and was not replayed",
                        missing.join(", ")
                    )
                }
                _ => String::new(),
            };
            m.cmp.note(format!(
                "the log is truncated ({t}): the {} complete steps before the cut were replayed{cut}",
                m.steps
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

//! The one error type of the `coupler` crate.

use thiserror::Error;

/// Everything that can go wrong while coupling, with the fields a user needs to fix it.
#[derive(Debug, Error)]
pub enum CouplerError {
    /// The fluid backend failed.
    #[error("fluid side: {0}")]
    Fluid(#[from] fluid::FluidError),
    /// The DEM backend failed.
    #[error("DEM side: {0}")]
    Dem(#[from] dem::DemError),
    /// Input to the coupler (particles, grid, exchange arrays) is malformed.
    #[error("invalid {what}: {detail}")]
    InvalidInput {
        /// What was wrong (a name the user recognises).
        what: String,
        /// Why, and how to fix it.
        detail: String,
    },
    /// The coupling protocol between the two sides broke down (a side stopped or sent the
    /// wrong message).
    #[error("coupling protocol, {side} side, step {step}: {detail}")]
    Protocol {
        /// Which side failed ("fluid" or "dem").
        side: String,
        /// The coupling step at which it happened.
        step: u64,
        /// What happened.
        detail: String,
    },
    /// A side running as a child process failed: it exited, hung, sent garbage or reported an
    /// error of its own. The log so far is finalized before this reaches the user.
    #[error("{side} side ({program}), step {step}: {detail}")]
    Peer {
        /// Which side.
        side: crate::schema::Side,
        /// The child's command line, as configured.
        program: String,
        /// The coupling step of the request that failed (0 before the first step).
        step: u64,
        /// What kind of failure.
        kind: crate::schema::FaultKind,
        /// What happened, with the timeout or exit status and the child's last stderr lines.
        detail: String,
    },
    /// A side sent a message with a non-finite or out-of-range value; the run stops at that
    /// step (checked by the coupler on every message, whatever the backend).
    #[error("{side} side, step {step}: {field}{} is {value}: {reason}",
        match (particle, cell) {
            (Some(p), _) => format!(" of particle {p}"),
            (None, Some(c)) => format!(" at cell {c:?}"),
            _ => String::new(),
        })]
    BadMessage {
        /// The side that sent it.
        side: crate::schema::Side,
        /// The coupling step.
        step: u64,
        /// The message field, e.g. `kinematics.positions_m`.
        field: String,
        /// Particle id concerned, if any.
        particle: Option<u32>,
        /// Cell concerned (the linear index of the location's grid is decoded), if any.
        cell: Option<[u32; 3]>,
        /// The offending value.
        value: f64,
        /// What is wrong and what to look at.
        reason: String,
    },
    /// The coupled run became unstable at run time (the stable Δt collapsed): a runtime
    /// fault (exit 3), not bad input; the log keeps the steps before it.
    #[error("coupled run unstable at step {step}: {detail}")]
    Unstable {
        /// The coupling step about to be taken.
        step: u64,
        /// What collapsed, and what to change.
        detail: String,
    },
    /// A schema message could not be encoded as JSON.
    #[error("cannot encode {message}: {detail}")]
    Encode {
        /// Schema name of the message (e.g. `cosim.ParticleKinematics`).
        message: String,
        /// The encoder's error.
        detail: String,
    },
    /// A schema message could not be decoded: names the message type and the field.
    #[error("cannot decode {message}: field '{field}': {detail}")]
    Decode {
        /// Schema name of the message (e.g. `cosim.ParticleKinematics`).
        message: String,
        /// Path of the field that failed (e.g. `centre.fraction`).
        field: String,
        /// What was wrong with it.
        detail: String,
    },
    /// A peer speaks a schema version this build cannot talk to.
    #[error(
        "{side} side speaks schema version '{theirs}', this build speaks {ours}; \
         use a backend built for schema {ours} (same major version, and same minor while 0.x)"
    )]
    SchemaVersion {
        /// The peer.
        side: crate::schema::Side,
        /// The version it announced.
        theirs: String,
        /// Our [`crate::schema::SCHEMA_VERSION`].
        ours: String,
    },
    /// Writing the MCAP log failed (disk full, permissions, …).
    #[error("recording to {path}: {detail}")]
    Record {
        /// The log file.
        path: String,
        /// What failed.
        detail: String,
    },
    /// Writing, reading or restoring a checkpoint failed.
    #[error("checkpoint {path}: {detail}")]
    Checkpoint {
        /// The checkpoint file (or the run folder).
        path: String,
        /// What failed, and what to do.
        detail: String,
    },
    /// Reading an MCAP log failed.
    #[error("reading log {path} at byte {offset}: {detail}")]
    LogRead {
        /// The log file.
        path: String,
        /// Byte offset where reading failed.
        offset: u64,
        /// What failed.
        detail: String,
    },
    /// A scene failed to parse or validate; every problem found is listed.
    #[error("{scene} is not a valid scene ({} problem{}):\n{}", problems.len(),
        if problems.len() == 1 { "" } else { "s" },
        problems.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    SceneInvalid {
        /// The scene (file path or embedded name).
        scene: String,
        /// Every problem found, each naming its field.
        problems: Vec<crate::scene::SceneProblem>,
    },
    /// A scene file could not be read.
    #[error("cannot read scene file {}: {source}", path.display())]
    SceneRead {
        /// The path given.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A scene name is neither a file nor an embedded scene.
    #[error("no scene '{name}': it is not a file and not an embedded scene; embedded: {known}")]
    SceneNotFound {
        /// The name given.
        name: String,
        /// Comma-separated embedded scene names.
        known: String,
    },
    /// A file or folder operation of a run failed (output folder, bed file, summary).
    #[error("{action} {}: {source}", path.display())]
    Io {
        /// What was being done, e.g. "creating output folder".
        action: String,
        /// The path.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A run output (figure, CSV, VTK file) could not be produced for a reason other than I/O
    /// (e.g. the plotting backend failed); I/O failures use [`CouplerError::Io`].
    #[error("{action} {}: {detail}", path.display())]
    Output {
        /// What was being done, e.g. "drawing centroid plot".
        action: String,
        /// The file being written.
        path: std::path::PathBuf,
        /// What failed.
        detail: String,
    },
    /// A verification case name is not known.
    #[error("unknown verification case '{name}'; known cases: {known}")]
    UnknownCase {
        /// The name given.
        name: String,
        /// Comma-separated list of the known cases.
        known: String,
    },
}

/// A number for a message: plain decimal in 1e-4 ≤ |x| < 1e7 (and 0), else scientific, so a
/// value such as 1e300 reads as `1e300` and not as 301 digits.
#[derive(Debug, Clone, Copy)]
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || !a.is_finite() || (1e-4..1e7).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

//! Transports between the coupler and the two sides. [`threads`] runs each side on its own
//! thread behind a proxy that implements the same backend trait, exchanging only schema
//! messages over crossbeam channels; the in-process mode calls the backends directly. Both
//! produce bitwise identical results (`tests/tests/thread_determinism.rs`).

pub mod threads;

/// How the two sides are run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Both backends called directly on the driver's thread.
    InProcess,
    /// Each side on its own thread, messages over channels (default).
    #[default]
    Thread,
}

impl Mode {
    /// Name used in the log metadata and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Mode::InProcess => "in_process",
            Mode::Thread => "thread",
        }
    }
}

//! Transports between the coupler and the two sides. [`threads`] runs each side on its own
//! thread behind a proxy that implements the same backend trait, exchanging only schema
//! messages over crossbeam channels; [`process`] runs a side as a child process speaking the
//! [`wire`] protocol over stdin/stdout ([`worker`] is the child's end, `cosim worker`); the
//! in-process mode calls the backends directly. All give bitwise identical results
//! (`tests/tests/thread_determinism.rs`, `tests/tests/process_transport.rs`).

pub mod process;
pub mod threads;
pub mod wire;
pub mod worker;

/// How the two sides are run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Both backends called directly on the driver's thread.
    InProcess,
    /// Each side on its own thread, messages over channels (default).
    #[default]
    Thread,
    /// Each side in its own child process (`cosim worker`, or the scene's command).
    Process,
}

impl Mode {
    /// Name used in the log metadata and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Mode::InProcess => "in_process",
            Mode::Thread => "thread",
            Mode::Process => "process",
        }
    }
}

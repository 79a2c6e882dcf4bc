//! Exit codes of `cosim`, decided here and nowhere else: 0 ok, 1 a check or comparison
//! failed, 2 invalid input or usage, 3 a runtime fault of a backend.

use crate::CouplerError;

/// Success.
pub const OK: u8 = 0;
/// A check or comparison ran and failed.
pub const CHECK_FAILED: u8 = 1;
/// Invalid input (scene, case name, file) or command-line usage.
pub const USAGE: u8 = 2;
/// A backend or the run itself failed.
pub const RUNTIME: u8 = 3;

/// Standard output was closed by its reader (`cosim inspect LOG | head`): the exit status a
/// Unix tool killed by SIGPIPE has (128 + 13), without a message.
pub const BROKEN_PIPE: u8 = 141;

/// What a command that did not fail reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Everything passed.
    Ok,
    /// The command ran, and a check or comparison failed.
    CheckFailed,
}

/// The exit code of a command's result.
pub fn exit_code(result: &Result<Outcome, CouplerError>) -> u8 {
    match result {
        Ok(Outcome::Ok) => OK,
        Ok(Outcome::CheckFailed) => CHECK_FAILED,
        Err(e) => error_code(e),
    }
}

/// Invalid input (including a missing or damaged checkpoint) → 2, everything else (backends, I/O, protocol, recording) → 3.
fn error_code(e: &CouplerError) -> u8 {
    match e {
        CouplerError::SceneInvalid { .. }
        | CouplerError::SceneRead { .. }
        | CouplerError::SceneNotFound { .. }
        | CouplerError::UnknownCase { .. }
        | CouplerError::InvalidInput { .. }
        | CouplerError::LogRead { .. }
        | CouplerError::Checkpoint { .. } => USAGE,
        _ => RUNTIME,
    }
}

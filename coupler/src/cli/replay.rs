//! `cosim replay LOG --drive dem|fluid`: replays one side of a coupling log with a freshly built
//! backend and compares its outputs with the log (see [`crate::replay`]).

use std::path::Path;

use super::Outcome;
use crate::CouplerError;
use crate::compare::Tolerance;
use crate::replay::{BackendChoice, Drive, ReplayOptions, replay};

/// What `cosim replay` was asked.
pub(super) struct ReplayArgs<'a> {
    pub log: &'a Path,
    pub drive: Drive,
    pub scene: Option<&'a Path>,
    pub json: bool,
    pub abs_tol: f64,
    pub rel_tol: f64,
    pub backend: Option<&'a str>,
}

/// `--backend`: `in-process` (default), `worker`, or a command line (split at whitespace).
fn backend_choice(arg: Option<&str>) -> Result<BackendChoice, CouplerError> {
    match arg.map(str::trim) {
        None | Some("in-process") => Ok(BackendChoice::InProcess),
        Some("worker") => Ok(BackendChoice::Worker),
        Some("") => Err(CouplerError::InvalidInput {
            what: "--backend".into(),
            detail:
                "is empty; give `in-process`, `worker` or a command such as \"python3 my_dem.py\""
                    .into(),
        }),
        Some(cmd) => Ok(BackendChoice::Command(cmd.split_whitespace().map(String::from).collect())),
    }
}

/// Replays; report on stdout. Exit status 0 when the replay reproduces the log (bit-exact by
/// default), 1 when it differs, 2 for bad input (missing file, not a `cosim run` log, a policy
/// that did not record every step, an invalid scene), 3 when the replayed backend fails.
pub(super) fn run(args: ReplayArgs<'_>) -> Result<Outcome, CouplerError> {
    let tolerance = Tolerance { abs: args.abs_tol, rel: args.rel_tol };
    tolerance.validate()?;
    let opts = ReplayOptions {
        drive: args.drive,
        scene: args.scene.map(Path::to_path_buf),
        backend: backend_choice(args.backend)?,
        tolerance,
    };
    let report = replay(args.log, &opts)?;
    if args.json {
        println!("{}", report.to_json());
    } else {
        print!("{}", report.to_text());
    }
    if report.truncated {
        eprintln!(
            "note: {} is truncated; only its complete steps were replayed",
            args.log.display()
        );
    }
    Ok(if report.identical() { Outcome::Ok } else { Outcome::CheckFailed })
}

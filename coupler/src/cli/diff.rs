//! `cosim diff A B`: compares two coupling logs step by step (see [`crate::compare`]).

use std::path::Path;

use super::Outcome;
use crate::CouplerError;
use crate::compare::{CompareOptions, Tolerance, compare_logs, parse_channel};

/// What `cosim diff` was asked.
pub(super) struct DiffArgs<'a> {
    pub a: &'a Path,
    pub b: &'a Path,
    pub json: bool,
    pub abs_tol: f64,
    pub rel_tol: f64,
    pub channels: &'a [String],
    pub common_steps: bool,
}

/// Compares the logs; report on stdout. Exit status 0 when equal within the tolerance, 1 when
/// they differ, 2 for bad input (missing file, not a cosim log, bad tolerance or channel).
pub(super) fn run(args: DiffArgs<'_>) -> Result<Outcome, CouplerError> {
    for p in [args.a, args.b] {
        if !p.is_file() {
            return Err(CouplerError::InvalidInput {
                what: format!("log {}", p.display()),
                detail: if p.exists() {
                    "it is not a file; give the paths of two .mcap logs".into()
                } else {
                    "no such file; give the paths of two .mcap logs".into()
                },
            });
        }
    }
    let tolerance = Tolerance { abs: args.abs_tol, rel: args.rel_tol };
    tolerance.validate()?;
    let channels = args.channels.iter().map(|c| parse_channel(c)).collect::<Result<Vec<_>, _>>()?;
    let options = CompareOptions {
        tolerance,
        channels,
        require_same_steps: !args.common_steps,
        label_a: "A".into(),
        label_b: "B".into(),
    };
    let report = compare_logs(args.a, args.b, options)?;
    if args.json {
        println!("{}", report.to_json());
    } else {
        println!("A = {}\nB = {}", args.a.display(), args.b.display());
        print!("{}", report.to_text());
    }
    Ok(if report.equal { Outcome::Ok } else { Outcome::CheckFailed })
}

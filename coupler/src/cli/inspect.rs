//! `cosim inspect LOG [--json]`: the summary of a coupling log (see [`crate::inspect`]).

use std::path::Path;

use super::Outcome;
use crate::CouplerError;
use crate::inspect::{InspectReport, inspect};
use crate::schema::Channel;

/// Summarises the log at `path` on stdout (text, or JSON with `json`). Invalid input (exit
/// status 2): a missing file, a file that is not MCAP, an MCAP file without cosim channels.
/// A truncated log (a killed writer) is summarised up to the cut and says so (exit status 0).
pub(super) fn run(path: &Path, json: bool) -> Result<Outcome, CouplerError> {
    if !path.is_file() {
        return Err(CouplerError::InvalidInput {
            what: format!("log {}", path.display()),
            detail: if path.exists() {
                "it is not a file; give the path of an .mcap log written by `cosim run`".into()
            } else {
                "no such file; give the path of an .mcap log written by `cosim run`".into()
            },
        });
    }
    let report = inspect(path)?;
    check_cosim(&report)?;
    if json {
        println!("{}", report.to_json());
    } else {
        print!("{}", report.to_text());
        if report.truncation.is_some() {
            eprintln!(
                "note: {} is truncated (its writer did not finish); the summary covers what was \
                 written before the cut",
                path.display()
            );
        }
    }
    Ok(Outcome::Ok)
}

/// An MCAP file with no cosim channel is not a cosim log — unless its writer was killed before
/// the first channel record, which the run metadata (written first) shows.
fn check_cosim(report: &InspectReport) -> Result<(), CouplerError> {
    let ours = report.channels.iter().any(|c| Channel::from_topic(&c.topic).is_some());
    let cut_early = report.truncation.is_some() && report.metadata.contains_key("schema_version");
    if ours || cut_early {
        return Ok(());
    }
    let others: Vec<&str> = report.channels.iter().map(|c| c.topic.as_str()).collect();
    Err(CouplerError::InvalidInput {
        what: format!("log {}", report.path),
        detail: format!(
            "it is an MCAP file but not a cosim log: no cosim channel (/coupling/step, \
             /dem/kinematics, …); {}. Give a log written by `cosim run`",
            if others.is_empty() {
                "it has no channels at all".to_string()
            } else {
                format!("its channels are: {}", others.join(", "))
            }
        ),
    })
}

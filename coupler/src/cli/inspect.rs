//! `cosim inspect LOG [--json]`: the summary of a coupling log (see [`crate::inspect`]).

use std::path::Path;

use super::Outcome;
use crate::CouplerError;
use crate::inspect::{InspectReport, inspect};
use crate::record::reader::{LogKind, check_cosim_log};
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

/// Refuses a file that is not a cosim log ([`check_cosim_log`]).
fn check_cosim(report: &InspectReport) -> Result<(), CouplerError> {
    check_cosim_log(
        std::path::Path::new(&report.path),
        &LogKind {
            file_bytes: report.file_bytes,
            cosim_topics: report
                .channels
                .iter()
                .filter(|c| Channel::from_topic(&c.topic).is_some())
                .count(),
            other_topics: report
                .channels
                .iter()
                .filter(|c| Channel::from_topic(&c.topic).is_none())
                .map(|c| c.topic.as_str())
                .collect(),
            cut: report.truncation.is_some() || !report.damage.is_empty(),
            has_run_metadata: report.metadata.contains_key("schema_version"),
        },
    )
}

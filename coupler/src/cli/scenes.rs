//! `cosim scenes` and `cosim scene show|check|reference|schema`.

use super::Outcome;
use crate::CouplerError;
use crate::scene::{self, embedded, summary::SceneSummary};

/// `cosim scenes`: names and one-line descriptions.
pub(super) fn list() -> Result<Outcome, CouplerError> {
    let width = embedded::all().iter().map(|s| s.name.len()).max().unwrap_or(0);
    for s in embedded::all() {
        let default = if s.name == embedded::DEFAULT { " [default of `cosim run`]" } else { "" };
        println!("{:<width$}  {}{default}", s.name, s.description());
    }
    Ok(Outcome::Ok)
}

/// `cosim scene show NAME`: the TOML text.
pub(super) fn show(name: &str) -> Result<Outcome, CouplerError> {
    match embedded::get(name) {
        Some(s) => {
            print!("{}", s.text);
            Ok(Outcome::Ok)
        }
        None => Err(CouplerError::SceneNotFound {
            name: name.to_string(),
            known: embedded::names().join(", "),
        }),
    }
}

/// `cosim scene check FILE|NAME`: `ok` and the summary, or every problem.
pub(super) fn check(arg: &str) -> Result<Outcome, CouplerError> {
    let loaded = scene::load(arg)?;
    let summary = SceneSummary::of(&loaded);
    summary.check_memory()?;
    print!("{summary}");
    Ok(Outcome::Ok)
}

/// `cosim scene reference`: the Markdown key reference.
pub(super) fn reference() -> Result<Outcome, CouplerError> {
    print!("{}", scene::reference::markdown());
    Ok(Outcome::Ok)
}

/// `cosim scene schema`: the JSON Schema.
pub(super) fn schema() -> Result<Outcome, CouplerError> {
    let text = serde_json::to_string_pretty(&scene::scene_schema()).map_err(|e| {
        CouplerError::Encode { message: "scene JSON Schema".into(), detail: e.to_string() }
    })?;
    println!("{text}");
    Ok(Outcome::Ok)
}

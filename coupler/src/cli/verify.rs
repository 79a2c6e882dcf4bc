//! `cosim verify`: runs the registered verification cases and reports their checks.

use std::time::Instant;

use super::{Outcome, SizeArg};
use crate::CouplerError;
use crate::verify::{self, Check, Size};

/// Runs `cases` (all when empty) at `size`; table or JSON on stdout.
pub(super) fn verify(
    cases: &[String],
    json: bool,
    size: SizeArg,
    list: bool,
) -> Result<Outcome, CouplerError> {
    let all = verify::cases();
    if list {
        let width = all.iter().map(|c| c.name.len()).max().unwrap_or(0);
        if all.is_empty() {
            println!("no verification cases are registered in this build");
        }
        for c in &all {
            println!("{:<width$}  {}", c.name, c.description);
        }
        return Ok(Outcome::Ok);
    }
    // Resolve every name first, so a typo fails before anything long runs.
    let selected: Vec<verify::Case> = if cases.is_empty() {
        all
    } else {
        cases.iter().map(|n| verify::find(n)).collect::<Result<_, _>>()?
    };
    let size = match size {
        SizeArg::Test => Size::Test,
        SizeArg::Full => Size::Full,
    };
    if selected.is_empty() && !json {
        println!("no verification cases are registered in this build; nothing to run");
    }
    let mut checks: Vec<Check> = Vec::new();
    for case in &selected {
        if !json {
            eprintln!("[verify] running {} ({:?} size): {}", case.name, size, case.description);
        }
        let t0 = Instant::now();
        let result = (case.run)(size)?;
        if !json {
            eprintln!("[verify] {} took {:.1} s", case.name, t0.elapsed().as_secs_f64());
            for c in &result {
                println!(
                    "{:<6} {:<20} {:<40} value {:<12.6e} ref {:<12.6e} tol {:<10.3e} {:<8} ({:.1} s)",
                    if c.pass { "PASS" } else { "FAIL" },
                    c.case,
                    c.metric,
                    c.value,
                    c.reference,
                    c.tolerance,
                    c.unit,
                    c.wall_s
                );
            }
        }
        checks.extend(result);
    }
    let failed = checks.iter().filter(|c| !c.pass).count();
    if json {
        let text = serde_json::to_string_pretty(&checks).map_err(|e| CouplerError::Encode {
            message: "verification checks".into(),
            detail: e.to_string(),
        })?;
        println!("{text}");
    } else if !selected.is_empty() {
        println!("{} checks, {} passed, {failed} failed", checks.len(), checks.len() - failed);
    }
    Ok(if failed > 0 { Outcome::CheckFailed } else { Outcome::Ok })
}

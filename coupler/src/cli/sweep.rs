//! `cosim bench sweep`: runs the speed-against-error ladders (`coupler::sweep`) and writes
//! DIR/<case>.csv, DIR/<case>.png and DIR/sweep.json.

use std::path::Path;
use std::time::Instant;

use super::{Outcome, SizeArg};
use crate::CouplerError;
use crate::sweep::{self, CaseSweep, Machine};
use crate::verify::Size;

fn describe(row: &sweep::Row) -> String {
    let metrics: Vec<String> = row
        .metrics
        .iter()
        .filter(|(_, v)| v.is_finite())
        .map(|(k, v)| format!("{k} {v:.3e}"))
        .collect();
    let wall = if row.wall_s >= 0.1 {
        format!("{:.2}", row.wall_s)
    } else {
        format!("{:.2e}", row.wall_s)
    };
    format!("{}: {}, {wall} s", row.label, metrics.join(", "))
}

/// `cosim bench sweep [CASE...] [--size test|full] [--json] [--out DIR]`.
pub(super) fn sweep(
    cases: &[String],
    size: SizeArg,
    json: bool,
    out: &Path,
) -> Result<Outcome, CouplerError> {
    // Resolve every name first, so a typo fails before anything long runs.
    let selected = sweep::select(cases)?;
    let size = match size {
        SizeArg::Test => Size::Test,
        SizeArg::Full => Size::Full,
    };
    std::fs::create_dir_all(out).map_err(|source| CouplerError::Io {
        action: "creating".into(),
        path: out.to_path_buf(),
        source,
    })?;
    // An earlier sweep.json of this folder: its cases that are not run again are kept.
    let json_path = out.join("sweep.json");
    let previous: Option<serde_json::Value> = match std::fs::read_to_string(&json_path) {
        Ok(text) => Some(serde_json::from_str(&text).map_err(|e| CouplerError::InvalidInput {
            what: json_path.display().to_string(),
            detail: format!("not a sweep.json ({e}); delete it or choose another --out folder"),
        })?),
        Err(_) => None,
    };
    let machine = Machine::here();
    let mut done: Vec<(CaseSweep, Machine)> = Vec::new();
    eprintln!(
        "bench sweep: {} case(s) into {}; {}",
        selected.len(),
        out.display(),
        machine.describe()
    );
    let started = Instant::now();
    for case in &selected {
        eprintln!("bench sweep: {} — {}", case.name, case.description);
        // The load at the start of each case (the machine may be shared).
        let machine = Machine::here();
        let t0 = Instant::now();
        let name = case.name;
        let result = (case.run)(size, &mut |row| {
            eprintln!("bench sweep: {name}: {}", describe(row));
        })?;
        let files = sweep::write_case(out, &result, &machine)?;
        eprintln!(
            "bench sweep: {name} done in {:.1} s: {}, {}",
            t0.elapsed().as_secs_f64(),
            files[0].display(),
            files[1].display()
        );
        done.push((result, machine));
        // Rewritten after every case: an interrupted sweep keeps what it finished.
        let merged = sweep::merge_json(previous.as_ref(), &done, size);
        let text = serde_json::to_string_pretty(&merged).map_err(|e| CouplerError::Encode {
            message: "sweep.json".into(),
            detail: e.to_string(),
        })?;
        crate::output::write_atomic(&json_path, (text + "\n").as_bytes())?;
    }
    if json {
        let rows: Vec<serde_json::Value> = done
            .iter()
            .flat_map(|(c, _)| {
                c.rows.iter().map(|r| {
                    let mut v = sweep::row_json(r);
                    v["case"] = serde_json::json!(c.case);
                    v
                })
            })
            .collect();
        let text = serde_json::to_string_pretty(&rows).map_err(|e| CouplerError::Encode {
            message: "sweep rows".into(),
            detail: e.to_string(),
        })?;
        println!("{text}");
    } else {
        for (c, _) in &done {
            println!("{} ({} runs)", c.case, c.rows.len());
            for r in &c.rows {
                let tag = if r.reference { " [reference]" } else { "" };
                println!("  {}{tag}", describe(r));
            }
            for a in &c.errors {
                let front: Vec<&str> =
                    c.front(a).into_iter().map(|i| c.rows[i].label.as_str()).collect();
                println!("  Pareto front of {}: {}", a.metric, front.join(" → "));
            }
        }
        println!(
            "bench sweep: wrote {} ({:.1} s wall)",
            json_path.display(),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(Outcome::Ok)
}

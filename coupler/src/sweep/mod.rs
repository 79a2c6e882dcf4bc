//! Speed against error (`cosim bench sweep`): each case runs over a ladder of settings and
//! records, per run, the settings, the error against the case's reference, the wall time and
//! the rayon thread count; this module holds the row type, the Pareto front, the machine
//! description and the CSV/JSON writers (the plot is in [`plot`], one file per case).

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::CouplerError;
use crate::verify::Size;

pub mod occupancy;
pub mod plot;
pub mod projection;
pub mod restitution;
pub mod sheet_flow;
pub mod stokes;
pub mod tencate;

/// The value of one setting of a run: a number or a name (a solver, a method).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Setting {
    /// A number (in the unit its column name says).
    Num(f64),
    /// A name.
    Text(String),
}

impl std::fmt::Display for Setting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Setting::Num(x) => write!(f, "{x}"),
            Setting::Text(s) => write!(f, "{s}"),
        }
    }
}

/// One run of a case's ladder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Short label of the settings, written next to the run's marker in the plot.
    pub label: String,
    /// Setting columns (name, value), in the case's column order.
    pub settings: Vec<(String, Setting)>,
    /// Metric columns (name, value), in the case's column order (NaN: not measured).
    pub metrics: Vec<(String, f64)>,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// rayon threads available to the run.
    pub threads: usize,
    /// Whether this run is the case's reference (errors of the others are against it).
    pub reference: bool,
}

impl Row {
    /// A non-reference row timed at `wall_s` with the current rayon thread count.
    pub fn new(
        label: String,
        settings: Vec<(&str, Setting)>,
        metrics: Vec<(&str, f64)>,
        wall_s: f64,
    ) -> Self {
        Row {
            label,
            settings: settings.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
            metrics: metrics.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
            wall_s,
            threads: rayon::current_num_threads(),
            reference: false,
        }
    }

    /// The value of metric `name` (None if the row has no such column).
    pub fn metric(&self, name: &str) -> Option<f64> {
        self.metrics.iter().find(|(k, _)| k == name).map(|(_, v)| *v)
    }

    /// Sets metric `name` (appending the column if new).
    pub fn set_metric(&mut self, name: &str, value: f64) {
        match self.metrics.iter_mut().find(|(k, _)| k == name) {
            Some(m) => m.1 = value,
            None => self.metrics.push((name.to_string(), value)),
        }
    }
}

/// A metric that is plotted as an error against the wall time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorAxis {
    /// The metric column.
    pub metric: String,
    /// Axis label (what the error is, against what, unit).
    pub label: String,
    /// Whether the reference row is left out of this panel (its error is 0 by definition).
    pub skip_reference: bool,
}

/// The result of sweeping one case.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseSweep {
    /// Case name.
    pub case: String,
    /// What was varied, the reference, and any shortening of the runs (CSV header comment).
    pub notes: Vec<String>,
    /// The metrics plotted against the wall time, one panel each.
    pub errors: Vec<ErrorAxis>,
    /// One row per run.
    pub rows: Vec<Row>,
}

impl CaseSweep {
    /// The (wall time, |error|) points of `axis`, with the row index of each; rows with a
    /// non-finite time or error are left out.
    pub fn points(&self, axis: &ErrorAxis) -> Vec<(usize, f64, f64)> {
        self.rows
            .iter()
            .enumerate()
            .filter(|(_, r)| !(axis.skip_reference && r.reference))
            .filter_map(|(i, r)| {
                let e = r.metric(&axis.metric)?.abs();
                (e.is_finite() && r.wall_s.is_finite()).then_some((i, r.wall_s, e))
            })
            .collect()
    }

    /// Row indices on the Pareto front of `axis`, in order of increasing wall time.
    pub fn front(&self, axis: &ErrorAxis) -> Vec<usize> {
        let pts = self.points(axis);
        let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.1, p.2)).collect();
        pareto_front(&xy).into_iter().map(|k| pts[k].0).collect()
    }
}

/// Errors within this relative difference count as equal in [`pareto_front`]: a run that is
/// slower for an error smaller only in the last digits (e.g. a smaller step when the spatial
/// error dominates) is not a trade-off worth listing.
pub const ERROR_TIE: f64 = 1e-3;

/// Indices of the points (cost, error) that no other point dominates, in order of increasing
/// cost. `q` dominates `p` when q is at most as costly, its error is at most p's (within
/// [`ERROR_TIE`]), and it is strictly cheaper or clearly (beyond the tie) more accurate.
/// Points with a non-finite coordinate are never on the front.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let dominates = |q: &(f64, f64), p: &(f64, f64)| {
        q.0 <= p.0 && q.1 <= p.1 * (1.0 + ERROR_TIE) && (q.0 < p.0 || q.1 < p.1 * (1.0 - ERROR_TIE))
    };
    let mut front: Vec<usize> = (0..points.len())
        .filter(|&i| finite(&points[i]))
        .filter(|&i| !points.iter().any(|q| finite(q) && dominates(q, &points[i])))
        .collect();
    front.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0));
    front
}

/// The machine a sweep ran on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    /// Logical CPUs available to the process (`nproc`).
    pub nproc: usize,
    /// CPU model (first `model name` of /proc/cpuinfo; "unknown" elsewhere).
    pub cpu_model: String,
    /// rayon threads.
    pub rayon_threads: usize,
    /// 1-, 5- and 15-minute load averages at the start (/proc/loadavg; empty elsewhere).
    pub load_average: String,
}

impl Machine {
    /// Describes this machine now.
    pub fn here() -> Self {
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| {
                t.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, m)| m.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        let load_average = std::fs::read_to_string("/proc/loadavg")
            .map(|t| t.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
            .unwrap_or_default();
        Machine {
            nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
            cpu_model,
            rayon_threads: rayon::current_num_threads(),
            load_average,
        }
    }

    /// One line for headers and plot titles.
    pub fn describe(&self) -> String {
        format!(
            "{} ({} CPUs, {} rayon threads, load {})",
            self.cpu_model, self.nproc, self.rayon_threads, self.load_average
        )
    }
}

/// The progress callback of a sweep: called with every finished run.
pub type Report<'a> = &'a mut dyn FnMut(&Row);

/// The ladder runner of a case.
pub type RunLadder = fn(Size, Report<'_>) -> Result<CaseSweep, CouplerError>;

/// A registered sweep case.
pub struct SweepCase {
    /// Name on the command line (the verification case it reuses).
    pub name: &'static str,
    /// One line: what is varied, against what.
    pub description: &'static str,
    /// Runs the ladder; `report` is called after every run (progress).
    pub run: RunLadder,
}

/// All sweep cases, in the order `cosim bench sweep` runs them (cheap ones first).
pub fn cases() -> Vec<SweepCase> {
    vec![
        SweepCase {
            name: "restitution",
            description: restitution::DESCRIPTION,
            run: restitution::sweep,
        },
        SweepCase { name: "occupancy", description: occupancy::DESCRIPTION, run: occupancy::sweep },
        SweepCase {
            name: "projection",
            description: projection::DESCRIPTION,
            run: projection::sweep,
        },
        SweepCase { name: "stokes-layer", description: stokes::DESCRIPTION, run: stokes::sweep },
        SweepCase {
            name: "sheet-flow-quick",
            description: sheet_flow::DESCRIPTION,
            run: sheet_flow::sweep,
        },
        SweepCase { name: "tencate-re4.1", description: tencate::DESCRIPTION, run: tencate::sweep },
    ]
}

/// Looks up sweep cases by name (all of them for an empty list), in the order given.
pub fn select(names: &[String]) -> Result<Vec<SweepCase>, CouplerError> {
    if names.is_empty() {
        return Ok(cases());
    }
    let known = cases().iter().map(|c| c.name).collect::<Vec<_>>().join(", ");
    names
        .iter()
        .map(|n| {
            cases()
                .into_iter()
                .find(|c| c.name == n)
                .ok_or_else(|| CouplerError::UnknownCase { name: n.clone(), known: known.clone() })
        })
        .collect()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.into() }
}

/// The CSV text of a case: `#` comment lines (case, notes, machine), a header, one row per run:
/// `label`, the setting columns, the metric columns, `wall_s`, `threads`, `reference`
/// (1 for the reference run) and `pareto_<metric>` (1 when on that metric's front).
pub fn to_csv(sweep: &CaseSweep, machine: &Machine) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# cosim bench sweep: {}", sweep.case);
    for n in &sweep.notes {
        let _ = writeln!(s, "# {n}");
    }
    let _ = writeln!(s, "# machine: {}", machine.describe());
    let fronts: Vec<Vec<usize>> = sweep.errors.iter().map(|a| sweep.front(a)).collect();
    let mut header = vec!["label".to_string()];
    if let Some(r) = sweep.rows.first() {
        header.extend(r.settings.iter().map(|(k, _)| k.clone()));
        header.extend(r.metrics.iter().map(|(k, _)| k.clone()));
    }
    header.extend(["wall_s", "threads", "reference"].map(String::from));
    header.extend(sweep.errors.iter().map(|a| format!("pareto_{}", a.metric)));
    let _ = writeln!(s, "{}", header.join(","));
    for (i, r) in sweep.rows.iter().enumerate() {
        let mut f = vec![csv_field(&r.label)];
        f.extend(r.settings.iter().map(|(_, v)| csv_field(&v.to_string())));
        f.extend(r.metrics.iter().map(|(_, v)| format!("{v:e}")));
        f.push(format!("{:.6}", r.wall_s));
        f.push(r.threads.to_string());
        f.push(u8::from(r.reference).to_string());
        f.extend(fronts.iter().map(|fr| u8::from(fr.contains(&i)).to_string()));
        let _ = writeln!(s, "{}", f.join(","));
    }
    s
}

/// Writes `dir/<case>.csv` and `dir/<case>.png`; returns their paths.
pub fn write_case(
    dir: &Path,
    sweep: &CaseSweep,
    machine: &Machine,
) -> Result<[std::path::PathBuf; 2], CouplerError> {
    let csv = dir.join(format!("{}.csv", sweep.case));
    crate::output::write_atomic(&csv, to_csv(sweep, machine).as_bytes())?;
    let png = dir.join(format!("{}.png", sweep.case));
    plot::write_png(&png, sweep, machine)?;
    Ok([csv, png])
}

/// The JSON object of one case in `sweep.json`: the case, the size, the machine, the notes,
/// the error axes, the rows and the Pareto fronts (row indices per error metric).
pub fn case_json(c: &CaseSweep, machine: &Machine, size: Size) -> serde_json::Value {
    let rows: Vec<serde_json::Value> = c.rows.iter().map(row_json).collect();
    let fronts: serde_json::Map<String, serde_json::Value> =
        c.errors.iter().map(|a| (a.metric.clone(), serde_json::json!(c.front(a)))).collect();
    serde_json::json!({
        "case": c.case,
        "size": match size { Size::Test => "test", Size::Full => "full" },
        "machine": machine,
        "notes": c.notes,
        "errors": c.errors,
        "rows": rows,
        "pareto": fronts,
    })
}

/// The `sweep.json` object {"cases": [...]}: the cases of `previous` (an earlier sweep.json of
/// the same folder) that were not run again, in their order, then the cases of `sweeps`, each
/// with the machine as it was when the case started (replacing an earlier entry of the same
/// name in place). So a single case can be re-run
/// into a folder without losing the others; each case carries its own machine and size.
pub fn merge_json(
    previous: Option<&serde_json::Value>,
    sweeps: &[(CaseSweep, Machine)],
    size: Size,
) -> serde_json::Value {
    let mut cases: Vec<serde_json::Value> =
        previous.and_then(|p| p["cases"].as_array()).cloned().unwrap_or_default();
    // A file from before cases carried their own machine and size: copy the file's.
    if let Some(p) = previous {
        for e in &mut cases {
            for key in ["machine", "size"] {
                if e.get(key).is_none() && !p[key].is_null() {
                    e[key] = p[key].clone();
                }
            }
        }
    }
    for (c, machine) in sweeps {
        let entry = case_json(c, machine, size);
        match cases.iter_mut().find(|e| e["case"] == serde_json::json!(c.case)) {
            Some(e) => *e = entry,
            None => cases.push(entry),
        }
    }
    serde_json::json!({ "cases": cases })
}

/// One row as a JSON object {label, settings: {..}, metrics: {..}, wall_s, threads, reference}.
pub fn row_json(r: &Row) -> serde_json::Value {
    let settings: serde_json::Map<String, serde_json::Value> =
        r.settings.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
    let metrics: serde_json::Map<String, serde_json::Value> =
        r.metrics.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
    serde_json::json!({
        "label": r.label,
        "settings": settings,
        "metrics": metrics,
        "wall_s": r.wall_s,
        "threads": r.threads,
        "reference": r.reference,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_front_keeps_exactly_the_undominated_points() {
        // (cost, error): 0 and 2 and 4 trade cost for error; 1 is dominated by 0 (costlier and
        // worse); 3 is dominated by 2 (same cost, worse); 5 has a NaN error; 6 ties 4 exactly
        // (neither dominates the other).
        let pts = [
            (1.0, 0.5),
            (2.0, 0.6),
            (3.0, 0.1),
            (3.0, 0.2),
            (10.0, 0.01),
            (0.1, f64::NAN),
            (10.0, 0.01),
        ];
        assert_eq!(pareto_front(&pts), vec![0, 2, 4, 6]);
        // A single point is its own front; a point better in both dominates all others.
        assert_eq!(pareto_front(&[(5.0, 5.0)]), vec![0]);
        assert_eq!(pareto_front(&[(2.0, 2.0), (1.0, 1.0), (3.0, 1.0), (1.0, 3.0)]), vec![1]);
        assert!(pareto_front(&[]).is_empty());
        // Errors equal within the tie: the cheaper run dominates; two equal-cost near-ties
        // both stay; a clearly smaller error (0.2 %) is a trade-off and stays.
        assert_eq!(pareto_front(&[(1.0, 1.0), (2.0, 1.0 - 1e-9), (3.0, 0.998)]), vec![0, 2]);
        assert_eq!(pareto_front(&[(1.0, 1.0), (1.0, 1.0 + 1e-9)]), vec![0, 1]);
    }

    #[test]
    fn merge_replaces_rerun_cases_and_keeps_the_others() {
        let m = Machine {
            nproc: 2,
            cpu_model: "cpu".into(),
            rayon_threads: 2,
            load_average: String::new(),
        };
        let case = |name: &str, err: f64| CaseSweep {
            case: name.into(),
            notes: Vec::new(),
            errors: Vec::new(),
            rows: vec![Row::new("r".into(), Vec::new(), vec![("err", err)], 1.0)],
        };
        let first = merge_json(
            None,
            &[(case("a", 1.0), m.clone()), (case("b", 2.0), m.clone())],
            Size::Full,
        );
        let second = merge_json(
            Some(&first),
            &[(case("a", 3.0), m.clone()), (case("c", 4.0), m.clone())],
            Size::Test,
        );
        let cases = second["cases"].as_array().expect("cases");
        let names: Vec<&str> = cases.iter().map(|c| c["case"].as_str().expect("name")).collect();
        assert_eq!(names, ["a", "b", "c"]);
        assert_eq!(cases[0]["rows"][0]["metrics"]["err"], 3.0);
        assert_eq!(cases[0]["size"], "test");
        assert_eq!(cases[1]["rows"][0]["metrics"]["err"], 2.0);
        assert_eq!(cases[1]["size"], "full");
    }

    #[test]
    fn csv_has_one_row_per_run_and_marks_the_front() {
        let mut rows = vec![
            Row::new("a".into(), vec![("n", Setting::Num(1.0))], vec![("err", 0.5)], 1.0),
            Row::new("b".into(), vec![("n", Setting::Num(2.0))], vec![("err", 0.7)], 2.0),
            Row::new("c, ref".into(), vec![("n", Setting::Num(4.0))], vec![("err", 0.0)], 4.0),
        ];
        rows[2].reference = true;
        let sweep = CaseSweep {
            case: "x".into(),
            notes: vec!["note".into()],
            errors: vec![ErrorAxis {
                metric: "err".into(),
                label: "e".into(),
                skip_reference: true,
            }],
            rows,
        };
        let m = Machine {
            nproc: 2,
            cpu_model: "cpu".into(),
            rayon_threads: 2,
            load_average: String::new(),
        };
        let csv = to_csv(&sweep, &m);
        let data: Vec<&str> = csv.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(data[0], "label,n,err,wall_s,threads,reference,pareto_err");
        assert_eq!(data.len(), 4);
        assert!(data[1].ends_with(",0,1"), "{}", data[1]);
        assert!(data[2].ends_with(",0,0"), "{}", data[2]);
        assert!(data[3].starts_with("\"c, ref\",4,"), "{}", data[3]);
        assert!(data[3].ends_with(",1,0"), "{}", data[3]);
    }
}

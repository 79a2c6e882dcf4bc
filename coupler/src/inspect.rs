//! Summary of a coupling log (`cosim inspect`): scene, steps, channels, diagnostics, first fault.
//!
//! Works on complete logs, on logs whose writer was killed (no summary section, cut inside a
//! chunk: everything up to the last whole chunk is summarised and the cut is reported as
//! TRUNCATED) and on damaged logs (a chunk in the middle fails its CRC or does not unpack: the
//! log is reported as DAMAGED, naming the chunk, its byte offset and the steps lost, and the
//! intact chunks after it are summarised too).

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::record::reader::Damage;
use crate::record::writer::{METADATA_NAME, SCENE_ATTACHMENT};
use crate::record::{LogEvent, Truncation, read_log};
use crate::schema::{Channel, DemDiagnostics, Fault, FluidDiagnostics, StepControl, decode};

/// Min / mean / max / last of one diagnostic over the steps of a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeriesSummary {
    /// Values seen.
    pub count: u64,
    /// Of which NaN or infinite (left out of min, mean and max).
    pub non_finite: u64,
    /// Smallest finite value.
    #[serde(with = "crate::schema::real")]
    pub min: f64,
    /// Mean of the finite values.
    #[serde(with = "crate::schema::real")]
    pub mean: f64,
    /// Largest finite value.
    #[serde(with = "crate::schema::real")]
    pub max: f64,
    /// Last value (finite or not).
    #[serde(with = "crate::schema::real")]
    pub last: f64,
    #[serde(skip)]
    sum: f64,
}

impl SeriesSummary {
    fn new() -> Self {
        Self {
            count: 0,
            non_finite: 0,
            min: f64::NAN,
            mean: f64::NAN,
            max: f64::NAN,
            last: f64::NAN,
            sum: 0.0,
        }
    }

    fn push(&mut self, v: f64) {
        self.count += 1;
        self.last = v;
        if !v.is_finite() {
            self.non_finite += 1;
            return;
        }
        let n = (self.count - self.non_finite) as f64;
        self.min = if n == 1.0 { v } else { self.min.min(v) };
        self.max = if n == 1.0 { v } else { self.max.max(v) };
        self.sum += v;
        self.mean = self.sum / n;
    }
}

/// The coupling steps found in the log (from `/coupling/step`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepsSummary {
    /// Step-control messages.
    pub count: u64,
    /// First step index.
    pub first: Option<u64>,
    /// Last step index.
    pub last: Option<u64>,
    /// Simulated time at the start of the first step, s.
    pub t_first_s: Option<f64>,
    /// Simulated time at the end of the last step (t + dt), s.
    pub t_end_s: Option<f64>,
    /// Fluid time step over the steps, s.
    pub dt_s: Option<SeriesSummary>,
    /// DEM sub-steps per step.
    pub n_sub: Option<SeriesSummary>,
}

/// One channel of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelSummary {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Messages.
    pub messages: u64,
    /// Payload bytes (uncompressed).
    pub bytes: u64,
    /// Log time of the first message, s.
    pub first_time_s: Option<f64>,
    /// Log time of the last message, s.
    pub last_time_s: Option<f64>,
}

/// Steps whose step control was in a damaged stretch: `first..=last` (`last` absent: up to the
/// end of the log).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepsLost {
    /// First step lost.
    pub first: u64,
    /// Last step lost (`None`: every step after `first`, the damage reaches the end).
    pub last: Option<u64>,
}

/// A damaged stretch of the log and the coupling steps it cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DamageSummary {
    /// Where, what failed, where reading resumed.
    #[serde(flatten)]
    pub damage: Damage,
    /// The last step control read before the damage.
    pub last_step_before: Option<u64>,
    /// The first step control read after it.
    pub first_step_after: Option<u64>,
    /// The steps whose step control is lost (none when the damage lies between two steps).
    pub steps_lost: Option<StepsLost>,
}

impl DamageSummary {
    fn finish(&mut self) {
        if self.damage.in_summary {
            return;
        }
        let first = self.last_step_before.map_or(0, |s| s.saturating_add(1));
        self.steps_lost = match self.first_step_after {
            Some(a) if a > first => Some(StepsLost { first, last: Some(a - 1) }),
            Some(_) => None,
            None => Some(StepsLost { first, last: None }),
        };
    }

    /// The lines of the text report.
    fn text(&self) -> String {
        let mut o = format!("DAMAGED    {}\n", self.damage.describe());
        if self.damage.in_summary {
            o.push_str("           no message lost: the damage is in the summary section\n");
            return o;
        }
        let lost = match &self.steps_lost {
            Some(StepsLost { first, last: Some(l) }) if first == l => {
                format!("step {first} lost (its step control is in the damaged stretch)")
            }
            Some(StepsLost { first, last: Some(l) }) => {
                format!("steps {first}..={l} lost (their step controls are in the damaged stretch)")
            }
            Some(StepsLost { first, last: None }) => {
                format!("steps from {first} on lost (the damage reaches the end of the messages)")
            }
            None => "no step control lost".to_string(),
        };
        let edges: Vec<String> = [self.last_step_before, self.first_step_after]
            .iter()
            .flatten()
            .map(u64::to_string)
            .collect();
        let edges = match edges.as_slice() {
            [] => String::new(),
            [one] => format!("; step {one} may lack messages"),
            [a, b] if a == b => format!("; step {a} may lack messages"),
            [a, b, ..] => format!("; steps {a} and {b} may lack messages"),
        };
        o.push_str(&format!("           {lost}{edges}\n"));
        o
    }
}

/// Everything `cosim inspect` says about a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InspectReport {
    /// The log file.
    pub path: String,
    /// File size, bytes.
    pub file_bytes: u64,
    /// The writer finished (footer present).
    pub complete: bool,
    /// A summary section was present.
    pub has_summary: bool,
    /// Where the log stops early, if it does (a killed writer).
    pub truncation: Option<Truncation>,
    /// Damaged stretches that were skipped (the intact chunks after them are summarised).
    #[serde(default)]
    pub damage: Vec<DamageSummary>,
    /// Messages read.
    #[serde(default)]
    pub messages: u64,
    /// Messages the summary's statistics count (when the log has them): more than `messages`
    /// when damage lost some.
    #[serde(default)]
    pub indexed_messages: Option<u64>,
    /// The run metadata (versions, thread counts, mode, policy).
    pub metadata: BTreeMap<String, String>,
    /// The scene file attached to the log.
    pub scene: Option<String>,
    /// The coupling steps.
    pub steps: StepsSummary,
    /// The channels, by topic.
    pub channels: Vec<ChannelSummary>,
    /// Fluid diagnostics, by field (`stage_time_s.NAME` for stage timings).
    pub fluid: BTreeMap<String, SeriesSummary>,
    /// DEM diagnostics, by field.
    pub dem: BTreeMap<String, SeriesSummary>,
    /// Faults in the log.
    pub fault_count: u64,
    /// The first fault.
    pub first_fault: Option<Fault>,
    /// Messages that failed to decode (the first ten errors).
    pub decode_errors: Vec<String>,
}

/// Summarises the log at `path`.
pub fn inspect(path: &Path) -> Result<InspectReport, CouplerError> {
    let mut metadata = BTreeMap::new();
    let mut scene = None;
    let mut channels: BTreeMap<u16, ChannelSummary> = BTreeMap::new();
    let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let mut steps = StepsSummary::default();
    let mut dt = SeriesSummary::new();
    let mut n_sub = SeriesSummary::new();
    let mut fluid: BTreeMap<String, SeriesSummary> = BTreeMap::new();
    let mut dem: BTreeMap<String, SeriesSummary> = BTreeMap::new();
    let mut fault_count = 0;
    let mut first_fault = None;
    let mut decode_errors = Vec::new();
    let mut damage: Vec<DamageSummary> = Vec::new();
    // Damaged stretches still waiting for the first step control after them.
    let mut awaiting_step: Vec<usize> = Vec::new();

    let outcome = read_log(path, |event| {
        match event {
            LogEvent::Damaged(d) => {
                awaiting_step.push(damage.len());
                damage.push(DamageSummary {
                    damage: d.clone(),
                    last_step_before: steps.last,
                    first_step_after: None,
                    steps_lost: None,
                });
            }
            LogEvent::Metadata { name, entries } if name == METADATA_NAME => {
                metadata.extend(entries.iter().map(|(k, v)| (k.clone(), v.clone())));
            }
            LogEvent::Attachment(a) if a.name == SCENE_ATTACHMENT => {
                scene = Some(String::from_utf8_lossy(&a.data).into_owned());
            }
            LogEvent::Schema(s) => {
                schemas.insert(s.id, (s.name.clone(), s.encoding.clone()));
            }
            LogEvent::Channel(c) => {
                let (schema, schema_encoding) =
                    schemas.get(&c.schema_id).cloned().unwrap_or_default();
                channels.insert(
                    c.id,
                    ChannelSummary {
                        topic: c.topic.clone(),
                        schema,
                        schema_encoding,
                        message_encoding: c.message_encoding.clone(),
                        messages: 0,
                        bytes: 0,
                        first_time_s: None,
                        last_time_s: None,
                    },
                );
            }
            LogEvent::Message { channel, log_time_ns, data, .. } => {
                if let Some(cs) = channels.get_mut(&channel.id) {
                    let t = log_time_ns as f64 * 1e-9;
                    cs.messages += 1;
                    cs.bytes += data.len() as u64;
                    cs.first_time_s.get_or_insert(t);
                    cs.last_time_s = Some(t);
                }
                let mut note = |e: CouplerError| {
                    if decode_errors.len() < 10 {
                        decode_errors.push(e.to_string());
                    }
                };
                match Channel::from_topic(&channel.topic) {
                    Some(c @ Channel::Step) => match decode::<StepControl>(c, data) {
                        Ok(s) => {
                            for i in awaiting_step.drain(..) {
                                damage[i].first_step_after = Some(s.step);
                            }
                            steps.count += 1;
                            steps.first.get_or_insert(s.step);
                            steps.t_first_s.get_or_insert(s.t_s);
                            steps.last = Some(s.step);
                            steps.t_end_s = Some(s.t_s + s.dt_s);
                            dt.push(s.dt_s);
                            n_sub.push(f64::from(s.n_sub));
                        }
                        Err(e) => note(e),
                    },
                    Some(c @ Channel::FluidDiagnostics) => {
                        match decode::<FluidDiagnostics>(c, data) {
                            Ok(d) => {
                                let mut put = |k: &str, v: f64| {
                                    fluid
                                        .entry(k.to_string())
                                        .or_insert_with(SeriesSummary::new)
                                        .push(v)
                                };
                                put("cfl", d.cfl);
                                put("max_div_1_s", d.max_div_1_s);
                                put("poisson_iters", f64::from(d.poisson_iters));
                                put("poisson_residual", d.poisson_residual);
                                put("ke_j", d.ke_j);
                                for (k, v) in &d.stage_time_s {
                                    put(&format!("stage_time_s.{k}"), *v);
                                }
                            }
                            Err(e) => note(e),
                        }
                    }
                    Some(c @ Channel::DemDiagnostics) => match decode::<DemDiagnostics>(c, data) {
                        Ok(d) => {
                            let mut put = |k: &str, v: f64| {
                                dem.entry(k.to_string()).or_insert_with(SeriesSummary::new).push(v)
                            };
                            put("contact_count", d.contact_count as f64);
                            put("max_overlap_ratio", d.max_overlap_ratio);
                            put("n_sub", f64::from(d.n_sub));
                            for (k, v) in &d.stage_time_s {
                                put(&format!("stage_time_s.{k}"), *v);
                            }
                        }
                        Err(e) => note(e),
                    },
                    Some(c @ Channel::Fault) => match decode::<Fault>(c, data) {
                        Ok(f) => {
                            fault_count += 1;
                            if first_fault.is_none() {
                                first_fault = Some(f);
                            }
                        }
                        Err(e) => note(e),
                    },
                    _ => {}
                }
            }
            _ => {}
        }
        Ok(())
    })?;
    if dt.count > 0 {
        steps.dt_s = Some(dt);
        steps.n_sub = Some(n_sub);
    }
    for d in &mut damage {
        d.finish();
    }
    let mut channels: Vec<ChannelSummary> = channels.into_values().collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(InspectReport {
        path: outcome.path,
        file_bytes: outcome.file_bytes,
        complete: outcome.complete,
        has_summary: outcome.has_summary,
        truncation: outcome.truncation,
        damage,
        messages: outcome.messages,
        indexed_messages: outcome.indexed_messages,
        metadata,
        scene,
        steps,
        channels,
        fluid,
        dem,
        fault_count,
        first_fault,
        decode_errors,
    })
}

fn series_line(out: &mut String, name: &str, s: &SeriesSummary) {
    let _ = write!(
        out,
        "    {name:<28} min {:<12.5e} mean {:<12.5e} max {:<12.5e} last {:.5e}",
        s.min, s.mean, s.max, s.last
    );
    if s.non_finite > 0 {
        let _ = write!(out, "  ({} non-finite)", s.non_finite);
    }
    out.push('\n');
}

impl InspectReport {
    /// The JSON form (`cosim inspect --json`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("an InspectReport always serialises")
    }

    /// The human-readable form (`cosim inspect`).
    pub fn to_text(&self) -> String {
        let mut o = String::new();
        let _ = writeln!(o, "log        {} ({} bytes)", self.path, self.file_bytes);
        match &self.truncation {
            None if self.damage.is_empty() => {
                let _ = writeln!(o, "status     complete (summary: {})", yes_no(self.has_summary));
            }
            None => {
                let stretches = self.damage.len();
                let _ = writeln!(
                    o,
                    "status     DAMAGED: the writer finished (summary: {}), but {stretches} damaged \
                     stretch{} could not be read and {} skipped; {}",
                    yes_no(self.has_summary),
                    if stretches == 1 { "" } else { "es" },
                    if stretches == 1 { "was" } else { "were" },
                    self.messages_line()
                );
            }
            Some(t) => {
                let _ = writeln!(
                    o,
                    "status     TRUNCATED: read up to byte {} of {}: {}",
                    t.valid_bytes, self.file_bytes, t.detail
                );
            }
        }
        for d in &self.damage {
            o.push_str(&d.text());
        }
        if !self.metadata.is_empty() {
            let kv: Vec<String> = self.metadata.iter().map(|(k, v)| format!("{k}={v}")).collect();
            let _ = writeln!(o, "metadata   {}", kv.join(" "));
        }
        match &self.scene {
            Some(s) => {
                let _ = writeln!(o, "scene      attached ({} lines):", s.lines().count());
                for line in s.lines().take(40) {
                    let _ = writeln!(o, "    | {line}");
                }
                if s.lines().count() > 40 {
                    let _ = writeln!(o, "    | …");
                }
            }
            None => {
                let _ = writeln!(o, "scene      (none attached)");
            }
        }
        let s = &self.steps;
        match (s.first, s.last) {
            (Some(a), Some(b)) => {
                let _ = writeln!(
                    o,
                    "steps      {} step messages, steps {a}..={b}, t = {:.6} .. {:.6} s",
                    s.count,
                    s.t_first_s.unwrap_or(f64::NAN),
                    s.t_end_s.unwrap_or(f64::NAN)
                );
                if let Some(dt) = &s.dt_s {
                    series_line(&mut o, "dt_s", dt);
                }
                if let Some(n) = &s.n_sub {
                    series_line(&mut o, "n_sub", n);
                }
            }
            _ => {
                let _ = writeln!(o, "steps      none recorded");
            }
        }
        let _ = writeln!(o, "channels");
        for c in &self.channels {
            let _ = writeln!(
                o,
                "    {:<20} {:<26} {:>8} msgs {:>12} bytes  ({}/{})",
                c.topic, c.schema, c.messages, c.bytes, c.schema_encoding, c.message_encoding
            );
        }
        for (title, map) in [("fluid diagnostics", &self.fluid), ("dem diagnostics", &self.dem)] {
            if !map.is_empty() {
                let _ = writeln!(o, "{title}");
                for (k, v) in map {
                    series_line(&mut o, k, v);
                }
            }
        }
        match &self.first_fault {
            Some(f) => {
                let _ = write!(
                    o,
                    "first fault ({} in all): {} side, step {}, {:?}: {}",
                    self.fault_count, f.side, f.step, f.kind, f.detail
                );
                if let Some(p) = f.particle {
                    let _ = write!(o, "; particle {p}");
                }
                if let Some(c) = f.cell {
                    let _ = write!(o, "; cell {c:?}");
                }
                if let Some(fl) = &f.field {
                    let _ = write!(o, "; field {fl}");
                }
                if let Some(v) = f.value {
                    let _ = write!(o, "; value {v:e}");
                }
                o.push('\n');
            }
            None => {
                let _ = writeln!(o, "faults     none");
            }
        }
        for e in &self.decode_errors {
            let _ = writeln!(o, "decode error: {e}");
        }
        o
    }
}

impl InspectReport {
    fn messages_line(&self) -> String {
        match self.indexed_messages {
            Some(n) if n > self.messages => format!(
                "{} of the {n} messages the summary counts were read ({} lost)",
                self.messages,
                n - self.messages
            ),
            Some(n) => {
                format!("{} of the {n} messages the summary counts were read", self.messages)
            }
            None => format!("{} messages were read", self.messages),
        }
    }
}

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

impl fmt::Display for InspectReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_text())
    }
}

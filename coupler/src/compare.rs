//! Step-by-step comparison of two streams of coupling messages (`cosim diff`, `cosim replay`).
//!
//! A [`Comparator`] takes the messages of one coupling step from each side ("A" and "B"),
//! compares them per channel and per field — particle by particle id, occupancy entry by
//! (particle, cell) — under an absolute + relative [`Tolerance`] (default 0: bit-exact), and
//! accumulates a [`CompareReport`]: the FIRST difference (step, channel, field, particle id or
//! cell, both values, magnitude), counts of differing steps and values, the largest difference
//! per field, steps present on one side only. [`compare_logs`] drives it over two MCAP logs,
//! streaming (one reader thread per log, a few steps in memory), and also notes different
//! scenes, metadata and truncation.
//!
//! A comparison is only `equal` if something was compared and nothing was left out: no common
//! step at all ("NOTHING COMPARED"), or steps a damaged log lost or holds only in part (a chunk
//! that failed its CRC, see [`crate::record::reader::Damage`]; "INCOMPLETE", listed in
//! [`CompareReport::not_compared`]) make it unequal, so `cosim diff` exits with status 1.
//!
//! Not compared: wall-clock stage timings of the diagnostics (`stage_time_s`, they differ
//! between any two runs), handshakes (`/coupling/hello`) and the Foxglove visualisation
//! channels (derived from the kinematics, which are compared).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::{self, Write as _};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::record::reader::Damage;
use crate::record::writer::{METADATA_NAME, SCENE_ATTACHMENT};
use crate::record::{LogEvent, ReadOutcome, read_log};
use crate::schema::{
    Channel, DemDiagnostics, Fault, FluidDiagnostics, HydroLoads, Message, Occupancy,
    ParticleKinematics, SparseFractions, StepControl,
};

/// When two numbers count as equal: `|a − b| ≤ abs + rel · max(|a|, |b|)`.
///
/// With both at 0 (the default) only bitwise identical values are equal (so `0.0` and `-0.0`
/// differ, and a NaN equals only a NaN with the same bits). A NaN never equals a number.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tolerance {
    /// Absolute tolerance, in the unit of each field. Default 0.
    pub abs: f64,
    /// Relative tolerance (dimensionless), against the larger magnitude. Default 0.
    pub rel: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self { abs: 0.0, rel: 0.0 }
    }
}

impl Tolerance {
    /// Bit-exact comparison.
    pub const EXACT: Tolerance = Tolerance { abs: 0.0, rel: 0.0 };

    /// Checks that both tolerances are finite and non-negative.
    pub fn validate(&self) -> Result<(), CouplerError> {
        for (name, v) in [
            ("absolute tolerance (--abs-tol)", self.abs),
            ("relative tolerance (--rel-tol)", self.rel),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(CouplerError::InvalidInput {
                    what: name.to_string(),
                    detail: format!("{v} is not allowed; give a finite number ≥ 0 (0 = bit-exact)"),
                });
            }
        }
        Ok(())
    }

    /// Whether the tolerance is zero (bit-exact comparison).
    pub fn is_exact(&self) -> bool {
        self.abs == 0.0 && self.rel == 0.0
    }

    /// Whether `a` and `b` are equal under this tolerance.
    pub fn equal(&self, a: f64, b: f64) -> bool {
        if a.to_bits() == b.to_bits() {
            return true;
        }
        if self.is_exact() || a.is_nan() || b.is_nan() {
            return false;
        }
        if a == b {
            // ±0, or equal infinities.
            return true;
        }
        (a - b).abs() <= self.abs + self.rel * a.abs().max(b.abs())
    }
}

/// What to compare.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompareOptions {
    /// Tolerance of every numeric field. Default bit-exact.
    pub tolerance: Tolerance,
    /// Channels to compare (empty: every compared channel, see [`COMPARED_CHANNELS`]).
    pub channels: Vec<Channel>,
    /// Whether steps (or a channel's messages) present on one side only make the comparison
    /// fail. Default true; false compares the common steps only (and still lists the others).
    pub require_same_steps: bool,
    /// Name of side A in reports (the first log, or "log" in replay). Default "A".
    pub label_a: String,
    /// Name of side B in reports. Default "B".
    pub label_b: String,
}

impl Default for CompareOptions {
    fn default() -> Self {
        Self {
            tolerance: Tolerance::EXACT,
            channels: Vec::new(),
            require_same_steps: true,
            label_a: "A".to_string(),
            label_b: "B".to_string(),
        }
    }
}

/// The channels the comparison knows how to compare, in report order.
pub const COMPARED_CHANNELS: [Channel; 7] = [
    Channel::Step,
    Channel::Kinematics,
    Channel::Occupancy,
    Channel::Loads,
    Channel::FluidDiagnostics,
    Channel::DemDiagnostics,
    Channel::Fault,
];

/// Parses a channel given by topic (`/dem/kinematics`) or short name (`kinematics`, `step`,
/// `occupancy`, `loads`, `fluid-diagnostics`, `dem-diagnostics`, `fault`).
pub fn parse_channel(text: &str) -> Result<Channel, CouplerError> {
    let t = text.trim();
    let by_name = match t.to_ascii_lowercase().replace('_', "-").as_str() {
        "step" | "steps" | "control" => Some(Channel::Step),
        "kinematics" => Some(Channel::Kinematics),
        "occupancy" => Some(Channel::Occupancy),
        "loads" => Some(Channel::Loads),
        "fluid-diagnostics" => Some(Channel::FluidDiagnostics),
        "dem-diagnostics" => Some(Channel::DemDiagnostics),
        "fault" | "faults" => Some(Channel::Fault),
        _ => None,
    };
    match by_name.or_else(|| Channel::from_topic(t)) {
        Some(c) if COMPARED_CHANNELS.contains(&c) => Ok(c),
        _ => Err(CouplerError::InvalidInput {
            what: format!("channel '{text}'"),
            detail: format!(
                "not a compared channel; use one of: {} (or the short names step, kinematics, \
                 occupancy, loads, fluid-diagnostics, dem-diagnostics, fault)",
                COMPARED_CHANNELS.map(Channel::topic).join(", ")
            ),
        }),
    }
}

/// One value of a difference: a number, a text, or absent on that side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Value {
    /// A number (NaN and infinities as the strings "NaN", "Infinity", "-Infinity").
    Number(#[serde(with = "crate::schema::real")] f64),
    /// A text (fault kinds, details; counts of a structural difference).
    Text(String),
    /// Not present on this side (`null`).
    Missing,
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            // Shortest round-trip form: the exact value.
            Value::Number(v) => write!(f, "{v:e}"),
            Value::Text(t) => write!(f, "{t:?}"),
            Value::Missing => f.write_str("(absent)"),
        }
    }
}

/// A cell of an occupancy difference.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellRef {
    /// Staggered location: `centre`, `face_x`, `face_y` or `face_z`.
    pub location: String,
    /// Linear index on that location's grid.
    pub index: u32,
    /// `[i, j, k]` on that location's grid.
    pub ijk: [u32; 3],
}

/// One difference between side A and side B.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Difference {
    /// Coupling step.
    pub step: u64,
    /// Channel topic (e.g. `/dem/kinematics`).
    pub channel: String,
    /// Field, as named in the message schema (e.g. `velocities_m_s`, `centre.fraction`).
    pub field: String,
    /// Component (`x`, `y`, `z`, `w` of a quaternion), if the field is a vector.
    pub component: Option<String>,
    /// Particle id, when the difference belongs to one particle.
    pub particle_id: Option<u32>,
    /// Position of the particle in the message's arrays (side A's order when both exist).
    pub particle_index: Option<u32>,
    /// Cell, for occupancy.
    pub cell: Option<CellRef>,
    /// The value on side A.
    pub a: Value,
    /// The value on side B.
    pub b: Value,
    /// |a − b| (∞ when one side is absent or NaN, or the values are not numbers).
    #[serde(with = "crate::schema::real")]
    pub magnitude: f64,
    /// |a − b| / max(|a|, |b|) (∞ where the magnitude is; NaN for 0 vs −0).
    #[serde(with = "crate::schema::real")]
    pub relative: f64,
}

impl Difference {
    /// One line naming everything, with side labels.
    pub fn describe(&self, label_a: &str, label_b: &str) -> String {
        let mut s = format!("step {}, {} field {}", self.step, self.channel, self.field);
        if let Some(c) = &self.component {
            let _ = write!(s, " ({c})");
        }
        if let Some(id) = self.particle_id {
            let _ = write!(s, ", particle id {id}");
        }
        if let Some(i) = self.particle_index {
            let _ = write!(s, " (index {i})");
        }
        if let Some(c) = &self.cell {
            let _ = write!(
                s,
                ", cell {} [{}, {}, {}] on the {} grid",
                c.index, c.ijk[0], c.ijk[1], c.ijk[2], c.location
            );
        }
        let _ = write!(
            s,
            ": {label_a} = {}, {label_b} = {}, |{label_a}-{label_b}| = {:e} (relative {:e})",
            self.a, self.b, self.magnitude, self.relative
        );
        s
    }
}

/// How one field compared over the whole stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldStats {
    /// Channel topic.
    pub channel: String,
    /// Field name.
    pub field: String,
    /// Values compared (scalars; a 3-vector counts 3).
    pub compared: u64,
    /// Values that differ beyond the tolerance.
    pub differing: u64,
    /// Steps in which this field differs.
    pub differing_steps: u64,
    /// Largest |a − b| among the differing values.
    #[serde(with = "crate::schema::real")]
    pub max_magnitude: f64,
    /// Largest relative difference among the differing values.
    #[serde(with = "crate::schema::real")]
    pub max_relative: f64,
    /// Where the largest |a − b| is.
    pub max_at: Option<Difference>,
    #[serde(skip)]
    last_step: Option<u64>,
}

/// Inclusive ranges of steps, `[first, last]`.
pub type StepRanges = Vec<[u64; 2]>;

/// Steps that could not be compared, or not in full, because a log is damaged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NotCompared {
    /// The damaged log (its label: `A`, `B`, or `log` in replay).
    pub log: String,
    /// The steps (empty when the messages the damage lost belong to no step the comparison
    /// saw).
    pub steps: StepRanges,
    /// The damage: where it is and what failed.
    pub reason: String,
}

/// The outcome of a comparison in one word.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Equal within the tolerance, every step compared.
    Identical,
    /// A value differs (or, if required, a step or message is on one side only).
    Different,
    /// Nothing differs, but steps of a damaged log could not be compared.
    Incomplete,
    /// No step is in both logs.
    NothingCompared,
}

/// What a comparison found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompareReport {
    /// Name of side A.
    pub label_a: String,
    /// Name of side B.
    pub label_b: String,
    /// The tolerance used.
    pub tolerance: Tolerance,
    /// Channels compared (topics).
    pub channels: Vec<String>,
    /// No difference beyond the tolerance (and, if required, the same steps on both sides),
    /// at least one step compared, and no step left out because a log is damaged.
    pub equal: bool,
    /// Why `equal` is what it is.
    pub verdict: Verdict,
    /// Steps present on both sides (compared).
    pub common_steps: u64,
    /// Steps in which something differs.
    pub differing_steps: u64,
    /// Values that differ, over all fields and steps.
    pub differing_values: u64,
    /// The first difference (lowest step, in channel and field order within it).
    pub first: Option<Difference>,
    /// Per field, in channel and field order; only fields that were compared.
    pub fields: Vec<FieldStats>,
    /// Steps on side A only.
    pub steps_only_in_a: StepRanges,
    /// Steps on side B only.
    pub steps_only_in_b: StepRanges,
    /// Steps left out because a log is damaged (any makes the comparison unequal).
    #[serde(default)]
    pub not_compared: Vec<NotCompared>,
    /// Things worth knowing that are not value differences (different scenes, metadata,
    /// truncated logs, channels present on one side only).
    pub notes: Vec<String>,
}

/// Accumulates the comparison of two message streams, step by step.
///
/// Feed it each step with [`Comparator::compare_step`] (both sides) or
/// [`Comparator::only_in_a`] / [`Comparator::only_in_b`], then call [`Comparator::finish`].
pub struct Comparator {
    options: CompareOptions,
    channels: Vec<Channel>,
    fields: BTreeMap<(usize, String), FieldStats>,
    first: Option<Difference>,
    common_steps: u64,
    differing_steps: u64,
    differing_values: u64,
    missing_messages: u64,
    only_a: StepRanges,
    only_b: StepRanges,
    notes: Vec<String>,
    step_differs: bool,
    not_compared: Vec<NotCompared>,
}

impl Comparator {
    /// A comparator with `options` (the tolerance must be valid).
    pub fn new(options: CompareOptions) -> Result<Comparator, CouplerError> {
        options.tolerance.validate()?;
        let channels = if options.channels.is_empty() {
            COMPARED_CHANNELS.to_vec()
        } else {
            COMPARED_CHANNELS.into_iter().filter(|c| options.channels.contains(c)).collect()
        };
        if let Some(c) = options.channels.iter().find(|c| !COMPARED_CHANNELS.contains(c)) {
            return Err(CouplerError::InvalidInput {
                what: format!("channel {c}"),
                detail: format!(
                    "it is not compared; compared channels: {}",
                    COMPARED_CHANNELS.map(Channel::topic).join(", ")
                ),
            });
        }
        Ok(Comparator {
            options,
            channels,
            fields: BTreeMap::new(),
            first: None,
            common_steps: 0,
            differing_steps: 0,
            differing_values: 0,
            missing_messages: 0,
            only_a: Vec::new(),
            only_b: Vec::new(),
            notes: Vec::new(),
            step_differs: false,
            not_compared: Vec::new(),
        })
    }

    /// Whether `channel` is compared.
    pub fn compares(&self, channel: Channel) -> bool {
        self.channels.contains(&channel)
    }

    /// Adds a note to the report.
    pub fn note(&mut self, note: impl Into<String>) {
        self.notes.push(note.into());
    }

    /// Records that `step` exists on side A only.
    pub fn only_in_a(&mut self, step: u64) {
        push_range(&mut self.only_a, step);
    }

    /// Records that `step` exists on side B only.
    pub fn only_in_b(&mut self, step: u64) {
        push_range(&mut self.only_b, step);
    }

    /// Records that `steps` of the damaged log `log` (a label) could not be compared, or not in
    /// full, because of `reason`; the comparison is then not equal. Empty `steps`: the damage
    /// lost messages of no known step (still not equal).
    pub fn not_compared(&mut self, log: &str, steps: &[[u64; 2]], reason: &str) {
        match self.not_compared.iter_mut().find(|n| n.log == log && n.reason == reason) {
            Some(n) => {
                n.steps.extend_from_slice(steps);
                n.steps = merge_ranges(std::mem::take(&mut n.steps));
            }
            None => self.not_compared.push(NotCompared {
                log: log.to_string(),
                steps: merge_ranges(steps.to_vec()),
                reason: reason.to_string(),
            }),
        }
    }

    /// Moves the steps found on one side only that lie strictly between `after` and `before`
    /// (`None`: unbounded) to the steps not compared: the other log, `damaged` (side B when
    /// `damaged_is_b`), lost them to damage. Returns the steps moved.
    fn lost_to_damage(
        &mut self,
        damaged_is_b: bool,
        after: Option<u64>,
        before: Option<u64>,
        log: &str,
        reason: &str,
    ) -> StepRanges {
        let ranges = if damaged_is_b { &mut self.only_a } else { &mut self.only_b };
        let lo = after.map_or(Some(0), |s| s.checked_add(1));
        let hi = before.map_or(Some(u64::MAX), |s| s.checked_sub(1));
        let (Some(lo), Some(hi)) = (lo, hi) else { return Vec::new() };
        if lo > hi {
            return Vec::new();
        }
        let mut kept = Vec::new();
        let mut moved = Vec::new();
        for &[a, b] in ranges.iter() {
            if b < lo || a > hi {
                kept.push([a, b]);
                continue;
            }
            if a < lo {
                kept.push([a, lo - 1]);
            }
            moved.push([a.max(lo), b.min(hi)]);
            if b > hi {
                kept.push([hi + 1, b]);
            }
        }
        *ranges = kept;
        if !moved.is_empty() {
            self.not_compared(log, &moved, reason);
        }
        moved
    }

    /// Compares the messages of one coupling step (in any order; messages of channels not
    /// compared are ignored). A compared channel with messages on one side only is a
    /// difference when [`CompareOptions::require_same_steps`] holds.
    pub fn compare_step(&mut self, step: u64, a: &[Message], b: &[Message]) {
        self.common_steps += 1;
        self.step_differs = false;
        // The kinematics give particle ids to the occupancy's particle indices.
        let ids_a = a.iter().find_map(|m| match m {
            Message::Kinematics(k) => Some(k.ids.as_slice()),
            _ => None,
        });
        let ids_b = b.iter().find_map(|m| match m {
            Message::Kinematics(k) => Some(k.ids.as_slice()),
            _ => None,
        });
        for ci in 0..self.channels.len() {
            let channel = self.channels[ci];
            let ma: Vec<&Message> = a.iter().filter(|m| m.channel() == channel).collect();
            let mb: Vec<&Message> = b.iter().filter(|m| m.channel() == channel).collect();
            for k in 0..ma.len().max(mb.len()) {
                match (ma.get(k), mb.get(k)) {
                    (Some(x), Some(y)) => self.compare_message(ci, step, x, y, ids_a, ids_b),
                    (x, y) => {
                        if self.options.require_same_steps {
                            self.missing_message(ci, step, x.is_some(), y.is_some());
                        }
                    }
                }
            }
        }
        if self.step_differs {
            self.differing_steps += 1;
        }
    }

    /// Whether both sides hold as many messages of every compared channel.
    fn same_messages(&self, a: &[Message], b: &[Message]) -> bool {
        self.channels.iter().all(|&c| {
            a.iter().filter(|m| m.channel() == c).count()
                == b.iter().filter(|m| m.channel() == c).count()
        })
    }

    fn missing_message(&mut self, ci: usize, step: u64, in_a: bool, in_b: bool) {
        self.missing_messages += 1;
        let side =
            |present: bool| if present { Value::Text("message".into()) } else { Value::Missing };
        let d = Difference {
            step,
            channel: self.channels[ci].topic().to_string(),
            field: "(message)".to_string(),
            component: None,
            particle_id: None,
            particle_index: None,
            cell: None,
            a: side(in_a),
            b: side(in_b),
            magnitude: f64::INFINITY,
            relative: f64::INFINITY,
        };
        self.differ(ci, d);
    }

    fn compare_message(
        &mut self,
        ci: usize,
        step: u64,
        a: &Message,
        b: &Message,
        ids_a: Option<&[u32]>,
        ids_b: Option<&[u32]>,
    ) {
        let mut f = FieldCx { cmp: self, ci, step };
        match (a, b) {
            (Message::Step(a), Message::Step(b)) => f.step_control(a, b),
            (Message::Kinematics(a), Message::Kinematics(b)) => f.kinematics(a, b),
            (Message::Occupancy(a), Message::Occupancy(b)) => f.occupancy(a, b, ids_a, ids_b),
            (Message::Loads(a), Message::Loads(b)) => f.loads(a, b),
            (Message::FluidDiagnostics(a), Message::FluidDiagnostics(b)) => f.fluid_diag(a, b),
            (Message::DemDiagnostics(a), Message::DemDiagnostics(b)) => f.dem_diag(a, b),
            (Message::Fault(a), Message::Fault(b)) => f.fault(a, b),
            _ => {}
        }
    }

    fn stats(&mut self, ci: usize, field: &str) -> &mut FieldStats {
        let channel = self.channels[ci].topic();
        self.fields.entry((ci, field.to_string())).or_insert_with(|| FieldStats {
            channel: channel.to_string(),
            field: field.to_string(),
            compared: 0,
            differing: 0,
            differing_steps: 0,
            max_magnitude: 0.0,
            max_relative: 0.0,
            max_at: None,
            last_step: None,
        })
    }

    fn differ(&mut self, ci: usize, d: Difference) {
        self.step_differs = true;
        self.differing_values += 1;
        let s = self.stats(ci, &d.field);
        s.differing += 1;
        if s.last_step != Some(d.step) {
            s.differing_steps += 1;
            s.last_step = Some(d.step);
        }
        // NaN (0 vs -0, two NaNs) never becomes the maximum.
        if d.relative > s.max_relative {
            s.max_relative = d.relative;
        }
        if s.max_at.is_none() || d.magnitude > s.max_magnitude {
            s.max_magnitude = d.magnitude;
            s.max_at = Some(d.clone());
        }
        let earlier = match &self.first {
            None => true,
            Some(f) => d.step < f.step,
        };
        if earlier {
            self.first = Some(d);
        }
    }

    /// The report. `equal` is false when a value differs, or (with
    /// [`CompareOptions::require_same_steps`]) when a step or message is on one side only, or
    /// when no step was compared, or when steps were left out because a log is damaged
    /// ([`Comparator::not_compared`]).
    pub fn finish(self) -> CompareReport {
        let one_sided =
            !self.only_a.is_empty() || !self.only_b.is_empty() || self.missing_messages > 0;
        // No common step says more than "steps on one side only" (which it implies).
        let verdict = if self.differing_values > 0 {
            Verdict::Different
        } else if self.common_steps == 0 && self.not_compared.is_empty() {
            // (With steps left out for damage, it is incomplete, not a comparison of disjoint
            // logs.)
            Verdict::NothingCompared
        } else if self.options.require_same_steps && one_sided {
            Verdict::Different
        } else if !self.not_compared.is_empty() {
            Verdict::Incomplete
        } else {
            Verdict::Identical
        };
        let equal = verdict == Verdict::Identical;
        CompareReport {
            label_a: self.options.label_a,
            label_b: self.options.label_b,
            tolerance: self.options.tolerance,
            channels: self.channels.iter().map(|c| c.topic().to_string()).collect(),
            equal,
            verdict,
            common_steps: self.common_steps,
            differing_steps: self.differing_steps,
            differing_values: self.differing_values,
            first: self.first,
            fields: self.fields.into_values().collect(),
            steps_only_in_a: self.only_a,
            steps_only_in_b: self.only_b,
            not_compared: self.not_compared,
            notes: self.notes,
        }
    }
}

/// Sorts and merges overlapping or adjacent ranges.
fn merge_ranges(mut ranges: StepRanges) -> StepRanges {
    ranges.sort_unstable();
    let mut out: StepRanges = Vec::with_capacity(ranges.len());
    for [a, b] in ranges {
        match out.last_mut() {
            Some(r) if a <= r[1].saturating_add(1) => r[1] = r[1].max(b),
            _ => out.push([a, b]),
        }
    }
    out
}

/// `log A` for a label of a pair of logs, `the log` for the single log of a replay.
fn log_name(label: &str) -> String {
    if label == "log" { "the log".to_string() } else { format!("log {label}") }
}

/// `0..=4, 7, 9..=12`.
fn show_ranges(ranges: &[[u64; 2]]) -> String {
    ranges
        .iter()
        .map(|r| if r[0] == r[1] { r[0].to_string() } else { format!("{}..={}", r[0], r[1]) })
        .collect::<Vec<_>>()
        .join(", ")
}

fn push_range(ranges: &mut StepRanges, step: u64) {
    match ranges.last_mut() {
        Some(r) if r[1].checked_add(1) == Some(step) => r[1] = step,
        Some(r) if r[1] == step => {}
        _ => ranges.push([step, step]),
    }
}

const XYZ: [&str; 3] = ["x", "y", "z"];
const XYZW: [&str; 4] = ["x", "y", "z", "w"];
const LOCATIONS: [&str; 4] = ["centre", "face_x", "face_y", "face_z"];

/// Where a value lives, for a [`Difference`].
#[derive(Default, Clone)]
struct At {
    component: Option<&'static str>,
    particle_id: Option<u32>,
    particle_index: Option<u32>,
    cell: Option<CellRef>,
}

/// The comparison of one message pair.
struct FieldCx<'c> {
    cmp: &'c mut Comparator,
    ci: usize,
    step: u64,
}

fn magnitude(a: f64, b: f64) -> (f64, f64) {
    if a.is_nan() != b.is_nan() {
        return (f64::INFINITY, f64::INFINITY);
    }
    if a.is_nan() {
        // Two NaNs with different bits.
        return (0.0, f64::NAN);
    }
    if a == b {
        // 0 vs -0 (or equal infinities): no numeric difference.
        return (0.0, if a == 0.0 { f64::NAN } else { 0.0 });
    }
    let d = (a - b).abs();
    (d, d / a.abs().max(b.abs()))
}

impl FieldCx<'_> {
    fn diff(&mut self, field: &str, at: At, a: Value, b: Value, mag: (f64, f64)) {
        let d = Difference {
            step: self.step,
            channel: self.cmp.channels[self.ci].topic().to_string(),
            field: field.to_string(),
            component: at.component.map(str::to_string),
            particle_id: at.particle_id,
            particle_index: at.particle_index,
            cell: at.cell,
            a,
            b,
            magnitude: mag.0,
            relative: mag.1,
        };
        self.cmp.differ(self.ci, d);
    }

    fn count(&mut self, field: &str, n: u64) {
        self.cmp.stats(self.ci, field).compared += n;
    }

    /// One scalar.
    fn num(&mut self, field: &str, at: At, a: f64, b: f64) {
        self.count(field, 1);
        if !self.cmp.options.tolerance.equal(a, b) {
            self.diff(field, at, Value::Number(a), Value::Number(b), magnitude(a, b));
        }
    }

    /// A non-numeric field (exact).
    fn text(&mut self, field: &str, a: String, b: String) {
        self.count(field, 1);
        if a != b {
            self.diff(
                field,
                At::default(),
                Value::Text(a),
                Value::Text(b),
                (f64::INFINITY, f64::INFINITY),
            );
        }
    }

    /// A structural mismatch (lengths, dims): named, infinite magnitude.
    fn structure(&mut self, field: &str, a: String, b: String) {
        self.count(field, 1);
        self.diff(
            field,
            At::default(),
            Value::Text(a),
            Value::Text(b),
            (f64::INFINITY, f64::INFINITY),
        );
    }

    fn step_control(&mut self, a: &StepControl, b: &StepControl) {
        self.num("t_s", At::default(), a.t_s, b.t_s);
        self.num("dt_s", At::default(), a.dt_s, b.dt_s);
        self.num("n_sub", At::default(), f64::from(a.n_sub), f64::from(b.n_sub));
    }

    fn fluid_diag(&mut self, a: &FluidDiagnostics, b: &FluidDiagnostics) {
        self.num("cfl", At::default(), a.cfl, b.cfl);
        self.num("max_div_1_s", At::default(), a.max_div_1_s, b.max_div_1_s);
        self.num(
            "poisson_iters",
            At::default(),
            f64::from(a.poisson_iters),
            f64::from(b.poisson_iters),
        );
        self.num("poisson_residual", At::default(), a.poisson_residual, b.poisson_residual);
        self.num("ke_j", At::default(), a.ke_j, b.ke_j);
    }

    fn dem_diag(&mut self, a: &DemDiagnostics, b: &DemDiagnostics) {
        self.num("contact_count", At::default(), a.contact_count as f64, b.contact_count as f64);
        self.num("max_overlap_ratio", At::default(), a.max_overlap_ratio, b.max_overlap_ratio);
        self.num("n_sub", At::default(), f64::from(a.n_sub), f64::from(b.n_sub));
    }

    fn fault(&mut self, a: &Fault, b: &Fault) {
        self.text("side", a.side.to_string(), b.side.to_string());
        self.text("kind", format!("{:?}", a.kind), format!("{:?}", b.kind));
        self.text("detail", a.detail.clone(), b.detail.clone());
        self.text("particle", format!("{:?}", a.particle), format!("{:?}", b.particle));
        self.text("cell", format!("{:?}", a.cell), format!("{:?}", b.cell));
        self.text("field", format!("{:?}", a.field), format!("{:?}", b.field));
        match (a.value, b.value) {
            (Some(x), Some(y)) => self.num("value", At::default(), x, y),
            (x, y) => self.text("value", format!("{x:?}"), format!("{y:?}")),
        }
    }

    /// Per-particle arrays matched by id. `arrays` are (field, width, A values, B values).
    fn per_particle(
        &mut self,
        ids_a: &[u32],
        ids_b: &[u32],
        arrays: &[(&str, usize, &[f64], &[f64])],
    ) {
        for &(field, width, va, vb) in arrays {
            if va.len() != width * ids_a.len() || vb.len() != width * ids_b.len() {
                self.structure(
                    field,
                    format!("{} values for {} particles", va.len(), ids_a.len()),
                    format!("{} values for {} particles", vb.len(), ids_b.len()),
                );
                return;
            }
        }
        // Same ids in the same order is the common case: no lookup needed.
        let same_order = ids_a == ids_b;
        let index_b: BTreeMap<u32, usize> = if same_order {
            BTreeMap::new()
        } else {
            ids_b.iter().enumerate().map(|(i, &id)| (id, i)).collect()
        };
        let set_a: BTreeSet<u32> =
            if same_order { BTreeSet::new() } else { ids_a.iter().copied().collect() };
        for (ia, &id) in ids_a.iter().enumerate() {
            let ib = if same_order { Some(ia) } else { index_b.get(&id).copied() };
            let Some(ib) = ib else {
                let at =
                    At { particle_id: Some(id), particle_index: Some(ia as u32), ..At::default() };
                self.count("ids", 1);
                self.diff(
                    "ids",
                    at,
                    Value::Text("present".into()),
                    Value::Missing,
                    (f64::INFINITY, f64::INFINITY),
                );
                continue;
            };
            for &(field, width, va, vb) in arrays {
                let names: &[&'static str] = if width == 4 { &XYZW } else { &XYZ };
                for c in 0..width {
                    let at = At {
                        component: Some(names[c]),
                        particle_id: Some(id),
                        particle_index: Some(ia as u32),
                        cell: None,
                    };
                    self.num(field, at, va[width * ia + c], vb[width * ib + c]);
                }
            }
        }
        if !same_order {
            for (ib, &id) in ids_b.iter().enumerate() {
                if !set_a.contains(&id) {
                    let at = At {
                        particle_id: Some(id),
                        particle_index: Some(ib as u32),
                        ..At::default()
                    };
                    self.count("ids", 1);
                    self.diff(
                        "ids",
                        at,
                        Value::Missing,
                        Value::Text("present".into()),
                        (f64::INFINITY, f64::INFINITY),
                    );
                }
            }
        }
    }

    fn kinematics(&mut self, a: &ParticleKinematics, b: &ParticleKinematics) {
        self.per_particle(
            &a.ids,
            &b.ids,
            &[
                ("positions_m", 3, &a.positions_m, &b.positions_m),
                ("velocities_m_s", 3, &a.velocities_m_s, &b.velocities_m_s),
                (
                    "angular_velocities_rad_s",
                    3,
                    &a.angular_velocities_rad_s,
                    &b.angular_velocities_rad_s,
                ),
                ("orientations", 4, &a.orientations, &b.orientations),
            ],
        );
    }

    fn loads(&mut self, a: &HydroLoads, b: &HydroLoads) {
        self.per_particle(
            &a.ids,
            &b.ids,
            &[
                ("force_n", 3, &a.force_n, &b.force_n),
                ("torque_n_m", 3, &a.torque_n_m, &b.torque_n_m),
            ],
        );
    }

    fn occupancy(
        &mut self,
        a: &Occupancy,
        b: &Occupancy,
        ids_a: Option<&[u32]>,
        ids_b: Option<&[u32]>,
    ) {
        let pairs = [
            (&a.centre, &b.centre),
            (&a.face_x, &b.face_x),
            (&a.face_y, &b.face_y),
            (&a.face_z, &b.face_z),
        ];
        for (loc, (sa, sb)) in LOCATIONS.into_iter().zip(pairs) {
            self.sparse(loc, sa, sb, ids_a, ids_b);
        }
    }

    /// One staggered location: entries matched by (particle id, cell); an entry on one side
    /// only is a difference of its whole fraction.
    fn sparse(
        &mut self,
        loc: &'static str,
        a: &SparseFractions,
        b: &SparseFractions,
        ids_a: Option<&[u32]>,
        ids_b: Option<&[u32]>,
    ) {
        let field = match loc {
            "centre" => "centre.fraction",
            "face_x" => "face_x.fraction",
            "face_y" => "face_y.fraction",
            _ => "face_z.fraction",
        };
        if a.dims != b.dims {
            self.structure(
                &format!("{loc}.dims"),
                format!("{:?}", a.dims),
                format!("{:?}", b.dims),
            );
            return;
        }
        for (s, side) in [(a, "A"), (b, "B")] {
            if s.particle.len() != s.fraction.len() || s.cell.len() != s.fraction.len() {
                self.structure(
                    field,
                    format!(
                        "side {side}: {} particles, {} cells, {} fractions",
                        s.particle.len(),
                        s.cell.len(),
                        s.fraction.len()
                    ),
                    "equal lengths".to_string(),
                );
                return;
            }
        }
        // Key by particle id where the kinematics give one (so a reordering of particles is
        // not a difference), else by particle index.
        let key = |s: &SparseFractions, ids: Option<&[u32]>, i: usize| -> (u32, u32) {
            let p = s.particle[i];
            let id = ids.and_then(|ids| ids.get(p as usize).copied()).unwrap_or(p);
            (id, s.cell[i])
        };
        let mut ord_a: Vec<usize> = (0..a.len()).collect();
        let mut ord_b: Vec<usize> = (0..b.len()).collect();
        ord_a.sort_by_key(|&i| key(a, ids_a, i));
        ord_b.sort_by_key(|&i| key(b, ids_b, i));
        let dims = a.dims;
        let cell_ref = |index: u32| {
            let (nx, ny) = (dims[0].max(1), dims[1].max(1));
            CellRef {
                location: loc.to_string(),
                index,
                ijk: [index % nx, (index / nx) % ny, index / (nx * ny)],
            }
        };
        let with_ids = ids_a.is_some() && ids_b.is_some();
        let at = |s: &SparseFractions, ids: Option<&[u32]>, i: usize| {
            let (id, cell) = key(s, ids, i);
            At {
                component: None,
                particle_id: if with_ids { Some(id) } else { None },
                particle_index: Some(s.particle[i]),
                cell: Some(cell_ref(cell)),
            }
        };
        let (mut i, mut j) = (0, 0);
        while i < ord_a.len() || j < ord_b.len() {
            let ka = ord_a.get(i).map(|&x| key(a, ids_a, x));
            let kb = ord_b.get(j).map(|&x| key(b, ids_b, x));
            match (ka, kb) {
                (Some(x), Some(y)) if x == y => {
                    let (ia, ib) = (ord_a[i], ord_b[j]);
                    self.num(field, at(a, ids_a, ia), a.fraction[ia], b.fraction[ib]);
                    i += 1;
                    j += 1;
                }
                (Some(x), y) if y.is_none_or(|y| x < y) => {
                    let ia = ord_a[i];
                    let v = a.fraction[ia];
                    self.count(field, 1);
                    if !self.cmp.options.tolerance.equal(v, 0.0) {
                        self.diff(
                            field,
                            at(a, ids_a, ia),
                            Value::Number(v),
                            Value::Missing,
                            (v.abs(), 1.0),
                        );
                    }
                    i += 1;
                }
                _ => {
                    let ib = ord_b[j];
                    let v = b.fraction[ib];
                    self.count(field, 1);
                    if !self.cmp.options.tolerance.equal(v, 0.0) {
                        self.diff(
                            field,
                            at(b, ids_b, ib),
                            Value::Missing,
                            Value::Number(v),
                            (v.abs(), 1.0),
                        );
                    }
                    j += 1;
                }
            }
        }
    }
}

impl CompareReport {
    /// The JSON form (`--json`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a CompareReport always serialises")
    }

    /// The human-readable form: the verdict and the first difference first.
    pub fn to_text(&self) -> String {
        let (la, lb) = (self.label_a.as_str(), self.label_b.as_str());
        let mut o = String::new();
        let tol = if self.tolerance.is_exact() {
            "bit-exact".to_string()
        } else {
            format!("abs {:e}, rel {:e}", self.tolerance.abs, self.tolerance.rel)
        };
        if self.verdict == Verdict::NothingCompared {
            let _ = writeln!(
                o,
                "NOTHING COMPARED ({tol}): no step is in both logs, so nothing could be \
                 compared (exit status 1)"
            );
        } else if self.verdict == Verdict::Incomplete {
            let _ = writeln!(
                o,
                "INCOMPLETE ({tol}): {} common steps compared, {} differ; {} differing values; \
                 but steps of a damaged log could not be compared (exit status 1)",
                self.common_steps, self.differing_steps, self.differing_values
            );
        } else {
            let verdict = if self.equal { "IDENTICAL" } else { "DIFFERENT" };
            let _ = writeln!(
                o,
                "{verdict} ({tol}): {} common steps, {} differ; {} differing values",
                self.common_steps, self.differing_steps, self.differing_values
            );
        }
        for n in &self.not_compared {
            if n.steps.is_empty() {
                let _ = writeln!(
                    o,
                    "not compared: messages of {} that belong to no step seen, lost where it \
                     is damaged: {}",
                    log_name(&n.log),
                    n.reason
                );
            } else {
                let _ = writeln!(
                    o,
                    "not compared: {} {} of {}, lost or incomplete where it is damaged: {}",
                    if n.steps.len() == 1 && n.steps[0][0] == n.steps[0][1] {
                        "step"
                    } else {
                        "steps"
                    },
                    show_ranges(&n.steps),
                    log_name(&n.log),
                    n.reason
                );
            }
        }
        if let Some(d) = &self.first {
            let _ = writeln!(o, "first difference: {}", d.describe(la, lb));
        }
        for (label, ranges) in [(la, &self.steps_only_in_a), (lb, &self.steps_only_in_b)] {
            if !ranges.is_empty() {
                let _ = writeln!(o, "steps only in {label}: {}", show_ranges(ranges));
            }
        }
        if !self.fields.is_empty() {
            let _ = writeln!(
                o,
                "fields (channel, field, values compared, differing values / steps, max |{la}-{lb}|, max relative)"
            );
            for f in &self.fields {
                let _ = writeln!(
                    o,
                    "    {:<20} {:<26} {:>10} {:>8} / {:<6} {:<12.4e} {:.4e}",
                    f.channel,
                    f.field,
                    f.compared,
                    f.differing,
                    f.differing_steps,
                    f.max_magnitude,
                    f.max_relative
                );
            }
        }
        let _ = writeln!(o, "channels compared: {}", self.channels.join(", "));
        for n in &self.notes {
            let _ = writeln!(o, "note: {n}");
        }
        o
    }
}

impl fmt::Display for CompareReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_text())
    }
}

// ---------------------------------------------------------------------------------------------
// Two logs.

/// The messages of one coupling step of a log.
struct StepBatch {
    step: u64,
    messages: Vec<Message>,
    /// Read next to a damaged stretch: some of its messages may be lost.
    damaged: bool,
}

/// A damaged stretch of a log and the steps around it.
struct DamageWindow {
    damage: Damage,
    /// The highest step of a message read before it.
    max_step_before: Option<u64>,
    /// The step of the first message read after it.
    first_step_after: Option<u64>,
}

/// What a log says besides its messages.
#[derive(Default)]
struct LogFacts {
    scene: Option<String>,
    metadata: BTreeMap<String, String>,
    cosim_topics: BTreeSet<String>,
    other_topics: BTreeSet<String>,
    steps_out_of_order: u64,
    damage: Vec<DamageWindow>,
    outcome: Option<ReadOutcome>,
}

/// Reads one log on this thread and sends its messages, grouped by consecutive step, to `tx`.
fn read_batches(
    path: &Path,
    tx: &crossbeam_channel::Sender<StepBatch>,
) -> Result<LogFacts, CouplerError> {
    let mut facts = LogFacts::default();
    let mut pending: std::collections::BTreeMap<u64, StepBatch> = std::collections::BTreeMap::new();
    let mut last_sent: Option<u64> = None;
    let mut max_seen: Option<u64> = None;
    // Damage windows still waiting for their first message, and the last step whose batch
    // may lack messages lost to damage (the first step after it and the next).
    let mut awaiting: Vec<usize> = Vec::new();
    let mut damaged_until: Option<u64> = None;
    let shown = path.display().to_string();
    let stopped =
        || CouplerError::InvalidInput { what: "comparison".into(), detail: "stopped".into() };
    let outcome = read_log(path, |event| {
        match event {
            LogEvent::Damaged(d) => {
                if !d.in_summary {
                    for b in pending.values_mut() {
                        b.damaged = true;
                    }
                    awaiting.push(facts.damage.len());
                }
                facts.damage.push(DamageWindow {
                    damage: d.clone(),
                    max_step_before: max_seen,
                    first_step_after: None,
                });
            }
            LogEvent::Metadata { name, entries } if name == METADATA_NAME => {
                crate::record::check_log_schema(path, entries)?;
                facts.metadata.extend(entries.iter().map(|(k, v)| (k.clone(), v.clone())));
            }
            LogEvent::Attachment(a) if a.name == SCENE_ATTACHMENT => {
                facts.scene = Some(String::from_utf8_lossy(&a.data).into_owned());
            }
            LogEvent::Channel(c) => {
                if Channel::from_topic(&c.topic).is_some() {
                    facts.cosim_topics.insert(c.topic.clone());
                } else {
                    facts.other_topics.insert(c.topic.clone());
                }
            }
            LogEvent::Message { channel, sequence, data, .. } => {
                let Some(c) = Channel::from_topic(&channel.topic) else { return Ok(()) };
                if !COMPARED_CHANNELS.contains(&c) {
                    return Ok(());
                }
                let message =
                    Message::decode_json(c, data).map_err(|e| CouplerError::InvalidInput {
                        what: format!("log {shown}"),
                        detail: format!("message sequence {sequence} on {}: {e}", channel.topic),
                    })?;
                let Some(step) = message.step() else { return Ok(()) };
                max_seen = Some(max_seen.map_or(step, |m| m.max(step)));
                if !awaiting.is_empty() {
                    for i in awaiting.drain(..) {
                        facts.damage[i].first_step_after = Some(step);
                    }
                    let until = step.saturating_add(1);
                    damaged_until = Some(damaged_until.map_or(until, |u| u.max(until)));
                }
                // The messages of step n come interleaved with the end state of step n (the
                // kinematics and occupancy carry step n+1), so a batch is complete once a
                // message two steps later arrives.
                if last_sent.is_some_and(|s| step <= s) {
                    facts.steps_out_of_order += 1;
                    let b = StepBatch { step, messages: vec![message], damaged: false };
                    tx.send(b).map_err(|_| stopped())?;
                    return Ok(());
                }
                let damaged = damaged_until.is_some_and(|u| step <= u);
                pending
                    .entry(step)
                    .or_insert_with(|| StepBatch { step, messages: Vec::new(), damaged })
                    .messages
                    .push(message);
                while let Some(entry) = pending.first_entry() {
                    if *entry.key() + 2 > step {
                        break;
                    }
                    let b = entry.remove();
                    last_sent = Some(b.step);
                    tx.send(b).map_err(|_| stopped())?;
                }
            }
            _ => {}
        }
        Ok(())
    })?;
    for (_, b) in std::mem::take(&mut pending) {
        tx.send(b).map_err(|_| stopped())?;
    }
    facts.outcome = Some(outcome);
    Ok(facts)
}

/// Refuses a file that is not a cosim log ([`crate::record::reader::check_cosim_log`]).
fn check_cosim_log(path: &Path, facts: &LogFacts) -> Result<(), CouplerError> {
    let outcome = facts.outcome.as_ref();
    crate::record::reader::check_cosim_log(
        path,
        &crate::record::reader::LogKind {
            file_bytes: outcome.map_or(0, |o| o.file_bytes),
            cosim_topics: facts.cosim_topics.len(),
            other_topics: facts.other_topics.iter().map(String::as_str).collect(),
            cut: outcome.is_some_and(|o| o.truncation.is_some() || o.data_damaged()),
            has_run_metadata: facts.metadata.contains_key("schema_version"),
        },
    )
}

/// Compares the logs at `a` and `b` step by step. Errors (exit status 2 in the CLI): a file is
/// missing, not MCAP, has no cosim channel, or holds a message that does not decode.
pub fn compare_logs(
    a: &Path,
    b: &Path,
    options: CompareOptions,
) -> Result<CompareReport, CouplerError> {
    let mut cmp = Comparator::new(options)?;
    let (label_a, label_b) = (cmp.options.label_a.clone(), cmp.options.label_b.clone());
    // Steps next to damage that lack messages on one side, per damaged log.
    let mut partial_a: StepRanges = Vec::new();
    let mut partial_b: StepRanges = Vec::new();
    let (facts_a, facts_b) =
        std::thread::scope(|scope| -> Result<(LogFacts, LogFacts), CouplerError> {
            let (tx_a, rx_a) = crossbeam_channel::bounded::<StepBatch>(4);
            let (tx_b, rx_b) = crossbeam_channel::bounded::<StepBatch>(4);
            let ha = scope.spawn(move || read_batches(a, &tx_a));
            let hb = scope.spawn(move || read_batches(b, &tx_b));
            let (mut xa, mut xb) = (rx_a.recv().ok(), rx_b.recv().ok());
            loop {
                match (xa.take(), xb.take()) {
                    (None, None) => break,
                    (Some(p), Some(q)) if p.step == q.step => {
                        // A step next to a damaged stretch is compared only if no message of
                        // it is missing on either side.
                        if (p.damaged || q.damaged) && !cmp.same_messages(&p.messages, &q.messages)
                        {
                            if p.damaged {
                                push_range(&mut partial_a, p.step);
                            }
                            if q.damaged {
                                push_range(&mut partial_b, q.step);
                            }
                        } else {
                            cmp.compare_step(p.step, &p.messages, &q.messages);
                        }
                        xa = rx_a.recv().ok();
                        xb = rx_b.recv().ok();
                    }
                    (Some(p), q) if q.as_ref().is_none_or(|q| p.step < q.step) => {
                        cmp.only_in_a(p.step);
                        xa = rx_a.recv().ok();
                        xb = q;
                    }
                    (p, q) => {
                        // Here B has the lower step (A is done or ahead).
                        if let Some(q) = q {
                            cmp.only_in_b(q.step);
                        }
                        xa = p;
                        xb = rx_b.recv().ok();
                    }
                }
            }
            drop((rx_a, rx_b));
            let join = |h: std::thread::ScopedJoinHandle<'_, Result<LogFacts, CouplerError>>,
                        p: &Path| {
                h.join().unwrap_or_else(|_| {
                    Err(CouplerError::LogRead {
                        path: p.display().to_string(),
                        offset: 0,
                        detail: "the reader thread panicked".into(),
                    })
                })
            };
            let fa = join(ha, a)?;
            let fb = join(hb, b)?;
            Ok((fa, fb))
        })?;
    check_cosim_log(a, &facts_a)?;
    check_cosim_log(b, &facts_b)?;
    account_damage(&mut cmp, &label_a, &facts_a, &partial_a, false);
    account_damage(&mut cmp, &label_b, &facts_b, &partial_b, true);
    note_facts(&mut cmp, &label_a, &label_b, &facts_a, &facts_b);
    Ok(cmp.finish())
}

/// Puts what damage cost a log (`is_b`: side B) on the report: the steps next to a damaged
/// stretch that lack messages (`partial`), the steps it lost (found in the other log only),
/// and, when the damage lost messages that no step accounts for, the log itself.
fn account_damage(
    cmp: &mut Comparator,
    label: &str,
    facts: &LogFacts,
    partial: &[[u64; 2]],
    is_b: bool,
) {
    let windows: Vec<&DamageWindow> =
        facts.damage.iter().filter(|w| !w.damage.in_summary).collect();
    if windows.is_empty() {
        return;
    }
    let reason = windows.iter().map(|w| w.damage.describe()).collect::<Vec<_>>().join("; ");
    let mut placed = false;
    if !partial.is_empty() {
        cmp.not_compared(label, partial, &reason);
        placed = true;
    }
    for w in &windows {
        let moved = cmp.lost_to_damage(is_b, w.max_step_before, w.first_step_after, label, &reason);
        placed |= !moved.is_empty();
        // The steps between the last one before the damage and the first one after it are
        // lost, whether or not the other log has them.
        let lo = w.max_step_before.map_or(Some(0), |s| s.checked_add(1));
        if let (Some(lo), Some(hi)) = (lo, w.first_step_after.and_then(|s| s.checked_sub(1)))
            && lo <= hi
        {
            cmp.not_compared(label, &[[lo, hi]], &reason);
            placed = true;
        }
    }
    if !placed && facts.outcome.as_ref().is_none_or(ReadOutcome::messages_lost) {
        cmp.not_compared(label, &[], &reason);
    }
}

fn note_facts(cmp: &mut Comparator, la: &str, lb: &str, fa: &LogFacts, fb: &LogFacts) {
    for (label, f) in [(la, fa), (lb, fb)] {
        if let Some(t) = f.outcome.as_ref().and_then(|o| o.truncation.as_ref()) {
            cmp.note(format!(
                "log {label} is truncated (read up to byte {}: {}); its steps up to the cut are compared",
                t.valid_bytes, t.detail
            ));
        }
        for w in &f.damage {
            cmp.note(format!(
                "log {label} is damaged: {}{}",
                w.damage.describe(),
                if w.damage.in_summary { " (every message was read)" } else { "" }
            ));
        }
        if f.steps_out_of_order > 0 {
            cmp.note(format!(
                "log {label}: steps go backwards {} times; such steps are compared as they come",
                f.steps_out_of_order
            ));
        }
    }
    match (&fa.scene, &fb.scene) {
        (Some(x), Some(y)) if x != y => {
            let line = x
                .lines()
                .zip(y.lines())
                .position(|(p, q)| p != q)
                .map_or_else(|| x.lines().count().min(y.lines().count()) + 1, |i| i + 1);
            let get = |s: &str| s.lines().nth(line - 1).unwrap_or("(end of file)").to_string();
            cmp.note(format!(
                "the scenes differ (first at line {line}: {la} `{}`, {lb} `{}`)",
                get(x),
                get(y)
            ));
        }
        (Some(_), None) => cmp.note(format!("only {la} has a scene attached")),
        (None, Some(_)) => cmp.note(format!("only {lb} has a scene attached")),
        _ => {}
    }
    let keys: BTreeSet<&String> = fa.metadata.keys().chain(fb.metadata.keys()).collect();
    for k in keys {
        let (x, y) = (fa.metadata.get(k), fb.metadata.get(k));
        if x != y {
            let show = |v: Option<&String>| v.map_or("(absent)".to_string(), |v| v.clone());
            cmp.note(format!("metadata {k}: {la} {}, {lb} {}", show(x), show(y)));
        }
    }
    let compared: Vec<&str> = cmp.channels.iter().map(|c| c.topic()).collect();
    for t in fa.cosim_topics.symmetric_difference(&fb.cosim_topics) {
        if compared.contains(&t.as_str()) {
            let side = if fa.cosim_topics.contains(t) { la } else { lb };
            cmp.note(format!("channel {t} is in log {side} only"));
        }
    }
}

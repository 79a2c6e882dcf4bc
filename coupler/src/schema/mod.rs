//! The message schema: the contract between the fluid side, the DEM side and the log.
//!
//! Every message that crosses between the sides is a serde type here, with a JSON Schema
//! generated from the type (schemars, draft-07, definitions inlined as Foxglove needs) and a
//! semver [`SCHEMA_VERSION`]. Each message travels on one [`Channel`], named by side and
//! content; the same channel names and schemas are used in the MCAP log and on the process
//! wire. Bulk arrays are base64 of little-endian bytes ([`F64Array`], [`U32Array`]).

pub mod arrays;
pub mod foxglove;
pub mod handshake;
pub mod messages;
pub mod pool;
pub mod real;
pub mod saved;
pub mod snapshot;
pub mod sparse;

use std::fmt;

use schemars::generate::SchemaSettings;
use schemars::{JsonSchema, Schema};
use serde::{Deserialize, Serialize};

pub use arrays::{Bytes, F64Array, U32Array, U64Array};
pub use messages::{
    DemDiagnostics, Fault, FaultKind, FluidDiagnostics, Hello, HydroLoads, Occupancy,
    ParticleKinematics, Side, SparseFractions, StepControl,
};

use crate::CouplerError;

/// Version of this schema (semver). A peer whose major version differs is refused; while the
/// major version is 0, the minor version must match too.
pub const SCHEMA_VERSION: &str = "0.2.0";

/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

/// What a channel carries, for recording policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelKind {
    /// Step control and handshakes: always recorded.
    Control,
    /// The exchange proper (kinematics, occupancy, loads): what replay needs.
    Exchange,
    /// Per-step diagnostics of a side.
    Diagnostics,
    /// Faults: always recorded.
    Fault,
    /// Foxglove visualisation (decimated).
    Viz,
}

/// A channel of the log and of the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Channel {
    /// `/coupling/hello`: [`Hello`] of each side (process mode).
    Hello,
    /// `/coupling/step`: [`StepControl`].
    Step,
    /// `/dem/kinematics`: [`ParticleKinematics`].
    Kinematics,
    /// `/dem/occupancy`: [`Occupancy`].
    Occupancy,
    /// `/dem/diagnostics`: [`DemDiagnostics`].
    DemDiagnostics,
    /// `/fluid/loads`: [`HydroLoads`].
    Loads,
    /// `/fluid/diagnostics`: [`FluidDiagnostics`].
    FluidDiagnostics,
    /// `/fault`: [`Fault`].
    Fault,
    /// `/viz/particles`: `foxglove.SceneUpdate`.
    VizParticles,
    /// `/viz/grid`: `foxglove.Grid`.
    VizGrid,
}

impl Channel {
    /// Every channel, in channel-id order of the log.
    pub const ALL: [Channel; 10] = [
        Channel::Hello,
        Channel::Step,
        Channel::Kinematics,
        Channel::Occupancy,
        Channel::DemDiagnostics,
        Channel::Loads,
        Channel::FluidDiagnostics,
        Channel::Fault,
        Channel::VizParticles,
        Channel::VizGrid,
    ];

    /// The topic name.
    pub const fn topic(self) -> &'static str {
        match self {
            Channel::Hello => "/coupling/hello",
            Channel::Step => "/coupling/step",
            Channel::Kinematics => "/dem/kinematics",
            Channel::Occupancy => "/dem/occupancy",
            Channel::DemDiagnostics => "/dem/diagnostics",
            Channel::Loads => "/fluid/loads",
            Channel::FluidDiagnostics => "/fluid/diagnostics",
            Channel::Fault => "/fault",
            Channel::VizParticles => "/viz/particles",
            Channel::VizGrid => "/viz/grid",
        }
    }

    /// The schema name (Foxglove's official names for the viz channels).
    pub const fn schema_name(self) -> &'static str {
        match self {
            Channel::Hello => "cosim.Hello",
            Channel::Step => "cosim.StepControl",
            Channel::Kinematics => "cosim.ParticleKinematics",
            Channel::Occupancy => "cosim.Occupancy",
            Channel::DemDiagnostics => "cosim.DemDiagnostics",
            Channel::Loads => "cosim.HydroLoads",
            Channel::FluidDiagnostics => "cosim.FluidDiagnostics",
            Channel::Fault => "cosim.Fault",
            Channel::VizParticles => "foxglove.SceneUpdate",
            Channel::VizGrid => "foxglove.Grid",
        }
    }

    /// What the channel carries.
    pub const fn kind(self) -> ChannelKind {
        match self {
            Channel::Hello | Channel::Step => ChannelKind::Control,
            Channel::Kinematics | Channel::Occupancy | Channel::Loads => ChannelKind::Exchange,
            Channel::DemDiagnostics | Channel::FluidDiagnostics => ChannelKind::Diagnostics,
            Channel::Fault => ChannelKind::Fault,
            Channel::VizParticles | Channel::VizGrid => ChannelKind::Viz,
        }
    }

    /// The side that publishes on this channel.
    pub const fn side(self) -> Side {
        match self {
            Channel::Kinematics | Channel::Occupancy | Channel::DemDiagnostics => Side::Dem,
            Channel::Loads | Channel::FluidDiagnostics => Side::Fluid,
            _ => Side::Coupler,
        }
    }

    /// The channel of a topic name.
    pub fn from_topic(topic: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.topic() == topic)
    }

    /// The JSON Schema of the channel's message type (draft-07, subschemas inlined, with the
    /// schema name as `title` and the schema version in `$comment`).
    pub fn json_schema(self) -> Schema {
        let mut s = match self {
            Channel::Hello => root_schema::<Hello>(),
            Channel::Step => root_schema::<StepControl>(),
            Channel::Kinematics => root_schema::<ParticleKinematics>(),
            Channel::Occupancy => root_schema::<Occupancy>(),
            Channel::DemDiagnostics => root_schema::<DemDiagnostics>(),
            Channel::Loads => root_schema::<HydroLoads>(),
            Channel::FluidDiagnostics => root_schema::<FluidDiagnostics>(),
            Channel::Fault => root_schema::<Fault>(),
            Channel::VizParticles => root_schema::<foxglove::SceneUpdate>(),
            Channel::VizGrid => root_schema::<foxglove::Grid>(),
        };
        s.ensure_object().values_mut().for_each(describe_arrays);
        s.insert("title".into(), self.schema_name().into());
        s.insert("$comment".into(), format!("cosim schema {SCHEMA_VERSION}").into());
        s
    }

    /// The JSON Schema as bytes, for the MCAP schema record.
    pub fn json_schema_bytes(self) -> Vec<u8> {
        serde_json::to_vec(&self.json_schema()).expect("a schemars Schema is always valid JSON")
    }
}

impl fmt::Display for Channel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.topic())
    }
}

/// The JSON Schema of every channel, by schema name (for `PROTOCOL.md` and `cosim schema`),
/// with the schema version: `{"schema_version": "0.2.0", "schemas": {"cosim.StepControl": …}}`.
pub fn all_json_schemas() -> serde_json::Value {
    let schemas: serde_json::Map<String, serde_json::Value> = Channel::ALL
        .iter()
        .map(|c| (c.schema_name().to_string(), c.json_schema().to_value()))
        .collect();
    serde_json::json!({ "schema_version": SCHEMA_VERSION, "schemas": schemas })
}

/// A field's doc comment replaces the description of its array type; put the wire format
/// back into every array field's description ("… — base64 of little-endian f64 values").
fn describe_arrays(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(map) => {
            if let Some(t) = map.get("x-element-type").and_then(|t| t.as_str()).map(str::to_owned) {
                let wire = format!("base64 of little-endian {t} values");
                let d = map.get("description").and_then(|d| d.as_str()).unwrap_or_default();
                if !d.contains("little-endian") {
                    let text = if d.is_empty() { wire } else { format!("{d} — {wire}") };
                    map.insert("description".into(), text.into());
                }
            }
            map.values_mut().for_each(describe_arrays);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(describe_arrays),
        _ => {}
    }
}

fn root_schema<T: JsonSchema>() -> Schema {
    SchemaSettings::draft07()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>()
}

/// Any message of the schema, tagged by its channel.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// See [`Hello`].
    Hello(Hello),
    /// See [`StepControl`].
    Step(StepControl),
    /// See [`ParticleKinematics`].
    Kinematics(ParticleKinematics),
    /// See [`Occupancy`].
    Occupancy(Occupancy),
    /// See [`DemDiagnostics`].
    DemDiagnostics(DemDiagnostics),
    /// See [`HydroLoads`].
    Loads(HydroLoads),
    /// See [`FluidDiagnostics`].
    FluidDiagnostics(FluidDiagnostics),
    /// See [`Fault`].
    Fault(Fault),
    /// `foxglove.SceneUpdate` of the particles.
    VizParticles(foxglove::SceneUpdate),
    /// `foxglove.Grid` slice of a field.
    VizGrid(foxglove::Grid),
}

macro_rules! message_from {
    ($($variant:ident($t:ty)),*) => {
        $(impl From<$t> for Message {
            fn from(m: $t) -> Self {
                Message::$variant(m)
            }
        })*
    };
}
message_from!(
    Hello(Hello),
    Step(StepControl),
    Kinematics(ParticleKinematics),
    Occupancy(Occupancy),
    DemDiagnostics(DemDiagnostics),
    Loads(HydroLoads),
    FluidDiagnostics(FluidDiagnostics),
    Fault(Fault),
    VizParticles(foxglove::SceneUpdate),
    VizGrid(foxglove::Grid)
);

impl Message {
    /// The channel this message travels on.
    pub fn channel(&self) -> Channel {
        match self {
            Message::Hello(_) => Channel::Hello,
            Message::Step(_) => Channel::Step,
            Message::Kinematics(_) => Channel::Kinematics,
            Message::Occupancy(_) => Channel::Occupancy,
            Message::DemDiagnostics(_) => Channel::DemDiagnostics,
            Message::Loads(_) => Channel::Loads,
            Message::FluidDiagnostics(_) => Channel::FluidDiagnostics,
            Message::Fault(_) => Channel::Fault,
            Message::VizParticles(_) => Channel::VizParticles,
            Message::VizGrid(_) => Channel::VizGrid,
        }
    }

    /// The coupling step the message belongs to, when it carries one.
    pub fn step(&self) -> Option<u64> {
        match self {
            Message::Step(m) => Some(m.step),
            Message::Kinematics(m) => Some(m.step),
            Message::Occupancy(m) => Some(m.step),
            Message::DemDiagnostics(m) => Some(m.step),
            Message::Loads(m) => Some(m.step),
            Message::FluidDiagnostics(m) => Some(m.step),
            Message::Fault(m) => Some(m.step),
            Message::Hello(_) | Message::VizParticles(_) | Message::VizGrid(_) => None,
        }
    }

    /// Appends the JSON encoding of the message to `out` (no allocation once `out` and the
    /// per-thread scratch have grown). The bytes are those of `serde_json::to_writer`; the
    /// base64 of the bulk arrays is spliced in ([`arrays::encode_json_spliced`]).
    pub fn encode_json(&self, out: &mut Vec<u8>) -> Result<(), CouplerError> {
        use arrays::encode_json_spliced as to_writer;
        let r = match self {
            Message::Hello(m) => to_writer(m, out),
            Message::Step(m) => to_writer(m, out),
            Message::Kinematics(m) => to_writer(m, out),
            Message::Occupancy(m) => to_writer(m, out),
            Message::DemDiagnostics(m) => to_writer(m, out),
            Message::Loads(m) => to_writer(m, out),
            Message::FluidDiagnostics(m) => to_writer(m, out),
            Message::Fault(m) => to_writer(m, out),
            Message::VizParticles(m) => to_writer(m, out),
            Message::VizGrid(m) => to_writer(m, out),
        };
        r.map_err(|e| CouplerError::Encode {
            message: self.channel().schema_name().to_string(),
            detail: e.to_string(),
        })
    }

    /// The JSON encoding as a new buffer.
    pub fn to_json(&self) -> Result<Vec<u8>, CouplerError> {
        let mut out = Vec::new();
        self.encode_json(&mut out)?;
        Ok(out)
    }

    /// Decodes a JSON message of `channel`. The error names the message type and the field
    /// (as a path such as `centre.fraction`) that failed.
    pub fn decode_json(channel: Channel, bytes: &[u8]) -> Result<Message, CouplerError> {
        Ok(match channel {
            Channel::Hello => Message::Hello(decode(channel, bytes)?),
            Channel::Step => Message::Step(decode(channel, bytes)?),
            Channel::Kinematics => Message::Kinematics(decode(channel, bytes)?),
            Channel::Occupancy => Message::Occupancy(decode(channel, bytes)?),
            Channel::DemDiagnostics => Message::DemDiagnostics(decode(channel, bytes)?),
            Channel::Loads => Message::Loads(decode(channel, bytes)?),
            Channel::FluidDiagnostics => Message::FluidDiagnostics(decode(channel, bytes)?),
            Channel::Fault => Message::Fault(decode(channel, bytes)?),
            Channel::VizParticles => Message::VizParticles(decode(channel, bytes)?),
            Channel::VizGrid => Message::VizGrid(decode(channel, bytes)?),
        })
    }
}

/// Decodes one message of type `T` on `channel`, naming the field that failed.
pub fn decode<T: for<'de> Deserialize<'de>>(
    channel: Channel,
    bytes: &[u8],
) -> Result<T, CouplerError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value: T =
        serde_path_to_error::deserialize(&mut de).map_err(|e| decode_error(channel, e))?;
    de.end().map_err(|e| CouplerError::Decode {
        message: channel.schema_name().to_string(),
        field: "(end)".to_string(),
        detail: format!("trailing bytes after the message: {e}"),
    })?;
    Ok(value)
}

fn decode_error(
    channel: Channel,
    e: serde_path_to_error::Error<serde_json::Error>,
) -> CouplerError {
    let path = e.path().to_string();
    CouplerError::Decode {
        message: channel.schema_name().to_string(),
        field: if path == "." { "(message)".to_string() } else { path },
        detail: e.into_inner().to_string(),
    }
}

/// Checks that a peer's schema version can talk to ours ([`SCHEMA_VERSION`]).
pub fn check_compatible(side: Side, theirs: &str) -> Result<(), CouplerError> {
    let parse = |v: &str| -> Option<(u64, u64)> {
        let mut it = v.trim().split('.');
        let major = it.next()?.parse().ok()?;
        let minor = it.next()?.parse().ok()?;
        let _patch: u64 = it.next()?.split(['-', '+']).next()?.parse().ok()?;
        Some((major, minor))
    };
    let mismatch = || CouplerError::SchemaVersion {
        side,
        theirs: theirs.to_string(),
        ours: SCHEMA_VERSION.to_string(),
    };
    let ours = parse(SCHEMA_VERSION).expect("SCHEMA_VERSION is semver");
    let (major, minor) = parse(theirs).ok_or_else(mismatch)?;
    let ok = major == ours.0 && (major > 0 || minor == ours.1);
    if ok { Ok(()) } else { Err(mismatch()) }
}

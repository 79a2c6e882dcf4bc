//! The process protocol's frames: one JSON object per line on a child's stdin and stdout.
//!
//! Every frame is a JSON object with a `"type"` field naming it, terminated by one `\n`
//! (JSON Lines; the JSON itself never contains a raw newline). The payloads are the schema
//! messages of [`crate::schema`] (bulk arrays as base64 of little-endian bytes, so a frame
//! carries every bit and thread and process runs are bitwise identical). The order of frames
//! in a run is in `coupler/PROTOCOL.md`; [`frame_schema`] is the JSON Schema of a frame.

use std::io::{BufRead, Read, Write};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::schema::handshake::{ExchangeReport, GridDescription, ParticleProperties};
use crate::schema::{
    DemDiagnostics, FluidDiagnostics, Hello, HydroLoads, Occupancy, ParticleKinematics, Side,
    StepControl,
};

/// Frames are refused above this many bytes (a corrupt stream must not exhaust memory).
pub const MAX_FRAME_BYTES: usize = 1 << 30;

/// One frame of the protocol. Requests go from the coupler to a side; replies come back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Frame {
    /// Coupler → side, first frame: who the side is to be, and the run it takes part in.
    Hello {
        /// Schema version the coupler speaks.
        schema_version: String,
        /// The role asked of the child.
        side: Side,
        /// The scene file text (TOML) of the run.
        scene_toml: String,
        /// The run's initial particles (the scene's explicit list, or the generated bed).
        particles: Vec<crate::scene::types::ParticleSpec>,
        /// Handover mode of eqs. 7–8: "overwrite" or "source".
        handover: String,
        /// The bulk-array encodings the coupler reads, in its order of preference; the side
        /// picks one in `welcome` (absent: `base64` only).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        bulk: Vec<Bulk>,
    },
    /// Side → coupler, reply to `hello`: the side's identity, and its handshake data (the
    /// fluid side sends `grid`, the DEM side sends `properties`).
    Welcome {
        /// Who answers, and its schema version.
        hello: Hello,
        /// The fluid grid (fluid side).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        grid: Option<GridDescription>,
        /// The static particle properties (DEM side).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        properties: Option<ParticleProperties>,
        /// The bulk-array encoding the side wants to receive, one of those `hello` offered
        /// (absent: `base64`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        bulk: Option<Bulk>,
        /// Whether the side answers `save_state` and `restore_state` (absent: false; the run
        /// then writes no checkpoints).
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        checkpoint: bool,
    },
    /// Either direction, binary encoding only: the next `bytes` bytes after this line are the
    /// blob of the frame on the line after them, whose bulk arrays are `"bin:OFFSET:LEN"`
    /// references into it.
    Blob {
        /// Length of the blob, bytes.
        bytes: u64,
    },
    /// Coupler → DEM: start on this grid; reply `dem_started`.
    StartDem {
        /// The fluid grid, for the occupancy.
        grid: GridDescription,
    },
    /// DEM → coupler: the initial particle state and occupancy.
    DemStarted {
        /// Kinematics at t = 0.
        kinematics: ParticleKinematics,
        /// Occupancy at t = 0.
        occupancy: Occupancy,
    },
    /// Coupler → fluid: set ρ̄⁰ and blend ũ⁰ from the initial particles; reply `exchanged`.
    StartFluid {
        /// From the DEM side's `welcome`.
        properties: ParticleProperties,
        /// From the DEM side's `dem_started`.
        kinematics: ParticleKinematics,
        /// From the DEM side's `dem_started`.
        occupancy: Occupancy,
    },
    /// Coupler → fluid: steps 1–2 of a coupling step; reply `fluid_advanced`.
    AdvanceFluid {
        /// The step.
        control: StepControl,
    },
    /// Fluid → coupler: loads of eqs. 5–6 and the diagnostics of the step.
    FluidAdvanced {
        /// Per-particle hydrodynamic force and torque.
        loads: HydroLoads,
        /// Fluid diagnostics.
        diagnostics: FluidDiagnostics,
    },
    /// Coupler → DEM: steps 3–4 of a coupling step; reply `dem_advanced`.
    AdvanceDem {
        /// The step (its `n_sub` sub-steps).
        control: StepControl,
        /// The loads to hold fixed over the sub-steps.
        loads: HydroLoads,
    },
    /// DEM → coupler: the particle state and occupancy at the end of the step.
    DemAdvanced {
        /// Kinematics at t^{n+1}.
        kinematics: ParticleKinematics,
        /// Occupancy at t^{n+1}.
        occupancy: Occupancy,
        /// DEM diagnostics.
        diagnostics: DemDiagnostics,
    },
    /// Coupler → fluid: step 5 (eqs. 4, 7, 8) with the DEM's end-of-step state; reply
    /// `exchanged`.
    Exchange {
        /// From `dem_advanced`.
        kinematics: ParticleKinematics,
        /// From `dem_advanced`.
        occupancy: Occupancy,
    },
    /// Fluid → coupler: the report of `start_fluid` or `exchange`.
    Exchanged {
        /// The exchange report.
        report: ExchangeReport,
    },
    /// Coupler → fluid: send the current state for the run's outputs; reply `fluid_snapshot`.
    Snapshot {
        /// Steps taken so far.
        step: u64,
    },
    /// Fluid → coupler: velocity, pressure and ρ̄ (padded layout, see the schema).
    FluidSnapshot {
        /// The state.
        snapshot: crate::schema::snapshot::FluidSnapshot,
    },
    /// Coupler → side (only to a side whose `welcome` said `checkpoint: true`): send the state
    /// you keep across steps, for a checkpoint; reply `state`.
    SaveState {},
    /// Side → coupler: the reply to `save_state`.
    State {
        /// The side's state, opaque to the coupler.
        state: crate::schema::saved::SavedState,
    },
    /// Coupler → side, when a run resumes from a checkpoint: take back this state, which an
    /// earlier side of the same kind returned from `save_state`; reply `restored`. The DEM
    /// side gets it before `start_dem` (its start then reports the restored particles), the
    /// fluid side right after `start_fluid` (it overrides what the start set).
    RestoreState {
        /// From `state`.
        state: crate::schema::saved::SavedState,
    },
    /// Side → coupler: the reply to `restore_state`.
    Restored {},
    /// Side → coupler, instead of a reply: the request failed; the coupler stops the run.
    Error {
        /// Coupling step of the failed request (0 before the first step).
        step: u64,
        /// What went wrong, for the user.
        detail: String,
    },
    /// Coupler → side: the run is over; reply `bye` and exit with status 0.
    Shutdown {},
    /// Side → coupler: reply to `shutdown`.
    Bye {},
}

impl Frame {
    /// The `type` tag of the frame.
    pub fn kind(&self) -> &'static str {
        match self {
            Frame::Hello { .. } => "hello",
            Frame::Welcome { .. } => "welcome",
            Frame::Blob { .. } => "blob",
            Frame::StartDem { .. } => "start_dem",
            Frame::DemStarted { .. } => "dem_started",
            Frame::StartFluid { .. } => "start_fluid",
            Frame::AdvanceFluid { .. } => "advance_fluid",
            Frame::FluidAdvanced { .. } => "fluid_advanced",
            Frame::AdvanceDem { .. } => "advance_dem",
            Frame::DemAdvanced { .. } => "dem_advanced",
            Frame::Exchange { .. } => "exchange",
            Frame::Exchanged { .. } => "exchanged",
            Frame::Snapshot { .. } => "snapshot",
            Frame::FluidSnapshot { .. } => "fluid_snapshot",
            Frame::SaveState {} => "save_state",
            Frame::State { .. } => "state",
            Frame::RestoreState { .. } => "restore_state",
            Frame::Restored {} => "restored",
            Frame::Error { .. } => "error",
            Frame::Shutdown {} => "shutdown",
            Frame::Bye {} => "bye",
        }
    }
}

/// The JSON Schema of a frame (draft-07, definitions inlined), pretty-printed.
pub fn frame_schema() -> String {
    let settings =
        schemars::generate::SchemaSettings::draft07().with(|s| s.inline_subschemas = true);
    let schema = settings.into_generator().into_root_schema_for::<Frame>();
    serde_json::to_string_pretty(&schema).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
}

/// How the bulk arrays (the number and id arrays) of a frame travel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Bulk {
    /// base64 strings inside the JSON line (readable by any JSON tool; 4/3 of the bytes, and
    /// every byte passes an encoder and a JSON string scanner).
    #[default]
    Base64,
    /// The raw little-endian bytes in a blob sent just before the JSON line (a `blob` frame,
    /// then the bytes), referenced as `"bin:OFFSET:LEN"`.
    Binary,
}

impl Bulk {
    /// The name used in scenes and frames.
    pub fn name(self) -> &'static str {
        match self {
            Bulk::Base64 => "base64",
            Bulk::Binary => "binary",
        }
    }
}

/// Writes `frame` as one line, bulk arrays as base64, and flushes.
pub fn write_frame(out: &mut (impl Write + ?Sized), frame: &Frame) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, frame).map_err(std::io::Error::other)?;
    out.write_all(b"\n")?;
    out.flush()
}

/// Writes frames in either bulk encoding, keeping its buffers from frame to frame.
#[derive(Debug, Default)]
pub struct FrameWriter {
    json: Vec<u8>,
    blob: Vec<u8>,
}

impl FrameWriter {
    /// Writes `frame` with its bulk arrays encoded as `bulk`, and flushes. A binary frame
    /// without bulk arrays is a plain line.
    pub fn write(
        &mut self,
        out: &mut (impl Write + ?Sized),
        frame: &Frame,
        bulk: Bulk,
    ) -> std::io::Result<()> {
        if bulk == Bulk::Base64 {
            return write_frame(out, frame);
        }
        self.json.clear();
        self.blob.clear();
        let (json, blob) = (&mut self.json, &mut self.blob);
        crate::schema::arrays::with_blob_sink(blob, || serde_json::to_writer(&mut *json, frame))
            .map_err(std::io::Error::other)?;
        if !self.blob.is_empty() {
            serde_json::to_writer(&mut *out, &Frame::Blob { bytes: self.blob.len() as u64 })
                .map_err(std::io::Error::other)?;
            out.write_all(b"\n")?;
            out.write_all(&self.blob)?;
        }
        out.write_all(&self.json)?;
        out.write_all(b"\n")?;
        out.flush()
    }
}

/// Writes a frame already encoded: a `blob` record for `blob` if it is not empty, then
/// `line` (a JSON frame line ending in `\n`); flushes.
pub fn write_raw_frame(
    out: &mut (impl Write + ?Sized),
    blob: &[u8],
    line: &[u8],
) -> std::io::Result<()> {
    if !blob.is_empty() {
        serde_json::to_writer(&mut *out, &Frame::Blob { bytes: blob.len() as u64 })
            .map_err(std::io::Error::other)?;
        out.write_all(b"\n")?;
        out.write_all(blob)?;
    }
    out.write_all(line)?;
    out.flush()
}

/// One frame as read off a stream: its JSON line, and the blob sent before it (empty when
/// there was none). Its buffers are reused from frame to frame.
#[derive(Debug, Default)]
pub struct RawFrame {
    /// The JSON line, with its `\n`.
    pub line: Vec<u8>,
    /// The blob of a binary frame.
    pub blob: Vec<u8>,
    /// Whether a `blob` record came before the line.
    pub binary: bool,
}

/// Whether `line` is a `blob` frame; its length if so (a short line naming the type `blob`).
fn blob_length(line: &[u8]) -> Result<Option<usize>, String> {
    if line.len() > 200 || !line.windows(6).any(|w| w == b"\"blob\"") {
        return Ok(None);
    }
    match decode(line)? {
        Frame::Blob { bytes } => usize::try_from(bytes)
            .ok()
            .filter(|&b| b <= MAX_FRAME_BYTES)
            .map(Some)
            .ok_or_else(|| format!("a blob of {bytes} bytes is longer than {MAX_FRAME_BYTES}")),
        _ => Ok(None),
    }
}

/// Reads the next frame (a `blob` line and its bytes first, if the frame is binary) into
/// `raw`. `Ok(false)` at the end of the stream before a frame began.
pub fn read_frame(input: &mut impl BufRead, raw: &mut RawFrame) -> std::io::Result<bool> {
    raw.blob.clear();
    raw.binary = false;
    if !read_line(input, &mut raw.line)? {
        return Ok(false);
    }
    let invalid = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, m);
    if let Some(n) = blob_length(&raw.line).map_err(invalid)? {
        raw.binary = true;
        // Read straight into the spare capacity (no zero fill of the whole blob first).
        raw.blob.reserve(n);
        let got = input
            .by_ref()
            .take(n as u64)
            .read_to_end(&mut raw.blob)
            .map_err(|e| invalid(format!("reading a {n}-byte blob: {e}")))?;
        if got != n {
            return Err(invalid(format!(
                "the stream ended inside a {n}-byte blob (after {got} bytes)"
            )));
        }
        if !read_line(input, &mut raw.line)? {
            return Err(invalid(format!("a {n}-byte blob with no frame line after it")));
        }
    }
    Ok(true)
}

/// Decodes a frame read by [`read_frame`], resolving its blob references.
pub fn decode_frame(raw: &mut RawFrame) -> Result<Frame, String> {
    let RawFrame { line, blob, binary } = raw;
    if !*binary {
        return decode(line);
    }
    crate::schema::arrays::with_blob_source(blob, || decode(line))
}

/// Reads one line into `buf` (cleared first). `Ok(false)` at the end of the stream.
pub fn read_line(input: &mut impl BufRead, buf: &mut Vec<u8>) -> std::io::Result<bool> {
    buf.clear();
    let n = std::io::Read::take(&mut *input, MAX_FRAME_BYTES as u64 + 1).read_until(b'\n', buf)?;
    if n == 0 {
        return Ok(false);
    }
    if buf.len() > MAX_FRAME_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("a frame is longer than {MAX_FRAME_BYTES} bytes"),
        ));
    }
    Ok(true)
}

/// Decodes one line as a frame; the error names the field that failed and shows the start of
/// the line.
pub fn decode(line: &[u8]) -> Result<Frame, String> {
    let text = std::str::from_utf8(line).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let text = text.trim_end_matches(['\n', '\r']);
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let mut start: String = text.chars().take(120).collect();
        if text.chars().count() > 120 {
            start.push('…');
        }
        let path = e.path().to_string();
        let at = if path == "." { String::new() } else { format!(" at field '{path}'") };
        format!("not a protocol frame{at}: {} (the line starts: {start:?})", e.inner())
    })
}

/// Wraps a transport I/O error for `side` at `step`.
pub(crate) fn io_error(side: Side, step: u64, what: &str, e: &std::io::Error) -> CouplerError {
    CouplerError::Protocol { side: side.to_string(), step, detail: format!("{what}: {e}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_through_one_line() {
        let f = Frame::AdvanceFluid {
            control: StepControl { step: 3, t_s: 0.1 + 0.2, dt_s: 1e-3 / 3.0, n_sub: 7 },
        };
        let mut out = Vec::new();
        write_frame(&mut out, &f).expect("write to a Vec");
        assert_eq!(out.iter().filter(|&&b| b == b'\n').count(), 1);
        assert!(out.starts_with(br#"{"type":"advance_fluid""#));
        let mut r = std::io::BufReader::new(&out[..]);
        let mut buf = Vec::new();
        assert!(read_line(&mut r, &mut buf).expect("read"));
        assert_eq!(decode(&buf).expect("decode"), f);
        assert!(!read_line(&mut r, &mut buf).expect("read at end"));
    }

    #[test]
    fn every_frame_type_is_documented_in_protocol_md() {
        let doc = include_str!("../../PROTOCOL.md");
        let g = || GridDescription {
            n: [1; 3],
            spacing_m: 1.0,
            origin_m: [0.0; 3],
            periodic: [true; 3],
        };
        let schema = frame_schema();
        for kind in [
            "hello",
            "welcome",
            "start_dem",
            "dem_started",
            "start_fluid",
            "advance_fluid",
            "fluid_advanced",
            "advance_dem",
            "dem_advanced",
            "exchange",
            "exchanged",
            "snapshot",
            "fluid_snapshot",
            "save_state",
            "state",
            "restore_state",
            "restored",
            "error",
            "shutdown",
            "bye",
            "blob",
        ] {
            assert!(doc.contains(&format!("| `{kind}` |")), "PROTOCOL.md has no row for `{kind}`");
            assert!(schema.contains(&format!("\"{kind}\"")), "the schema lacks `{kind}`");
        }
        assert_eq!(Frame::StartDem { grid: g() }.kind(), "start_dem");
        assert!(doc.contains(crate::schema::SCHEMA_VERSION), "PROTOCOL.md names the version");
    }

    fn loads_frame() -> Frame {
        Frame::AdvanceDem {
            control: StepControl { step: 2, t_s: 0.5, dt_s: 1e-3, n_sub: 4 },
            loads: HydroLoads {
                step: 2,
                ids: vec![7, 9].into(),
                force_n: vec![1.0, -0.0, f64::MIN_POSITIVE, 1e300, -3.5, 0.1 + 0.2].into(),
                torque_n_m: vec![0.0; 6].into(),
            },
        }
    }

    #[test]
    fn binary_frames_round_trip_bit_exactly_and_read_like_base64_ones() {
        let f = loads_frame();
        let mut w = FrameWriter::default();
        let mut stream = Vec::new();
        w.write(&mut stream, &f, Bulk::Binary).expect("binary");
        w.write(&mut stream, &f, Bulk::Base64).expect("base64");
        w.write(&mut stream, &Frame::Bye {}, Bulk::Binary).expect("no arrays");
        // blob line + 2 ids (8 bytes) + 12 f64 (96 bytes) + frame line; then two plain lines.
        assert!(stream.starts_with(b"{\"type\":\"blob\",\"bytes\":104}\n"));
        let mut r = std::io::BufReader::new(&stream[..]);
        let mut raw = RawFrame::default();
        for expected in [&f, &f, &Frame::Bye {}] {
            assert!(read_frame(&mut r, &mut raw).expect("read"));
            assert_eq!(&decode_frame(&mut raw).expect("decode"), expected);
        }
        assert!(!read_frame(&mut r, &mut raw).expect("end"));
    }

    #[test]
    fn broken_binary_frames_name_the_problem() {
        let mut w = FrameWriter::default();
        let mut good = Vec::new();
        w.write(&mut good, &loads_frame(), Bulk::Binary).expect("binary");
        let blob_line = good.iter().position(|&b| b == b'\n').expect("a line") + 1;
        let read = |bytes: &[u8]| {
            let mut raw = RawFrame::default();
            read_frame(&mut std::io::BufReader::new(bytes), &mut raw)
                .map_err(|e| e.to_string())
                .and_then(|_| decode_frame(&mut raw))
        };
        let e = read(&good[..blob_line + 50]).expect_err("cut inside the blob");
        assert!(e.contains("ended inside a 104-byte blob"), "{e}");
        let e = read(&good[..blob_line + 104]).expect_err("no frame line");
        assert!(e.contains("no frame line after it"), "{e}");
        let e = read(&good[blob_line + 104..]).expect_err("the line without its blob");
        assert!(e.contains("outside a binary frame"), "{e}");
        let mut bad = good.clone();
        let at = bad.windows(8).position(|w| w == b"bin:8:48").expect("force_n reference");
        bad[at..at + 8].copy_from_slice(b"bin:96:8");
        assert!(read(&bad).is_ok(), "the last 8 bytes of the blob are a valid reference");
        bad[at..at + 8].copy_from_slice(b"bin:97:8");
        let e = read(&bad).expect_err("past the end");
        assert!(e.contains("runs past the end of the 104-byte blob"), "{e}");
        let e = read(b"{\"type\":\"blob\",\"bytes\":2000000000}\n").expect_err("huge");
        assert!(e.contains("longer than"), "{e}");
    }

    #[test]
    fn garbage_names_the_problem() {
        let e = decode(b"hello world\n").expect_err("garbage");
        assert!(e.contains("not a protocol frame") && e.contains("hello world"), "{e}");
        let e = decode(br#"{"type":"advance_fluid","control":{"step":1}}"#).expect_err("partial");
        assert!(e.contains("control"), "{e}");
        let e = decode(br#"{"type":"teleport"}"#).expect_err("unknown type");
        assert!(e.contains("teleport"), "{e}");
    }
}

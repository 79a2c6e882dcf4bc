//! Checkpoints: the whole state of a coupled run in one file, so a killed run resumes bitwise.
//!
//! A checkpoint holds a JSON header ([`CheckpointHeader`]: the scene text, the step, the time,
//! the driver's counters and the state of the output writers) and the state of each side as
//! named arrays ([`SideState`], filled by the backends themselves: a backend knows what it must
//! keep). The file is
//!
//! ```text
//! "COSIMCKP" | u32 format | u64 header length | header JSON
//! | fluid side | dem side | u64 FNV-1a of every byte before it
//! side = u32 entries, each: u8 kind (0 f64 scalar, 1 f64 array, 2 u32 array)
//!        | u16 name length | name | u64 count | count little-endian values
//! ```
//!
//! It is written to `checkpoint.bin.tmp`, synced, then renamed over `checkpoint.bin`, so a run
//! killed while writing keeps the previous checkpoint whole. Reading checks the magic, the
//! format, every length against the file size and the checksum, and names what is wrong.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::CouplerError;

/// File name of the checkpoint in a run folder.
pub const FILE_NAME: &str = "checkpoint.bin";
/// Format version written by this build (readers refuse any other).
pub const FORMAT: u32 = 1;
const MAGIC: &[u8; 8] = b"COSIMCKP";

/// The state one side keeps across steps, as named scalars and arrays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SideState {
    /// Scalars by name.
    pub scalars: BTreeMap<String, f64>,
    /// `f64` arrays by name.
    pub f64s: BTreeMap<String, Vec<f64>>,
    /// `u32` arrays by name.
    pub u32s: BTreeMap<String, Vec<u32>>,
}

impl SideState {
    /// Sets a scalar.
    pub fn put_scalar(&mut self, name: &str, v: f64) {
        self.scalars.insert(name.into(), v);
    }
    /// Sets an `f64` array.
    pub fn put_f64s(&mut self, name: &str, v: Vec<f64>) {
        self.f64s.insert(name.into(), v);
    }
    /// Sets a `u32` array.
    pub fn put_u32s(&mut self, name: &str, v: Vec<u32>) {
        self.u32s.insert(name.into(), v);
    }
    /// The scalar `name` (`side` names the side in the error).
    pub fn scalar(&self, side: &str, name: &str) -> Result<f64, CouplerError> {
        self.scalars.get(name).copied().ok_or_else(|| missing(side, name))
    }
    /// Takes the `f64` array `name`, which must have `len` entries.
    pub fn take_f64s(
        &mut self,
        side: &str,
        name: &str,
        len: usize,
    ) -> Result<Vec<f64>, CouplerError> {
        let v = self.f64s.remove(name).ok_or_else(|| missing(side, name))?;
        check_count(side, name, v.len(), len)?;
        Ok(v)
    }
    /// Takes the `u32` array `name` (any length).
    pub fn take_u32s(&mut self, side: &str, name: &str) -> Result<Vec<u32>, CouplerError> {
        self.u32s.remove(name).ok_or_else(|| missing(side, name))
    }
}

impl SideState {
    /// What differs, bitwise, between this state and `other`: one line per array or scalar
    /// (its name, and how many of its values differ); empty when they are identical. For
    /// checking that a resumed run is the run that was not stopped.
    pub fn differences(&self, other: &SideState) -> Vec<String> {
        let mut out = Vec::new();
        let names = |a: &BTreeMap<String, Vec<f64>>, b: &BTreeMap<String, Vec<f64>>| {
            a.keys().chain(b.keys()).cloned().collect::<std::collections::BTreeSet<_>>()
        };
        for k in names(&self.f64s, &other.f64s) {
            match (self.f64s.get(&k), other.f64s.get(&k)) {
                (Some(x), Some(y)) if x.len() == y.len() => {
                    let n = x.iter().zip(y).filter(|(p, q)| p.to_bits() != q.to_bits()).count();
                    if n > 0 {
                        out.push(format!("{k}: {n} of {} values differ", x.len()));
                    }
                }
                (Some(x), Some(y)) => {
                    out.push(format!("{k}: {} values against {}", x.len(), y.len()))
                }
                _ => out.push(format!("{k}: in one state only")),
            }
        }
        let keys = self.scalars.keys().chain(other.scalars.keys());
        for k in keys.collect::<std::collections::BTreeSet<_>>() {
            let (a, b) = (self.scalars.get(k), other.scalars.get(k));
            if a.map(|v| v.to_bits()) != b.map(|v| v.to_bits()) {
                out.push(format!("{k}: {a:?} against {b:?}"));
            }
        }
        let keys = self.u32s.keys().chain(other.u32s.keys());
        for k in keys.collect::<std::collections::BTreeSet<_>>() {
            if self.u32s.get(k) != other.u32s.get(k) {
                out.push(format!("{k}: differs"));
            }
        }
        out
    }
}

fn missing(side: &str, name: &str) -> CouplerError {
    CouplerError::Checkpoint {
        path: format!("({side} side)"),
        detail: format!("has no '{name}': it was written by another backend or build"),
    }
}

/// Errors unless an array of a checkpoint has the length the restoring side expects.
pub fn check_count(
    side: &str,
    name: &str,
    got: usize,
    expected: usize,
) -> Result<(), CouplerError> {
    if got == expected {
        return Ok(());
    }
    Err(CouplerError::Checkpoint {
        path: format!("({side} side)"),
        detail: format!(
            "'{name}' has {got} entries, this run needs {expected}: the checkpoint is of another grid or particle set"
        ),
    })
}

/// The coupler's part of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    /// cosim version that wrote it.
    pub cosim_version: String,
    /// Message schema version of that build.
    pub schema_version: String,
    /// Scene name.
    pub scene: String,
    /// The scene file's text (the resumed run uses it, not the scene on disk).
    pub scene_text: String,
    /// The folder the scene's relative paths were resolved against.
    pub scene_base_dir: String,
    /// Transport mode of the run.
    pub mode: String,
    /// Handover mode of eqs. 7–8.
    pub handover: String,
    /// Coupling steps taken.
    pub step: u64,
    /// Simulated time, s.
    pub t_s: f64,
    /// The fluid's stable Δt after the last exchange, s.
    pub stable_dt_s: f64,
    /// DEM sub-steps taken.
    pub substeps_total: u64,
    /// Wall time of the coupled run so far (over every segment), s.
    pub wall_s: f64,
    /// Stage wall times so far.
    pub totals: crate::driver::StageTotals,
    /// The output writers' schedule and series, when the run has outputs.
    pub outputs: Option<crate::output::OutputsState>,
    /// MCAP logs of the run so far, oldest first (file names in the run folder).
    pub logs: Vec<String>,
}

/// A checkpoint: the header and both sides' state.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// The coupler's part.
    pub header: CheckpointHeader,
    /// The fluid side's state.
    pub fluid: SideState,
    /// The DEM side's state.
    pub dem: SideState,
}

/// FNV-1a, 64 bit.
fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

fn encode_side(out: &mut Vec<u8>, s: &SideState) {
    let n = s.scalars.len() + s.f64s.len() + s.u32s.len();
    out.extend_from_slice(&(n as u32).to_le_bytes());
    fn entry(out: &mut Vec<u8>, kind: u8, name: &str, count: usize) {
        out.push(kind);
        out.extend_from_slice(&(name.len() as u16).to_le_bytes());
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(&(count as u64).to_le_bytes());
    }
    for (k, v) in &s.scalars {
        entry(out, 0, k, 1);
        out.extend_from_slice(&v.to_le_bytes());
    }
    for (k, v) in &s.f64s {
        entry(out, 1, k, v.len());
        for x in v {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    for (k, v) in &s.u32s {
        entry(out, 2, k, v.len());
        for x in v {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
}

impl Checkpoint {
    /// The file's bytes.
    pub fn encode(&self) -> Result<Vec<u8>, CouplerError> {
        let header = serde_json::to_vec(&self.header).map_err(|e| CouplerError::Encode {
            message: "checkpoint header".into(),
            detail: e.to_string(),
        })?;
        let mut out = Vec::with_capacity(
            64 + header.len()
                + 8 * self
                    .fluid
                    .f64s
                    .values()
                    .chain(self.dem.f64s.values())
                    .map(Vec::len)
                    .sum::<usize>(),
        );
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT.to_le_bytes());
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(&header);
        encode_side(&mut out, &self.fluid);
        encode_side(&mut out, &self.dem);
        let h = fnv1a(&out, FNV_OFFSET);
        out.extend_from_slice(&h.to_le_bytes());
        Ok(out)
    }

    /// Writes `dir/checkpoint.bin` atomically (temporary file, sync, rename); returns the path.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, CouplerError> {
        let bytes = self.encode()?;
        let path = dir.join(FILE_NAME);
        let tmp = dir.join(format!("{FILE_NAME}.tmp"));
        let io = |action: &str, p: &Path, source: std::io::Error| CouplerError::Io {
            action: action.into(),
            path: p.to_path_buf(),
            source,
        };
        let mut f = std::fs::File::create(&tmp).map_err(|e| io("creating checkpoint", &tmp, e))?;
        f.write_all(&bytes).map_err(|e| io("writing checkpoint", &tmp, e))?;
        f.sync_all().map_err(|e| io("syncing checkpoint", &tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, &path).map_err(|e| io("renaming checkpoint into", &path, e))?;
        Ok(path)
    }

    /// Reads and checks a checkpoint file.
    pub fn read(path: &Path) -> Result<Self, CouplerError> {
        let bytes = std::fs::read(path).map_err(|source| CouplerError::Io {
            action: "reading checkpoint".into(),
            path: path.to_path_buf(),
            source,
        })?;
        Self::decode(&bytes)
            .map_err(|detail| CouplerError::Checkpoint { path: path.display().to_string(), detail })
    }

    /// Parses the bytes of a checkpoint file.
    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() < MAGIC.len() + 4 + 8 + 8 || &bytes[..8] != MAGIC {
            return Err("not a cosim checkpoint (no COSIMCKP magic); pass the run folder that holds checkpoint.bin".into());
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let mut r = Reader { b: body, at: 8 };
        let format = u32::from_le_bytes(r.array("format")?);
        if format != FORMAT {
            return Err(format!(
                "format {format}, this build reads format {FORMAT}: resume with the cosim build that wrote it"
            ));
        }
        let want = u64::from_le_bytes(tail.try_into().map_err(|_| "truncated checksum")?);
        if fnv1a(body, FNV_OFFSET) != want {
            return Err("checksum mismatch: the file is damaged or was cut short; resume from an intact checkpoint".into());
        }
        let hlen = r.count("header length", 1)?;
        let header: CheckpointHeader = serde_json::from_slice(r.take("header", hlen)?)
            .map_err(|e| format!("header JSON: {e}"))?;
        let fluid = r.side("fluid")?;
        let dem = r.side("dem")?;
        if r.at != body.len() {
            return Err(format!("{} unexpected bytes after the DEM side", body.len() - r.at));
        }
        Ok(Self { header, fluid, dem })
    }
}

/// Bounds-checked cursor over the checkpoint bytes.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, what: &str, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len()).ok_or_else(|| {
            format!("truncated at byte {} reading {what} ({n} bytes wanted)", self.at)
        })?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let s = self.take(what, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    /// A u64 count of items of `item_bytes` each, checked against the bytes left.
    fn count(&mut self, what: &str, item_bytes: usize) -> Result<usize, String> {
        let n = u64::from_le_bytes(self.array(what)?);
        let left = (self.b.len() - self.at) as u64;
        if n.saturating_mul(item_bytes as u64) > left {
            return Err(format!(
                "{what} says {n} items, only {left} bytes are left: the file is damaged"
            ));
        }
        Ok(n as usize)
    }
    fn side(&mut self, side: &str) -> Result<SideState, String> {
        let entries = u32::from_le_bytes(self.array(side)?);
        let mut s = SideState::default();
        for _ in 0..entries {
            let [kind] = self.array::<1>(side)?;
            let len = u16::from_le_bytes(self.array(side)?) as usize;
            let name = std::str::from_utf8(self.take(side, len)?)
                .map_err(|_| format!("{side} side: an entry name is not UTF-8"))?
                .to_string();
            let what = format!("{side}.{name}");
            match kind {
                0 | 1 => {
                    let n = self.count(&what, 8)?;
                    let raw = self.take(&what, 8 * n)?;
                    let v: Vec<f64> = raw
                        .chunks_exact(8)
                        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                        .collect();
                    if kind == 0 {
                        let [x] = v[..] else {
                            return Err(format!("{what}: a scalar with {n} values"));
                        };
                        s.scalars.insert(name, x);
                    } else {
                        s.f64s.insert(name, v);
                    }
                }
                2 => {
                    let n = self.count(&what, 4)?;
                    let raw = self.take(&what, 4 * n)?;
                    let v = raw
                        .chunks_exact(4)
                        .map(|c| u32::from_le_bytes(c.try_into().unwrap_or([0; 4])))
                        .collect();
                    s.u32s.insert(name, v);
                }
                k => return Err(format!("{what}: unknown entry kind {k}")),
            }
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Checkpoint {
        let mut fluid = SideState::default();
        fluid.put_scalar("last_dt_s", 1e-3);
        fluid.put_f64s("u", vec![1.0, -0.0, f64::MIN_POSITIVE, 3.5e300]);
        let mut dem = SideState::default();
        dem.put_u32s("pairs", vec![0, 1, 2, 7]);
        let header = CheckpointHeader {
            cosim_version: "0".into(),
            schema_version: "0".into(),
            scene: "s".into(),
            scene_text: "name = \"s\"".into(),
            scene_base_dir: String::new(),
            mode: "thread".into(),
            handover: "source".into(),
            step: 12,
            t_s: 0.012,
            stable_dt_s: 1e-3,
            substeps_total: 120,
            wall_s: 1.5,
            totals: Default::default(),
            outputs: None,
            logs: vec!["run.mcap".into()],
        };
        Checkpoint { header, fluid, dem }
    }

    #[test]
    fn round_trip_is_bitwise() -> Result<(), String> {
        let c = sample();
        let bytes = c.encode().map_err(|e| e.to_string())?;
        let back = Checkpoint::decode(&bytes)?;
        assert_eq!(back.header, c.header);
        assert_eq!(back.dem, c.dem);
        let (a, b) = (&c.fluid.f64s["u"], &back.fluid.f64s["u"]);
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
        Ok(())
    }

    #[test]
    fn damage_is_named_not_panicked() -> Result<(), String> {
        let bytes = sample().encode().map_err(|e| e.to_string())?;
        // Every truncation and a flipped byte anywhere: an error, never a panic or a success.
        for cut in 0..bytes.len() {
            assert!(Checkpoint::decode(&bytes[..cut]).is_err(), "cut at {cut} accepted");
        }
        for at in 8..bytes.len() {
            let mut b = bytes.clone();
            b[at] ^= 0x40;
            assert!(Checkpoint::decode(&b).is_err(), "flip at {at} accepted");
        }
        let e = Checkpoint::decode(b"not a checkpoint at all").err().unwrap_or_default();
        assert!(e.contains("COSIMCKP"), "{e}");
        Ok(())
    }
}

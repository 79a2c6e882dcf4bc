//! The run-length form in which [`SparseFractions`] travel on the wire and in the log.
//!
//! A particle covers its cells in rows: along x the linear cell index of a sphere's footprint
//! rises by one from cell to cell. So instead of a particle index and a cell index per entry
//! (8 bytes), a message carries one `(particle, first cell, length)` triple per maximal run of
//! entries that share a particle and have consecutive cell indices, and the fractions of all
//! entries in order. On the quick sheet-flow scene this is 5.4 entries per run, and the
//! occupancy shrinks from 16 to about 10 bytes per entry. The encoding keeps the entries and
//! their order exactly, whatever the order is; the receiver expands it back to one entry each.
//!
//! Encoding builds the runs in a per-thread scratch, so it allocates nothing once that has grown.

use std::cell::RefCell;

use schemars::{JsonSchema, Schema, SchemaGenerator};
use serde::de::Error as _;
use serde::ser::{Error as _, SerializeStruct as _};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::arrays::{F64Array, LeSlice, U32Array};
use super::messages::SparseFractions;

/// The runs of one list, as they are serialised.
#[derive(Debug, Default)]
struct Runs {
    particle: Vec<u32>,
    cell: Vec<u32>,
    len: Vec<u32>,
}

impl Runs {
    /// Splits the entries `(particle[e], cell[e])` into maximal runs of one particle and
    /// consecutive cells.
    fn build(&mut self, particle: &[u32], cell: &[u32]) {
        self.particle.clear();
        self.cell.clear();
        self.len.clear();
        let n = particle.len().min(cell.len());
        if n == 0 {
            return;
        }
        let (mut p0, mut c0, mut len) = (particle[0], cell[0], 1u32);
        for e in 1..n {
            let (p, c) = (particle[e], cell[e]);
            if p == p0 && len < u32::MAX && u64::from(c0) + u64::from(len) == u64::from(c) {
                len += 1;
                continue;
            }
            self.push(p0, c0, len);
            (p0, c0, len) = (p, c, 1);
        }
        self.push(p0, c0, len);
    }

    fn push(&mut self, p: u32, c: u32, len: u32) {
        self.particle.push(p);
        self.cell.push(c);
        self.len.push(len);
    }
}

thread_local! {
    /// Scratch of the runs being serialised on this thread.
    static RUNS: RefCell<Runs> = RefCell::new(Runs::default());
}

/// The serialised form of a [`SparseFractions`] (its JSON Schema is this type's).
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "SparseFractions")]
#[allow(dead_code)] // fields are read by `expand`, the derive documents them in the schema
struct SparseRuns {
    /// Number of points of this location along x, y, z.
    dims: [u32; 3],
    /// Index of the particle (position in `ParticleKinematics.ids`) of each run. A run is a
    /// maximal sequence of entries of one particle whose linear cell indices rise by one.
    run_particle: U32Array,
    /// Linear cell index `i + dims[0]·(j + dims[1]·k)` of the first entry of each run, on this
    /// location's own grid.
    run_cell: U32Array,
    /// Number of entries (≥ 1) of each run; entry m of a run is cell `run_cell + m`.
    run_len: U32Array,
    /// Fraction of the cell's control volume covered by the particle, in (0, 1], one per entry:
    /// the entries of run 0, then of run 1, …; its length is the sum of `run_len`.
    fraction: F64Array,
}

impl SparseRuns {
    /// The explicit entries, or what is inconsistent.
    fn expand(self) -> Result<SparseFractions, String> {
        let runs = self.run_particle.len();
        if self.run_cell.len() != runs || self.run_len.len() != runs {
            return Err(format!(
                "run_particle, run_cell and run_len must have one value per run: they have {}, \
                 {} and {}",
                runs,
                self.run_cell.len(),
                self.run_len.len()
            ));
        }
        let entries = self.fraction.len();
        // Validate every run first, then fill the two lists slice by slice.
        let mut held = 0usize;
        for r in 0..runs {
            let (c, n) = (self.run_cell[r], self.run_len[r]);
            if n == 0 {
                return Err(format!("run {r} has run_len 0 (a run holds at least one entry)"));
            }
            if n as usize > entries - held {
                return Err(format!(
                    "the runs hold more entries than the {entries} values of fraction (run {r})"
                ));
            }
            if c.checked_add(n - 1).is_none() {
                return Err(format!(
                    "run {r} (run_cell {c}, run_len {n}) passes the largest cell index"
                ));
            }
            held += n as usize;
        }
        if held != entries {
            return Err(format!("the runs hold {held} entries but fraction has {entries} values"));
        }
        let mut particle = super::pool::take(entries);
        let mut cell = super::pool::take(entries);
        particle.resize(entries, 0);
        cell.resize(entries, 0);
        let mut at = 0;
        for r in 0..runs {
            let (p, c, n) = (self.run_particle[r], self.run_cell[r], self.run_len[r] as usize);
            particle[at..at + n].fill(p);
            for (m, x) in cell[at..at + n].iter_mut().enumerate() {
                *x = c + m as u32;
            }
            at += n;
        }
        for runs in [self.run_particle, self.run_cell, self.run_len] {
            super::pool::give(runs.0);
        }
        Ok(SparseFractions {
            dims: self.dims,
            particle: particle.into(),
            cell: cell.into(),
            fraction: self.fraction,
        })
    }
}

impl Serialize for SparseFractions {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let n = self.fraction.len();
        if self.particle.len() != n || self.cell.len() != n {
            return Err(S::Error::custom(format!(
                "occupancy list with {} particle, {} cell and {n} fraction values (they must be \
                 equal)",
                self.particle.len(),
                self.cell.len()
            )));
        }
        let write = |runs: &Runs, serializer: S| {
            let mut st = serializer.serialize_struct("SparseFractions", 5)?;
            st.serialize_field("dims", &self.dims)?;
            st.serialize_field("run_particle", &LeSlice(&runs.particle))?;
            st.serialize_field("run_cell", &LeSlice(&runs.cell))?;
            st.serialize_field("run_len", &LeSlice(&runs.len))?;
            st.serialize_field("fraction", &self.fraction)?;
            st.end()
        };
        RUNS.with(|scratch| match scratch.try_borrow_mut() {
            Ok(mut runs) => {
                runs.build(&self.particle, &self.cell);
                write(&runs, serializer)
            }
            Err(_) => {
                let mut runs = Runs::default();
                runs.build(&self.particle, &self.cell);
                write(&runs, serializer)
            }
        })
    }
}

impl<'de> Deserialize<'de> for SparseFractions {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        SparseRuns::deserialize(deserializer)?.expand().map_err(D::Error::custom)
    }
}

impl JsonSchema for SparseFractions {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        SparseRuns::schema_name()
    }
    fn json_schema(generator: &mut SchemaGenerator) -> Schema {
        SparseRuns::json_schema(generator)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(particle: Vec<u32>, cell: Vec<u32>) -> SparseFractions {
        let fraction = (0..cell.len()).map(|e| 0.1 + e as f64 / 100.0).collect::<Vec<f64>>();
        SparseFractions {
            dims: [4, 3, 5],
            particle: particle.into(),
            cell: cell.into(),
            fraction: fraction.into(),
        }
    }

    #[test]
    fn runs_round_trip_in_any_order() {
        // Two rows of particle 0, a row of particle 2 that continues particle 0's last cell,
        // an unsorted tail and a repeated cell.
        let s = list(vec![0, 0, 0, 0, 0, 2, 2, 1, 1, 1], vec![1, 2, 3, 7, 8, 9, 10, 5, 4, 4]);
        let text = serde_json::to_string(&s).expect("serialise");
        let v: serde_json::Value = serde_json::from_str(&text).expect("json");
        let runs = |k: &str| {
            let mut out = Vec::new();
            super::super::arrays::decode_base64_into::<u32>(v[k].as_str().expect(k), &mut out)
                .expect(k);
            out
        };
        assert_eq!(runs("run_particle"), vec![0, 0, 2, 1, 1, 1]);
        assert_eq!(runs("run_cell"), vec![1, 7, 9, 5, 4, 4]);
        assert_eq!(runs("run_len"), vec![3, 2, 2, 1, 1, 1]);
        let back: SparseFractions = serde_json::from_str(&text).expect("deserialise");
        assert_eq!(back, s);
        let empty = list(vec![], vec![]);
        let back: SparseFractions =
            serde_json::from_str(&serde_json::to_string(&empty).expect("ser")).expect("de");
        assert_eq!(back, empty);
    }

    #[test]
    fn inconsistent_runs_are_refused_with_the_reason() {
        let s = list(vec![0, 0, 1], vec![3, 4, 9]);
        let mut v: serde_json::Value = serde_json::to_value(&s).expect("serialise");
        let bad = |v: &serde_json::Value| {
            serde_json::from_value::<SparseFractions>(v.clone()).expect_err("refused").to_string()
        };
        let mut short = v.clone();
        short["fraction"] = serde_json::Value::from(super::super::arrays::encode_base64(&[0.5]));
        assert!(bad(&short).contains("more entries than the 1 values"), "{}", bad(&short));
        let mut zero = v.clone();
        zero["run_len"] = super::super::arrays::encode_base64(&[2u32, 0]).into();
        assert!(bad(&zero).contains("run_len 0"), "{}", bad(&zero));
        v["run_cell"] = super::super::arrays::encode_base64(&[3u32]).into();
        assert!(bad(&v).contains("one value per run"), "{}", bad(&v));
        let mut legacy = serde_json::to_value(&s).expect("serialise");
        legacy["particle"] = legacy["run_particle"].clone();
        assert!(bad(&legacy).contains("unknown field `particle`"), "{}", bad(&legacy));
    }
}

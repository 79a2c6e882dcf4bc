//! One side's saved state, for checkpoints across the process protocol (`save_state` /
//! `restore_state` frames). Its content is the side's own business: named scalars and arrays.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::arrays::{F64Array, U32Array};
use crate::checkpoint::SideState;

/// What a side keeps across coupling steps, as named values: what `save_state` returned is
/// handed back unchanged to `restore_state` of a fresh side in a resumed run. The coupler
/// stores it in the checkpoint file and never looks inside.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SavedState {
    /// Scalars by name (finite values: JSON has no NaN).
    #[serde(default)]
    pub scalars: BTreeMap<String, f64>,
    /// f64 arrays by name.
    #[serde(default)]
    pub f64s: BTreeMap<String, F64Array>,
    /// u32 arrays by name.
    #[serde(default)]
    pub u32s: BTreeMap<String, U32Array>,
}

impl From<SideState> for SavedState {
    fn from(s: SideState) -> Self {
        Self {
            scalars: s.scalars,
            f64s: s.f64s.into_iter().map(|(k, v)| (k, F64Array(v))).collect(),
            u32s: s.u32s.into_iter().map(|(k, v)| (k, U32Array(v))).collect(),
        }
    }
}

impl From<SavedState> for SideState {
    fn from(s: SavedState) -> Self {
        Self {
            scalars: s.scalars,
            f64s: s.f64s.into_iter().map(|(k, v)| (k, v.0)).collect(),
            u32s: s.u32s.into_iter().map(|(k, v)| (k, v.0)).collect(),
        }
    }
}

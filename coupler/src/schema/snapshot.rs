//! The fluid state at the end of a step, sent on request for the run's outputs (fluid VTK
//! files, coarse-grained stress maps). Not a log channel: it is large and rare.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::arrays::F64Array;

/// Velocity, pressure and mixture density on the fluid grid.
///
/// Every array uses the padded layout of the `fluid` crate: `(nx+2)(ny+2)(nz+2)` values, x
/// fastest, logical cell or face (i, j, k) at index `(i+1) + (nx+2)·((j+1) + (ny+2)·(k+1))`;
/// the x-velocity of face (i, j, k) sits at `(i, j+½, k+½)Δ` (likewise y, z), pressure and
/// density at the cell centres. The padding holds ghost values and may be ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FluidSnapshot {
    /// Coupling step whose end state this is (the state at t^{step}).
    pub step: u64,
    /// Cells along x, y, z.
    pub n: [u32; 3],
    /// x-velocity at the x-faces, m/s.
    pub velocity_x_m_s: F64Array,
    /// y-velocity at the y-faces, m/s.
    pub velocity_y_m_s: F64Array,
    /// z-velocity at the z-faces, m/s.
    pub velocity_z_m_s: F64Array,
    /// Pressure at the cell centres (hydrostatic part of the fluid removed), Pa.
    pub pressure_pa: F64Array,
    /// Mixture density ρ̄ at the cell centres, kg/m³.
    pub density_kg_m3: F64Array,
}

impl FluidSnapshot {
    /// Values a padded array of this grid must have.
    pub fn padded_len(&self) -> usize {
        self.n.iter().map(|&c| c as usize + 2).product()
    }
}

//! The handshake and exchange-report messages: what each side tells the other once at the start
//! (the fluid grid, the static particle properties) and the fluid's report after each exchange.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::arrays::{F64Array, U32Array};
use crate::occupancy::GridSpec;

/// Fluid → DEM at the handshake: the fluid grid, for the occupancy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GridDescription {
    /// Cells along x, y, z.
    pub n: [u32; 3],
    /// Cell size Δ, m.
    pub spacing_m: f64,
    /// Low corner of the box, m.
    pub origin_m: [f64; 3],
    /// Whether each axis is periodic (otherwise walls).
    pub periodic: [bool; 3],
}

impl GridDescription {
    /// The occupancy module's grid type.
    pub fn spec(&self) -> GridSpec {
        GridSpec {
            n: self.n.map(|x| x as usize),
            spacing_m: self.spacing_m,
            origin_m: self.origin_m,
            periodic: self.periodic,
        }
    }
    /// From the occupancy module's grid type.
    pub fn from_spec(g: &GridSpec) -> Self {
        Self {
            n: g.n.map(|x| x as u32),
            spacing_m: g.spacing_m,
            origin_m: g.origin_m,
            periodic: g.periodic,
        }
    }
}

/// DEM → fluid at the handshake: what the fluid needs to know of the particles once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ParticleProperties {
    /// Particle ids, in the order of every per-particle array of the run.
    pub ids: U32Array,
    /// Particle density ρ_p, kg/m³, one per particle.
    pub density_kg_m3: F64Array,
    /// Volume, m³, one per particle (for checks of the occupancy).
    pub volume_m3: F64Array,
    /// Mass, kg, one per particle.
    pub mass_kg: F64Array,
    /// Stable DEM sub-step of the stiffest contact law, s (t_c / C).
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub stable_dt_sub_s: f64,
}

/// Fluid side's report after the exchange of a step (eqs. 4, 7, 8).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExchangeReport {
    /// Coupling step whose exchange this is.
    pub step: u64,
    /// Momentum handed over by eq. 8, Σ F^{n+1} Δ³ Δt, kg·m/s.
    pub handover_kg_m_s: [f64; 3],
    /// Mixture-momentum change the exchange made to the fluid state, kg·m/s.
    pub state_change_kg_m_s: [f64; 3],
    /// Momentum the source form of eq. 8 would inject beyond the handover, kg·m/s.
    pub source_defect_kg_m_s: [f64; 3],
    /// Largest stable fluid Δt for the next step (CFL and viscous limits), s.
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub stable_dt_s: f64,
    /// Wall time of the exchange, s.
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub wall_s: f64,
}

//! The two backend traits the coupler drives, and the handshake messages they exchange.
//!
//! A fluid backend and a DEM backend talk only in schema messages (DESIGN §3): the adapter of
//! each side converts between its crate's types and the messages, so a backend can be swapped,
//! run on its own thread, or (later) in its own process. One coupling step n → n+1 is
//!
//! 1. [`FluidBackend::advance`]: the fluid advances with ρ̄ⁿ (and Fⁿ in source mode), evaluates
//!    Dũ/Dt and integrates eqs. 5–6 without contacts → [`HydroLoads`];
//! 2. [`DemBackend::advance`]: `n_sub` DEM sub-steps with those loads held fixed plus contacts,
//!    then the occupancy of each particle on the fluid grid (centres and the three face
//!    families) → [`ParticleKinematics`] + [`Occupancy`];
//! 3. [`FluidBackend::exchange`]: ρ̄ⁿ⁺¹ by eq. 4, blending by eq. 7, F^{n+1} by eq. 8.
//!
//! The DEM side computes the occupancy (DESIGN §3 step 4): it owns the particle geometry
//! (parry shapes), and the fluid grid it needs is a few numbers sent once at the handshake
//! ([`GridDescription`]). The fluid side gets the static particle properties it needs for
//! eqs. 4–5 (density) once at the handshake too ([`ParticleProperties`]).

pub mod build;
pub mod dem;
pub mod fluid;
pub mod prescribed;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::CouplerError;
use crate::occupancy::GridSpec;
use crate::schema::{
    DemDiagnostics, F64Array, FluidDiagnostics, HydroLoads, Occupancy, ParticleKinematics,
    StepControl, U32Array,
};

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
    pub stable_dt_s: f64,
    /// Wall time of the exchange, s.
    pub wall_s: f64,
}

/// The fluid side of a coupled run.
pub trait FluidBackend: Send {
    /// Handshake: the grid the DEM needs for the occupancy.
    fn grid(&self) -> GridDescription;
    /// Start: set ρ̄⁰ by eq. 4 and blend ũ⁰ by eq. 7 from the initial particle state.
    fn start(
        &mut self,
        props: &ParticleProperties,
        kin: &ParticleKinematics,
        occ: &Occupancy,
    ) -> Result<ExchangeReport, CouplerError>;
    /// Steps 1–2 of the coupling step `ctl`: advance the fluid by `ctl.dt_s` and return the
    /// per-particle hydrodynamic loads (eqs. 5–6 without contacts) and the diagnostics.
    fn advance(
        &mut self,
        ctl: &StepControl,
    ) -> Result<(HydroLoads, FluidDiagnostics), CouplerError>;
    /// Step 5: the exchange with the particle state at the end of the step.
    fn exchange(
        &mut self,
        kin: &ParticleKinematics,
        occ: &Occupancy,
    ) -> Result<ExchangeReport, CouplerError>;
}

/// The DEM side of a coupled run.
pub trait DemBackend: Send {
    /// Handshake: the static particle properties and the stable sub-step.
    fn properties(&self) -> ParticleProperties;
    /// Start: take the fluid grid; return the initial kinematics and occupancy.
    fn start(
        &mut self,
        grid: &GridDescription,
    ) -> Result<(ParticleKinematics, Occupancy), CouplerError>;
    /// Steps 3–4 of the coupling step `ctl`: `ctl.n_sub` sub-steps with `loads` held fixed,
    /// then the kinematics and occupancy at the end of the step, and the diagnostics.
    fn advance(
        &mut self,
        ctl: &StepControl,
        loads: &HydroLoads,
    ) -> Result<(ParticleKinematics, Occupancy, DemDiagnostics), CouplerError>;
}

/// Checks that a per-particle message matches the particle count, naming the field.
pub(crate) fn check_len(
    side: &str,
    step: u64,
    what: &str,
    got: usize,
    expected: usize,
) -> Result<(), CouplerError> {
    if got == expected {
        Ok(())
    } else {
        Err(CouplerError::Protocol {
            side: side.into(),
            step,
            detail: format!("{what} has {got} values, expected {expected}"),
        })
    }
}

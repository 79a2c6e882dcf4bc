//! The messages that cross between the fluid side and the DEM side (the contract of DESIGN §3).
//!
//! Conventions shared by every message:
//! - SI units; field names carry the unit (`t_s`, `force_n`).
//! - Per-particle vectors are flat, interleaved arrays: `[x0, y0, z0, x1, y1, z1, …]`, 3 values per
//!   particle, in the order of `ids`. Quaternions are 4 values per particle in the order
//!   `[x, y, z, w]` (vector part first, as Foxglove and nalgebra's storage), unit length.
//! - Bulk arrays are [`F64Array`]/[`U32Array`]/[`U64Array`]: base64 of little-endian bytes.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::arrays::{F64Array, U32Array};

/// Which participant of a coupled run a message or fault comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The fluid (LES) side.
    Fluid,
    /// The DEM side.
    Dem,
    /// The coupler itself (driver, transports, recorder).
    Coupler,
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Side::Fluid => "fluid",
            Side::Dem => "dem",
            Side::Coupler => "coupler",
        })
    }
}

/// Sent by the coupler to both sides at the start of coupling step `step` → `step + 1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StepControl {
    /// Index n of the coupling step being taken (the first step is 0).
    pub step: u64,
    /// Simulated time at the start of the step, s.
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub t_s: f64,
    /// Fluid (coupling) time step of this step, s.
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub dt_s: f64,
    /// Number of DEM sub-steps in this step; DEM sub-step size is `dt_s / n_sub`.
    pub n_sub: u32,
}

/// Particle state sent by the DEM side after its sub-steps (DESIGN §3, step 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ParticleKinematics {
    /// Coupling step this state ends (the state is at time t^{n+1}).
    pub step: u64,
    /// Particle ids, one per particle; every per-particle array follows this order.
    pub ids: U32Array,
    /// Centre positions, m, 3 per particle `[x, y, z]`.
    pub positions_m: F64Array,
    /// Translational velocities, m/s, 3 per particle.
    pub velocities_m_s: F64Array,
    /// Angular velocities in the world frame, rad/s, 3 per particle.
    pub angular_velocities_rad_s: F64Array,
    /// Orientations as unit quaternions, 4 per particle `[x, y, z, w]`.
    pub orientations: F64Array,
}

impl ParticleKinematics {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.ids.len()
    }
    /// Whether the message carries no particle.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
}

/// The sparse occupancy of one staggered location: one entry per (particle, cell) pair.
///
/// Cell `cell` is the linear index `i + dims[0] * (j + dims[1] * k)` on this location's own
/// grid (`dims` differ between the centre grid and the face grids when an axis has walls).
/// `particle`, `cell` and `fraction` have equal length. The built-in DEM sorts the entries by
/// particle, then cell; a receiver must not rely on any order.
///
/// In memory every entry is explicit; on the wire and in the log the entries travel as runs of
/// consecutive cells of one particle (see [`super::sparse`]), which is lossless for any order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SparseFractions {
    /// Number of points of this location along x, y, z.
    pub dims: [u32; 3],
    /// Index of the particle (position in [`ParticleKinematics::ids`]), one per entry.
    pub particle: U32Array,
    /// Linear cell index on this location's grid, one per entry.
    pub cell: U32Array,
    /// Fraction of the cell's control volume covered by this particle, in (0, 1], one per entry.
    pub fraction: F64Array,
}

impl SparseFractions {
    /// Number of (particle, cell) entries.
    pub fn len(&self) -> usize {
        self.fraction.len()
    }
    /// Whether there is no entry.
    pub fn is_empty(&self) -> bool {
        self.fraction.is_empty()
    }

    /// A copy whose lists come from this thread's free list ([`super::pool`]).
    pub fn pooled_clone(&self) -> Self {
        use super::pool::copy_of;
        Self {
            dims: self.dims,
            particle: copy_of(&self.particle).into(),
            cell: copy_of(&self.cell).into(),
            fraction: copy_of(&self.fraction).into(),
        }
    }

    /// Gives the lists back to this thread's free list, for the next step's messages.
    pub fn recycle(self) {
        use super::pool::give;
        give(self.particle.0);
        give(self.cell.0);
        give(self.fraction.0);
    }
}

/// Occupancy of every particle on the fluid grid, sent by the DEM side (DESIGN §3, step 4).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Occupancy {
    /// Coupling step whose end state this occupancy describes.
    pub step: u64,
    /// At cell centres (for the mixture density, eq. 4).
    pub centre: SparseFractions,
    /// At the x-faces (where u_x lives; for the blending of eq. 7).
    pub face_x: SparseFractions,
    /// At the y-faces (where u_y lives).
    pub face_y: SparseFractions,
    /// At the z-faces (where u_z lives).
    pub face_z: SparseFractions,
}

impl Occupancy {
    /// A copy whose lists come from this thread's free list ([`super::pool`]).
    pub fn pooled_clone(&self) -> Self {
        Self {
            step: self.step,
            centre: self.centre.pooled_clone(),
            face_x: self.face_x.pooled_clone(),
            face_y: self.face_y.pooled_clone(),
            face_z: self.face_z.pooled_clone(),
        }
    }

    /// Gives the lists back to this thread's free list, for the next step's messages.
    pub fn recycle(self) {
        for s in [self.centre, self.face_x, self.face_y, self.face_z] {
            s.recycle();
        }
    }
}

/// Hydrodynamic force and torque per particle, sent by the fluid side (DESIGN §3, step 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct HydroLoads {
    /// Coupling step these loads act over (held fixed over its DEM sub-steps).
    pub step: u64,
    /// Particle ids, in the order of the kinematics the loads were computed from.
    pub ids: U32Array,
    /// Hydrodynamic force (eq. 5 without contacts), N, 3 per particle.
    pub force_n: F64Array,
    /// Hydrodynamic torque about the particle centre (eq. 6 without contacts), N·m, 3 per particle.
    pub torque_n_m: F64Array,
}

/// Health and cost of one fluid step.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FluidDiagnostics {
    /// Coupling step.
    pub step: u64,
    /// Courant number max(|u|Δt/Δ) of the step (dimensionless).
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub cfl: f64,
    /// Largest |∇·u| after the projection, 1/s.
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub max_div_1_s: f64,
    /// Iterations of the pressure solve (0 for a direct solve).
    pub poisson_iters: u32,
    /// Final relative residual of the pressure solve (0 for a direct solve).
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub poisson_residual: f64,
    /// Kinetic energy ½∫ρ̄|u|² dV of the fluid, J.
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub ke_j: f64,
    /// Wall time of each stage of the step, s, by stage name.
    pub stage_time_s: BTreeMap<String, f64>,
}

/// Health and cost of one DEM step (all its sub-steps).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DemDiagnostics {
    /// Coupling step.
    pub step: u64,
    /// Number of active contacts at the end of the step (particle–particle and particle–wall).
    pub contact_count: u64,
    /// Largest overlap over the smaller radius of the pair, during the step (dimensionless).
    #[serde(with = "super::real")]
    #[schemars(schema_with = "super::real::schema")]
    pub max_overlap_ratio: f64,
    /// Sub-steps taken in this step.
    pub n_sub: u32,
    /// Wall time of each stage of the step, s, by stage name.
    pub stage_time_s: BTreeMap<String, f64>,
}

/// What went wrong, in a [`Fault`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// A field became NaN or infinite.
    NonFinite,
    /// The Courant number exceeded its limit.
    CflExceeded,
    /// Two bodies overlap by more than the allowed ratio.
    OverlapExceeded,
    /// The divergence after projection exceeded its tolerance.
    Divergence,
    /// The pressure solve did not converge.
    SolverNotConverged,
    /// A peer did not answer within its timeout.
    Timeout,
    /// A peer process exited or closed its stream.
    PeerExited,
    /// A peer sent bytes that are not a valid message (framing, JSON, schema).
    Protocol,
    /// A backend reported an error of its own.
    Backend,
}

/// A fault: the run stops, and the log keeps this as its last word.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// The side where the fault was detected.
    pub side: Side,
    /// Coupling step during which it happened.
    pub step: u64,
    /// Kind of fault.
    pub kind: FaultKind,
    /// Human-readable cause, with the number that tripped and its limit.
    pub detail: String,
    /// Particle id concerned, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub particle: Option<u32>,
    /// Cell concerned `[i, j, k]` (cell-centre indices), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<[u32; 3]>,
    /// Field concerned (e.g. "u_x", "positions_m"), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// The offending value, if there is one.
    #[serde(default, skip_serializing_if = "Option::is_none", with = "super::real::option")]
    #[schemars(schema_with = "super::real::option::schema")]
    pub value: Option<f64>,
}

/// First message of each side in process mode: who it is and which schema it speaks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Hello {
    /// Semver of the schema the sender speaks (the build's schema version).
    pub schema_version: String,
    /// The sender's role.
    pub side: Side,
    /// Name of the backend (e.g. "cosim-fluid", "my_dem.py").
    pub backend: String,
    /// Version of the backend.
    pub backend_version: String,
}

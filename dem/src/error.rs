//! The one error type of the `dem` crate.

use thiserror::Error;

/// Everything that can go wrong in the DEM, with the fields a user needs to fix it.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DemError {
    /// A parameter is outside the range the solver supports.
    #[error("{field} = {value} is out of range ({allowed}): {reason}")]
    InvalidParameter {
        /// Dotted name of the parameter.
        field: String,
        /// The value given, formatted.
        value: String,
        /// The allowed range, in words.
        allowed: String,
        /// Why the limit exists.
        reason: String,
    },
    /// Two particles overlap where the caller promised they do not (e.g. at insertion or load).
    #[error(
        "particles {id_a} and {id_b} overlap by {overlap_m:e} m (at {context}); move them apart or \
         shrink them"
    )]
    Overlap {
        /// Stable id of the first particle.
        id_a: u64,
        /// Stable id of the second particle.
        id_b: u64,
        /// Overlap depth, m.
        overlap_m: f64,
        /// Where the overlap was found.
        context: String,
    },
    /// A particle lies outside the domain along a non-periodic axis.
    #[error(
        "particle {id} at ({x_m}, {y_m}, {z_m}) m is outside the domain along axis {axis} \
         [{min_m}, {max_m}] m: {fix}"
    )]
    OutsideDomain {
        /// Stable id of the particle.
        id: u64,
        /// Position, m.
        x_m: f64,
        /// Position, m.
        y_m: f64,
        /// Position, m.
        z_m: f64,
        /// Axis index (0 = x, 1 = y, 2 = z).
        axis: usize,
        /// Domain lower bound on that axis, m.
        min_m: f64,
        /// Domain upper bound on that axis, m.
        max_m: f64,
        /// What to do: with a wall at the side it left, the contacts were too soft for its
        /// speed; without one, the domain needs a wall or a periodic axis.
        fix: String,
    },
    /// Random insertion could not place a particle.
    #[error(
        "cannot place particle {index} of class {class} (d = {diameter_m} m) after {attempts} \
         attempts: region too small for the requested count ({placed} placed so far); enlarge \
         the region or reduce the count"
    )]
    PackingImpossible {
        /// Index of the particle being placed (0-based, over all classes).
        index: usize,
        /// Size-class index.
        class: usize,
        /// Diameter of the class, m.
        diameter_m: f64,
        /// Attempts made for this particle.
        attempts: usize,
        /// Particles placed before giving up.
        placed: usize,
    },
    /// A particle's state became non-finite (the time step is too large for the contact law).
    #[error(
        "particle {id} has a non-finite {field} after sub-step {sub_step}: the sub-step is \
         unstable; use Dem::stable_step (the crate's stable sub-step) or softer contacts"
    )]
    NonFinite {
        /// Stable id of the particle.
        id: u64,
        /// Which state variable.
        field: &'static str,
        /// Sub-step index within the call.
        sub_step: usize,
    },
    /// A saved state (checkpoint) does not fit the particles it is restored into.
    #[error("cannot restore {what}: {detail}; the checkpoint belongs to another run or is damaged")]
    Restart {
        /// Which part of the saved state.
        what: String,
        /// What is wrong with it.
        detail: String,
    },
    /// The input arrays have the wrong length.
    #[error("{what} has {got} entries but there are {expected} particles")]
    LengthMismatch {
        /// Which argument.
        what: &'static str,
        /// Entries given.
        got: usize,
        /// Entries expected.
        expected: usize,
    },
    /// Reading or writing a bed file failed.
    #[error("bed file {path}: {reason}")]
    BedFile {
        /// The file.
        path: String,
        /// What went wrong (with the line number for parse errors).
        reason: String,
    },
    /// Dry settling did not reach the kinetic-energy threshold in the allowed time.
    #[error(
        "bed did not settle within {time_s} s of simulated time: specific kinetic energy \
         {ke_j_per_kg:e} J/kg is above the threshold {threshold_j_per_kg:e} J/kg; raise the \
         time limit (in a scene particles.bed.settle.max_time_s; SettleParams::max_time_s in \
         the library) or the threshold"
    )]
    NotSettled {
        /// Simulated time spent, s.
        time_s: f64,
        /// Kinetic energy per unit mass reached, J/kg.
        ke_j_per_kg: f64,
        /// The threshold, J/kg.
        threshold_j_per_kg: f64,
    },
    /// The LIGGGHTS peer could not be run or its output not read.
    #[error("LIGGGHTS peer: {reason}")]
    Peer {
        /// What went wrong and how to fix it.
        reason: String,
    },
    /// A convex shape could not be built.
    #[error("shape: {reason}")]
    Shape {
        /// What went wrong.
        reason: String,
    },
}

/// Builds an [`DemError::InvalidParameter`] unless `ok`.
pub(crate) fn check_param(
    ok: bool,
    field: &str,
    value: f64,
    allowed: &str,
    reason: &str,
) -> Result<(), DemError> {
    if ok {
        Ok(())
    } else {
        Err(DemError::InvalidParameter {
            field: field.to_string(),
            value: format!("{value}"),
            allowed: allowed.to_string(),
            reason: reason.to_string(),
        })
    }
}

//! The one error type of the `coupler` crate.

use thiserror::Error;

/// Everything that can go wrong while coupling, with the fields a user needs to fix it.
#[derive(Debug, Error)]
pub enum CouplerError {
    /// The fluid backend failed.
    #[error("fluid side: {0}")]
    Fluid(#[from] fluid::FluidError),
    /// The DEM backend failed.
    #[error("DEM side: {0}")]
    Dem(#[from] dem::DemError),
    /// A verification case name is not known.
    #[error("unknown verification case '{name}'; known cases: {known}")]
    UnknownCase {
        /// The name given.
        name: String,
        /// Comma-separated list of the known cases.
        known: String,
    },
}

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
}

//! The one error type of the `fluid` crate.

use thiserror::Error;

/// Everything that can go wrong in the fluid solver, with the fields a user needs to fix it.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FluidError {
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

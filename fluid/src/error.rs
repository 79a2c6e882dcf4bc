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
    /// A field array does not have the length of the grid's padded layout.
    #[error(
        "{field} has {found} entries but the grid needs {expected} (padded (nx+2)(ny+2)(nz+2) layout, see fluid::grid)"
    )]
    SizeMismatch {
        /// Name of the field.
        field: String,
        /// Required length.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A field holds a non-finite or out-of-range value.
    #[error("{field} = {value} at logical cell/face (i, j, k) = {cell:?}: {reason}")]
    BadValue {
        /// Name of the field (e.g. `velocity_m_s.x`, `density_kg_m3`).
        field: String,
        /// Logical (unpadded) indices of the location.
        cell: [isize; 3],
        /// The value found.
        value: f64,
        /// What is wrong and the likely fix.
        reason: String,
    },
    /// The iterative pressure solve did not reach its tolerance.
    #[error(
        "pressure CG did not converge: relative residual {residual:e} after {iterations} iterations (tolerance {tolerance:e}); raise max_iterations or use DoddFerrante"
    )]
    PressureNotConverged {
        /// Iterations done.
        iterations: usize,
        /// Final relative residual ‖r‖/‖b‖.
        residual: f64,
        /// Requested tolerance.
        tolerance: f64,
    },
}

//! Staggered-grid (MAC) variable-density LES solver: fractional step, Smagorinsky SGS, FFT/DCT Poisson.
//!
//! The crate knows nothing of particles. It takes a mixture-density field ρ̄ and a body-force
//! field F and returns velocity, pressure and the fluid acceleration Dũ/Dt.

pub mod bc;
pub mod diagnostics;
pub mod error;
pub mod grid;
pub mod momentum;
pub mod ops;
pub mod params;
pub mod poisson;
pub mod sgs;
pub mod solver;
pub mod state;

pub use diagnostics::{StageTimings, StepDiagnostics};
pub use error::FluidError;
pub use grid::{Axis, BoundaryKind, Boundaries, Grid};
pub use params::{FluidParams, Integrator, Oscillatory, PressureSolver, Smagorinsky, ViscousTreatment};
pub use solver::FluidSolver;
pub use state::{FaceField, FluidState, ForceField};

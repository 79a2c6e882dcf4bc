//! Staggered-grid (MAC) variable-density LES solver: fractional step, Smagorinsky SGS, FFT/DCT Poisson.
//!
//! The crate knows nothing of particles. It takes a mixture-density field ρ̄ and a body-force
//! field F and returns velocity, pressure and the fluid acceleration Dũ/Dt.

pub mod error;

pub use error::FluidError;

//! Soft-sphere discrete element method on parry3d contact geometry, with sub-stepping.
//!
//! The crate knows nothing of the fluid: it takes an external force and torque per particle,
//! held fixed across its sub-steps.

pub mod error;

pub use error::DemError;

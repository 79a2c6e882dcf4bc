//! Two-way fluid–DEM coupling: message schema, exchange (eqs 4–8), transports, MCAP recording,
//! replay, and the library behind the `cosim` program.

pub mod error;
pub mod verify;

pub use error::CouplerError;

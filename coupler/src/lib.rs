//! Two-way fluid–DEM coupling: message schema, exchange (eqs 4–8), transports, MCAP recording,
//! replay, and the library behind the `cosim` program.

pub mod backend;
pub mod checkpoint;
pub mod checks;
pub mod cli;
pub mod compare;
pub mod driver;
pub mod error;
pub mod exchange;
pub mod inspect;
pub mod occupancy;
pub mod output;
pub mod progress;
pub mod record;
pub mod replay;
pub mod scene;
pub mod schema;
pub mod substep;
pub mod sweep;
pub mod transport;
pub mod verify;
pub mod viz;

pub use error::CouplerError;

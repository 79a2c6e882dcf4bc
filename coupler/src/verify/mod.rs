//! Verification and validation cases shared by `cosim verify` and the integration tests.
//!
//! Every case runs at two sizes: [`Size::Test`] (small, seconds, used by `cargo test`) and
//! [`Size::Full`] (the sizes the issues name, used by `cosim verify`). A case returns one
//! [`Check`] per metric; the JSON form of a check is the contract of `cosim verify --json`.

use serde::Serialize;

use crate::CouplerError;

/// One measured metric of a verification case against its reference.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Check {
    /// Case name, as given to `cosim verify`.
    pub case: String,
    /// What was measured.
    pub metric: String,
    /// The measured value.
    pub value: f64,
    /// The reference (analytic, experimental or peer) value.
    pub reference: f64,
    /// The allowed deviation, in the same unit (absolute unless the metric says relative).
    pub tolerance: f64,
    /// Unit of `value`, `reference` and `tolerance`.
    pub unit: String,
    /// Whether the check passed.
    pub pass: bool,
    /// Wall time of the run that produced this metric, s.
    pub wall_s: f64,
}

/// Problem size of a verification run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// Reduced sizes for `cargo test`: seconds per case.
    Test,
    /// The sizes the verification plan names, for `cosim verify`.
    Full,
}

/// A registered verification case.
pub struct Case {
    /// Name used on the command line.
    pub name: &'static str,
    /// One line saying what is checked and against what.
    pub description: &'static str,
    /// Runs the case.
    pub run: fn(Size) -> Result<Vec<Check>, CouplerError>,
}

/// All registered cases, in the order `cosim verify` runs them.
pub fn cases() -> Vec<Case> {
    vec![]
}

/// Looks up a case by name.
pub fn find(name: &str) -> Result<Case, CouplerError> {
    let all = cases();
    let known = all.iter().map(|c| c.name).collect::<Vec<_>>().join(", ");
    all.into_iter()
        .find(|c| c.name == name)
        .ok_or_else(|| CouplerError::UnknownCase { name: name.to_string(), known })
}

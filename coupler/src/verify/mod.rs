//! Verification and validation cases shared by `cosim verify` and the integration tests.
//!
//! Every case runs at two sizes: [`Size::Test`] (small, seconds, used by `cargo test`) and
//! [`Size::Full`] (the sizes the issues name, used by `cosim verify`). A case returns one
//! [`Check`] per metric; the JSON form of a check is the contract of `cosim verify --json`.

use serde::Serialize;

use crate::CouplerError;

pub mod channel;
pub mod comoving_sphere;
pub mod energy;
pub mod lattice_drop;
pub mod momentum;
pub mod neutral_sphere;
pub mod occupancy;
pub mod projection;
pub mod restitution;
pub mod rolling;
pub mod sgs;
pub mod stokes_layer;
pub mod taylor_green;
pub mod tencate;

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

impl Check {
    /// A check of `case` that passes when |value − reference| ≤ tolerance.
    pub fn within(
        case: &str,
        metric: String,
        value: f64,
        reference: f64,
        tolerance: f64,
        unit: &str,
        wall_s: f64,
    ) -> Check {
        Check {
            case: case.into(),
            metric,
            value,
            reference,
            tolerance,
            unit: unit.into(),
            pass: (value - reference).abs() <= tolerance,
            wall_s,
        }
    }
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
    vec![
        Case {
            name: "taylor-green",
            description: "3-D periodic Taylor-Green vortex: observed order of the velocity L2 error >= 1.9",
            run: taylor_green::run,
        },
        Case {
            name: "stokes-layer",
            description: "Stokes' second problem: amplitude/phase of u(y) within 1 %, wall shear leads by 45 deg",
            run: stokes_layer::run,
        },
        Case {
            name: "channel",
            description: "Laminar Poiseuille flow within 0.5 %; free-slip channel stays uniform",
            run: channel::run,
        },
        Case {
            name: "projection",
            description: "Divergence after projection at round-off (density ratios 1, 1.3, 3); Dodd-Ferrante and PCG vs a tight reference",
            run: projection::run,
        },
        Case {
            name: "sgs",
            description: "Smagorinsky eddy viscosity vs a hand-computed strain; under-resolved TGV Re 1600 stays bounded and decays",
            run: sgs::run,
        },
        Case {
            name: "restitution",
            description: "DEM normal impacts (sphere-sphere, sphere-wall, e = 0.3/0.6/0.9): restitution within 0.5 %, contact time within 1 % of the spring-dashpot formula",
            run: restitution::run,
        },
        Case {
            name: "rolling",
            description: "DEM sphere launched sliding on a frictional floor ends rolling at 5/7 v0 (within 0.5 %) at t = 2 v0/(7 mu g) (within 1 %)",
            run: rolling::run,
        },
        Case {
            name: "energy",
            description: "DEM dense periodic gas without damping or friction: relative energy drift below 1e-6 (1000 spheres, 1e5 steps at Full size)",
            run: energy::run,
        },
        Case {
            name: "lattice-drop",
            description: "DEM lattice column settling (physics of peers/liggghts/in.lattice_drop) against LIGGGHTS run in the same check: bed height and mean coordination within 2 %",
            run: lattice_drop::run,
        },
        Case {
            name: "occupancy",
            description: "sphere occupancy: Σ φ Δ³ within 0.5 % of the volume at D/Δ = 4, 8, 16; dragged-sphere force without grid-crossing jumps > 1 %",
            run: occupancy::run,
        },
        Case {
            name: "neutral-sphere",
            description: "neutrally buoyant sphere at rest in a quiescent closed box stays at rest: speed < 1e-6 m/s after 1 s",
            run: neutral_sphere::run,
        },
        Case {
            name: "comoving-sphere",
            description: "sphere moving with a uniform periodic flow stays with it (velocity, position, flow to 1e-9)",
            run: comoving_sphere::run,
        },
        Case {
            name: "momentum",
            description: "closed box, sphere in wall contact: eq. 8 handover = exchange momentum change, particle momentum = hydro + contact impulse, to round-off every step",
            run: momentum::run,
        },
        Case {
            name: "tencate-re1.5",
            description: "Ten Cate et al. 2002 settling sphere, Re 1.5: peak speed within 3 %, velocity history within 5 % RMS (D/Δ = 8, 12, 16)",
            run: tencate::run_re1_5,
        },
        Case {
            name: "tencate-re4.1",
            description: "Ten Cate et al. 2002 settling sphere, Re 4.1: peak speed within 3 %, velocity history within 5 % RMS (D/Δ = 8, 12, 16)",
            run: tencate::run_re4_1,
        },
    ]
}

/// Looks up a case by name.
pub fn find(name: &str) -> Result<Case, CouplerError> {
    let all = cases();
    let known = all.iter().map(|c| c.name).collect::<Vec<_>>().join(", ");
    all.into_iter()
        .find(|c| c.name == name)
        .ok_or_else(|| CouplerError::UnknownCase { name: name.to_string(), known })
}

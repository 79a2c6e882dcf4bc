//! Soft-sphere discrete element method on parry3d contact geometry, with sub-stepping.
//!
//! The crate knows nothing of the fluid: it takes an external force and torque per particle,
//! held fixed across its sub-steps. Vertical is whatever the caller says (the project uses y);
//! gravity is always explicit ([`Gravity::Off`] for coupled runs, whose submerged weight comes
//! from the fluid; [`Gravity::On`] for dry runs such as bed generation).
//!
//! # API (the signatures other crates use)
//!
//! ```text
//! // State (caller-owned; struct of arrays; ids stable; contact history inside):
//! Particles::new() -> Particles
//! Particles::push_ball(&mut self, id: u64, class: u16, position_m: Vec3, radius_m: f64,
//!                      density_kg_m3: f64) -> Result<usize, DemError>
//! Particles::push_convex(&mut self, id, class, shape: ShapeHandle, position_m, orientation: Quat,
//!                        density_kg_m3) -> Result<usize, DemError>   // shape from p.shapes.add(ConvexShape::cuboid(..)?)
//! fields: id, class, shape, radius_m, mass_kg, inertia_kg_m2, position_m, velocity_m_s,
//!         omega_rad_s, orientation (Vec<..> each), shapes, contacts
//!
//! // Domain and law:
//! World::new(min_m: Vec3, max_m: Vec3, periodic: [bool; 3], gravity: Gravity) -> Result<World, DemError>
//! World::closed_box(min_m, max_m, gravity) -> Result<World, DemError>
//! World::with_wall(self, Wall::new(name, point_m, inward_normal)?) -> World
//! Gravity::Off | Gravity::On { acceleration_m_s2 } | Gravity::earth_minus_y()
//! ContactLaw::absolute(k_n, k_t, c_n, c_t, mu) / ContactLaw::from_restitution(k_n, e, mu, kt_over_kn)?
//! ContactLaw::default()   // the LIGGGHTS peer law of peers/liggghts/
//!
//! // Solver (scratch only):
//! DemParams { skin_m: Option<f64>, courant: f64 (30), second_order_damping: bool (true),
//!             coulomb_spring_only: bool (false) }                    // Default
//! Dem::new(world: World, law: ContactLaw, params: DemParams) -> Result<Dem, DemError>
//! Dem::stable_step(&self, &Particles) -> StableStep { contact_time_s, tangential_time_s, dt_s }
//! Dem::sub_steps_for(&self, &Particles, dt_total_s: f64) -> usize   // ceil(dt / dt_stable)
//! Dem::advance(&mut self, &mut Particles, ext_force_n: &[Vec3], ext_torque_n_m: &[Vec3],
//!              dt_total_s: f64, n_sub: usize) -> Result<AdvanceReport, DemError>  // empty slice = no load
//!
//! Dem::elastic_energy_j(&self, &Particles) -> f64;  Dem::max_penetration_m(&self, &Particles) -> f64
//! Particles::retain(&mut self, keep: impl Fn(usize) -> bool) -> Vec<u64>   // removed ids
//! Particles::sort_spatially(&mut self, min_m: &Vec3, cell_m: f64)        // ids unchanged
//!
//! // Beds (dem::bed):
//! SizeClass { diameter_m, count, density_kg_m3 }
//! BedSpec { classes, region_min_m, region_max_m, seed, max_attempts }      // Default: seed mixture
//! insert_random(&BedSpec, &World) -> Result<Particles, DemError>
//! settle(&mut Particles, &World, &ContactLaw, &SettleParams,
//!        progress: &mut dyn FnMut(SettleProgress)) -> Result<SettleReport, DemError>
//! SettleParams { ke_threshold_j_per_kg, max_time_s, check_every_s, dt_s, dem }
//! stats(&Particles, &World, up: &Vec3) -> Result<BedStats, DemError>
//! save(&Particles, &Path) -> Result<(), DemError>;  load(&Path) -> Result<Particles, DemError>
//! load_checked(&Path, &World, max_overlap_m) -> Result<Particles, DemError>
//! ```
//!
//! # Method
//!
//! Velocity Verlet as LIGGGHTS `nve/sphere` (half kick, drift, forces, half kick; damping
//! uses the half-step velocity); rotation by Euler's equations in the body frame (isotropic
//! for balls) and a normalised first-order quaternion update. Contacts from a Verlet list
//! (cell-list build, skin, rebuild when a particle moved more than skin/2) with tangential
//! history merged across rebuilds. Balls under the linear law read one packed record per
//! particle, eight pairs at a time on AVX2 (bitwise the scalar kernel's results), and their
//! forces are summed per particle straight away in pair order: on one thread by one loop, on
//! more by contiguous particle segments that first take the pairs crossing in from earlier
//! segments, each of which then closes the sub-step of its own particles in the same task (one
//! fork-join per sub-step). Other laws and shapes compute each pair once, into a buffer
//! gathered per particle in that same order on more threads. Results are bitwise identical for
//! any number of rayon threads. The closing half kick of a sub-step and the next one's opening
//! kick and drift are one pass. By default the dashpot sees a predicted full-step velocity and the jump of
//! a linear contact at δ = 0 is weighted by the fraction of the step in contact (second-order
//! restitution, third-order energy error per contact event); `DemParams { second_order_damping:
//! false, coulomb_spring_only: true, .. }` reproduces LIGGGHTS' discrete model. Convex shapes:
//! parry3d contact query between particles (one contact point), every penetrating vertex a
//! spring on walls. The LIGGGHTS peer (inputs, runner, dump reader) is [`liggghts`].

pub mod bed;
pub mod contact;
pub mod convert;
pub mod error;
mod forces;
mod lanes;
pub mod liggghts;
pub mod neighbor;
pub mod particles;
mod segments;
pub mod shape;
pub mod solver;
pub mod world;

pub use contact::{ContactLaw, Damping, NormalModel, StableStep};
pub use error::DemError;
pub use neighbor::ContactHistory;
pub use particles::{Particles, Quat, Vec3};
pub use shape::{ConvexShape, ShapeHandle, ShapeTable};
pub use solver::{AdvanceReport, Dem, DemParams};
pub use world::{Gravity, Wall, World};

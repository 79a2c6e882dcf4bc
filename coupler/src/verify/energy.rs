//! Verification `energy`: with no damping and no friction, a dense periodic gas of spheres
//! conserves kinetic + elastic energy; the relative drift over the run is below 1e-6.
//!
//! Reference: the linear spring contact without dashpot and friction is conservative, and
//! velocity Verlet is symplectic, so the energy error stays bounded (no secular drift). The
//! drift is measured as the change between the mean energy of the first and last tenths of the
//! run (which removes the bounded O(Δt²) oscillation while contacts are open); the largest
//! instantaneous excursion is reported next to it. Sub-step t_c/200 (C = 200): the onset and
//! release quadrature of the crate makes the event error third order; measured here, the drift
//! is 1.4e-5 at C = 50 and 6.5e-8 at C = 100 (250 spheres × 2e4 steps), and 2.2e-6 at C = 100
//! for 1000 spheres × 1e5 steps (which cover 4× more contact events), hence C = 200.

use std::time::Instant;

use dem::bed::{BedSpec, SizeClass, insert_random};
use dem::{ContactLaw, Dem, DemParams, Gravity, Vec3, World};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "energy";

/// Runs the case: Full 1000 spheres for 1e5 steps; Test 250 spheres for 2e4 steps.
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let t0 = Instant::now();
    let (n, steps, courant) = match size {
        Size::Test => (250usize, 20_000usize, 200.0),
        Size::Full => (1000, 100_000, 200.0),
    };
    // Solid fraction 0.3: box edge from the particle volume.
    let d = 0.005;
    let vol = n as f64 * std::f64::consts::PI / 6.0 * d * d * d;
    let l = (vol / 0.3).cbrt();
    let world = World::new(Vec3::zeros(), Vec3::repeat(l), [true; 3], Gravity::Off)?;
    let spec = BedSpec {
        classes: vec![SizeClass { diameter_m: d, count: n, density_kg_m3: 1318.0 }],
        region_min_m: Vec3::zeros(),
        region_max_m: Vec3::repeat(l),
        seed: 11,
        max_attempts: 100_000,
    };
    let mut p = insert_random(&spec, &world)?;
    let mut state = 5u64;
    let mut uniform = move || {
        // splitmix64: a fixed, seeded sequence of velocities.
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut mean = Vec3::zeros();
    for v in p.velocity_m_s.iter_mut() {
        *v = Vec3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5) * 0.4;
        mean += *v;
    }
    mean /= n as f64;
    for v in p.velocity_m_s.iter_mut() {
        *v -= mean;
    }
    let law = ContactLaw::absolute(1000.0, 0.0, 0.0, 0.0, 0.0);
    let mut dem = Dem::new(world, law, DemParams { courant, ..Default::default() })?;
    let dt = dem.stable_step(&p).dt_s;
    let energy = |dem: &Dem, p: &dem::Particles| p.kinetic_energy_j() + dem.elastic_energy_j(p);
    // First call builds the neighbour list and forces.
    dem.advance(&mut p, &[], &[], dt, 1)?;
    let e0 = energy(&dem, &p);
    let every = 10;
    let mut series = Vec::with_capacity(steps / every + 1);
    let mut contacts = 0usize;
    for _ in 0..steps / every {
        let rep = dem.advance(&mut p, &[], &[], dt * every as f64, every)?;
        contacts = contacts.max(rep.contacts);
        series.push(energy(&dem, &p));
    }
    let k = (series.len() / 10).max(1);
    let head = series[..k].iter().sum::<f64>() / k as f64;
    let tail = series[series.len() - k..].iter().sum::<f64>() / k as f64;
    let drift = (tail - head).abs() / e0;
    let excursion = series.iter().map(|e| (e - e0).abs()).fold(0.0, f64::max) / e0;
    let wall_s = t0.elapsed().as_secs_f64();
    Ok(vec![
        Check {
            case: CASE.into(),
            metric: format!("relative energy drift, {n} spheres, {steps} steps, C={courant}"),
            value: drift,
            reference: 0.0,
            tolerance: 1e-6,
            unit: "-".into(),
            pass: drift < 1e-6,
            wall_s,
        },
        Check {
            case: CASE.into(),
            metric: format!(
                "largest relative energy excursion (bounded O(dt^2) oscillation), C={courant}"
            ),
            value: excursion,
            reference: 0.0,
            tolerance: 1e-4,
            unit: "-".into(),
            pass: excursion < 1e-4,
            wall_s,
        },
        Check {
            case: CASE.into(),
            metric: "most simultaneous contacts (the gas is dense: must be > 1 % of particles)"
                .into(),
            value: contacts as f64,
            reference: 0.0,
            tolerance: n as f64,
            unit: "contacts".into(),
            pass: contacts * 100 > n,
            wall_s,
        },
    ])
}

//! Scene → `dem` crate parameters: the contact law, the world (periodic axes, a plane wall on
//! every non-periodic face, gravity stated explicitly), the bed specification and particles.

use nalgebra::Vector3;

use super::types::{Bed, ContactModel, Scene};
use crate::CouplerError;

/// The scene's contact law as a `dem` law (restitution-based damping, per pair).
pub fn contact_law(s: &Scene) -> Result<dem::ContactLaw, CouplerError> {
    let l = &s.dem;
    let mut law = match l.model {
        ContactModel::Linear => dem::ContactLaw::from_restitution(
            l.normal_stiffness_n_m,
            l.restitution,
            l.friction,
            l.tangential_stiffness_ratio,
        )?,
        ContactModel::Hertz => dem::ContactLaw {
            normal: dem::NormalModel::Hertz {
                youngs_modulus_pa: l.young_modulus_pa.unwrap_or(0.0),
                poisson_ratio: l.poisson_ratio.unwrap_or(0.0),
                reference_speed_m_s: l.hertz_reference_speed_m_s,
            },
            damping: dem::Damping::Restitution { e: l.restitution },
            friction: l.friction,
            ..dem::ContactLaw::default()
        },
    };
    law.rolling_friction = l.rolling_friction;
    law.validate("dem")?;
    Ok(law)
}

/// Whether the DEM side applies gravity: only a dry scene does. A coupled DEM gets the
/// submerged weight through the fluid's (ρ̄ − ρ)g term and must not add gravity again
/// (DESIGN §3 "Gravity").
pub fn dem_gravity(s: &Scene, dry: bool) -> dem::Gravity {
    let g = s.forcing.gravity_m_s2;
    if dry && (s.physics.gravity || s.particles.bed.is_some()) {
        dem::Gravity::On { acceleration_m_s2: Vector3::new(g[0], g[1], g[2]) }
    } else {
        dem::Gravity::Off
    }
}

/// The DEM world of a scene: the fluid domain `[0, n·Δ]`, periodic axes as in the scene, a
/// plane wall on each non-periodic face (no-slip and free-slip faces alike are DEM walls).
/// `dry` selects full gravity (bed generation) or none (coupled run).
pub fn world(s: &Scene, dry: bool) -> Result<dem::World, CouplerError> {
    let dx = s.domain.cell_size_m;
    let max = s.domain.cells.map(|n| n as f64 * dx);
    let b = &s.domain.boundary;
    let periodic = [b.is_periodic(0), b.is_periodic(1), b.is_periodic(2)];
    let mut w = dem::World::new(
        Vector3::zeros(),
        Vector3::new(max[0], max[1], max[2]),
        periodic,
        dem_gravity(s, dry),
    )?;
    const AXES: [&str; 3] = ["x", "y", "z"];
    for a in 0..3 {
        if periodic[a] {
            continue;
        }
        let mut n = Vector3::zeros();
        n[a] = 1.0;
        let mut hi = Vector3::zeros();
        hi[a] = max[a];
        w = w
            .with_wall(dem::Wall::new(&format!("{}_min", AXES[a]), Vector3::zeros(), n)?)
            .with_wall(dem::Wall::new(&format!("{}_max", AXES[a]), hi, -n)?);
    }
    Ok(w)
}

/// The bed specification of a generated bed.
pub fn bed_spec(bed: &Bed) -> dem::bed::BedSpec {
    dem::bed::BedSpec {
        classes: bed
            .classes
            .iter()
            .map(|c| dem::bed::SizeClass {
                diameter_m: c.diameter_m,
                count: c.count as usize,
                density_kg_m3: c.density_kg_m3,
            })
            .collect(),
        region_min_m: Vector3::from(bed.region_min_m),
        region_max_m: Vector3::from(bed.region_max_m),
        seed: bed.seed,
        ..dem::bed::BedSpec::default()
    }
}

/// The settling parameters of a generated bed, with the scene's sub-step safety factor.
pub fn settle_params(s: &Scene, bed: &Bed) -> dem::bed::SettleParams {
    dem::bed::SettleParams {
        ke_threshold_j_per_kg: bed.settle.ke_threshold_j_per_kg,
        max_time_s: bed.settle.max_time_s,
        dem: dem::DemParams { courant: s.coupling.substep_safety_factor, ..Default::default() },
        ..Default::default()
    }
}

/// The explicit particle list as `dem` particles (spheres; class = index of the distinct
/// (diameter, density) pair in order of first appearance).
pub fn list_particles(s: &Scene) -> Result<dem::Particles, CouplerError> {
    let mut p = dem::Particles::new();
    let mut kinds: Vec<(u64, u64)> = Vec::new();
    for q in s.particles.list.iter().flatten() {
        let key = (q.diameter_m.to_bits(), q.density_kg_m3.to_bits());
        let class = match kinds.iter().position(|k| *k == key) {
            Some(i) => i,
            None => {
                kinds.push(key);
                kinds.len() - 1
            }
        };
        let k = p.push_ball(
            q.id as u64,
            class as u16,
            Vector3::from(q.position_m),
            q.diameter_m / 2.0,
            q.density_kg_m3,
        )?;
        p.velocity_m_s[k] = Vector3::from(q.velocity_m_s);
        p.omega_rad_s[k] = Vector3::from(q.angular_velocity_rad_s);
    }
    Ok(p)
}

//! Shared set-up of the seed-bed benchmark (`benches/seed_bed.rs`) and its profiling driver
//! (`examples/seed_bed_steps.rs`): the world, parameters and settled beds of `in.seed_bed`.

#![allow(dead_code)]

use std::path::PathBuf;
use std::time::Instant;

use dem::bed::{self, BedSpec, SizeClass};
use dem::{ContactLaw, Dem, DemError, DemParams, Gravity, Particles, Vec3, Wall, World};

/// Sub-step of `in.seed_bed` (`timestep 0.000015`), s.
pub const DT: f64 = 1.5e-5;
/// Height of the box of `in.seed_bed` (its vertical is our y), m.
pub const HEIGHT: f64 = 0.4;

/// The `in.seed_bed` domain: periodic in x and z, a frictional floor at y = 0, gravity −y.
pub fn world(box_x: f64, box_z: f64) -> Result<World, DemError> {
    Ok(World::new(
        Vec3::zeros(),
        Vec3::new(box_x, HEIGHT, box_z),
        [true, false, true],
        Gravity::earth_minus_y(),
    )?
    .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0))?))
}

/// Solver parameters of the benchmark: the LIGGGHTS skin of 1 mm, defaults otherwise.
pub fn params() -> DemParams {
    DemParams { skin_m: Some(0.001), ..Default::default() }
}

/// Where settled beds are cached: `$CARGO_TARGET_DIR/dem-bench` (or `target/dem-bench`).
pub fn cache_dir() -> PathBuf {
    let t = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("target"));
    t.join("dem-bench")
}

/// A settled bed of `scale` × 900 particles in a (0.1·√(scale/10))² column.
pub fn settled_bed(scale: usize) -> Result<(Particles, World), DemError> {
    let side = 0.1 * (scale as f64 / 10.0).sqrt();
    let w = world(side, side)?;
    let path = cache_dir().join(format!("seed_bed_{}.csv", 900 * scale));
    if let Ok(p) = bed::load(&path) {
        return Ok((p, w));
    }
    std::fs::create_dir_all(cache_dir()).map_err(|e| DemError::BedFile {
        path: cache_dir().display().to_string(),
        reason: e.to_string(),
    })?;
    let spec = BedSpec {
        classes: vec![
            SizeClass { diameter_m: 0.005, count: 770 * scale, density_kg_m3: 1318.0 },
            SizeClass { diameter_m: 0.010, count: 103 * scale, density_kg_m3: 1318.0 },
            SizeClass { diameter_m: 0.015, count: 27 * scale, density_kg_m3: 1318.0 },
        ],
        region_min_m: Vec3::new(0.0, 0.002, 0.0),
        region_max_m: Vec3::new(side, 0.39, side),
        seed: 32452867,
        max_attempts: 100_000,
    };
    let t0 = Instant::now();
    let mut p = bed::insert_random(&spec, &w)?;
    let mut dem = Dem::new(w.clone(), ContactLaw::default(), params())?;
    for k in 0..60 {
        dem.advance(&mut p, &[], &[], DT * 1000.0, 1000)?;
        if k % 10 == 9 {
            p.sort_spatially(&w.min_m, 0.016);
            eprintln!(
                "  settling {} particles: {} steps, KE {:.3e} J ({:.0} s)",
                p.len(),
                (k + 1) * 1000,
                p.kinetic_energy_j(),
                t0.elapsed().as_secs_f64()
            );
        }
    }
    bed::save(&p, &path)?;
    Ok((p, w))
}

/// The 9000 bed tiled `n` times along x.
pub fn tiled(p: &Particles, w: &World, n: usize) -> Result<(Particles, World), DemError> {
    let lx = w.extent_m().x;
    let mut q = Particles::new();
    for t in 0..n {
        for i in 0..p.len() {
            let x = p.position_m[i] + Vec3::new(t as f64 * lx, 0.0, 0.0);
            let rho = p.mass_kg[i] / (4.0 / 3.0 * std::f64::consts::PI * p.radius_m[i].powi(3));
            let k = q.push_ball((t * p.len() + i) as u64, p.class[i], x, p.radius_m[i], rho)?;
            q.velocity_m_s[k] = p.velocity_m_s[i];
            q.omega_rad_s[k] = p.omega_rad_s[i];
        }
    }
    let w2 = world(lx * n as f64, w.extent_m().z)?;
    q.sort_spatially(&w2.min_m, 0.016);
    Ok((q, w2))
}

/// The bed of `n` particles (900, 9000 or 90 000) and its world.
pub fn bed_of_size(n: usize) -> Result<(Particles, World), DemError> {
    match n {
        900 => settled_bed(1),
        9000 => settled_bed(10),
        90_000 => {
            let (p, w) = settled_bed(10)?;
            tiled(&p, &w, 10)
        }
        other => Err(DemError::InvalidParameter {
            field: "bench size".into(),
            value: other.to_string(),
            allowed: "900, 9000 or 90000".into(),
            reason: "only the seed-bed sizes of in.seed_bed are set up".into(),
        }),
    }
}

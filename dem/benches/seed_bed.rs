//! Benchmark: the settled seed-mixture bed of `peers/liggghts/in.seed_bed` (900, 9000 and
//! 90 000 spheres) in this crate on 1 and 2 threads and, in the same run, LIGGGHTS 3.8 on the
//! same bed (1 process and `mpirun -np 2`); prints particle-sub-steps per second and ratios.
//!
//! Same physics as `in.seed_bed`: k_n = 1000, k_t = 823.5 N/m, c_n = 0.08951, c_t = 0.08123
//! N s/m, μ = 0.4, Δt = 15 µs, gravity 9.81 m/s², periodic sides, a frictional floor, skin
//! 1 mm, density 1318 kg/m³, diameters 5/10/15 mm in number ratio 770:103:27. The bed is
//! inserted at random and settled for 60 000 steps (as the LIGGGHTS input does) by this crate,
//! cached under `$CARGO_TARGET_DIR/dem-bench/` (delete to regenerate), and handed to LIGGGHTS as
//! a data file, so both codes time the same particles. 90 000 = the 9000 bed tiled 10× along x
//! (exact for a periodic bed).
//!
//! `DEM_BENCH_QUICK=1` (default): 1000 timed steps per run; `DEM_BENCH_QUICK=0`: 10 000 (the
//! input's count). `DEM_BENCH_SIZES=900,9000` picks sizes. `DEM_BENCH_NO_PEER=1` skips LIGGGHTS.

use std::path::PathBuf;
use std::time::Instant;

use dem::bed::{self, BedSpec, SizeClass};
use dem::{ContactLaw, Dem, DemError, DemParams, Gravity, Particles, Vec3, Wall, World};

const DT: f64 = 1.5e-5;
const HEIGHT: f64 = 0.4;

fn world(box_x: f64, box_z: f64) -> Result<World, DemError> {
    Ok(World::new(
        Vec3::zeros(),
        Vec3::new(box_x, HEIGHT, box_z),
        [true, false, true],
        Gravity::earth_minus_y(),
    )?
    .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0))?))
}

fn params() -> DemParams {
    DemParams { skin_m: Some(0.001), ..Default::default() }
}

fn cache_dir() -> PathBuf {
    let t = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("target"));
    t.join("dem-bench")
}

/// A settled bed of `scale` × 900 particles in a (0.1·√(scale/10))² column.
fn settled_bed(scale: usize) -> Result<(Particles, World), DemError> {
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
fn tiled(p: &Particles, w: &World, n: usize) -> Result<(Particles, World), DemError> {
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

/// Particle-sub-steps per second of this crate on `threads` threads.
fn time_ours(
    p: &Particles,
    w: &World,
    threads: usize,
    steps: usize,
) -> Result<(f64, f64), DemError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| DemError::Peer { reason: e.to_string() })?;
    pool.install(|| {
        let mut q = p.clone();
        let mut dem = Dem::new(w.clone(), ContactLaw::default(), params())?;
        dem.advance(&mut q, &[], &[], DT * 200.0, 200)?; // warm-up: lists, history, caches
        let t0 = Instant::now();
        dem.advance(&mut q, &[], &[], DT * steps as f64, steps)?;
        let s = t0.elapsed().as_secs_f64();
        Ok((q.len() as f64 * steps as f64 / s, q.contacts.pair_count() as f64 / q.len() as f64))
    })
}

fn time_peer(
    p: &Particles,
    w: &World,
    procs: usize,
    steps: usize,
    tag: &str,
) -> Result<f64, DemError> {
    let dir = cache_dir().join(format!("liggghts-{tag}-{procs}"));
    std::fs::create_dir_all(&dir).map_err(|e| DemError::Peer { reason: e.to_string() })?;
    dem::liggghts::write_data(p, &w.min_m, &w.max_m, &dir.join("bed.data"))?;
    let input = dem::liggghts::seed_bed_timing_input("bed.data", steps as u64)?;
    let (loops, _) = dem::liggghts::run(&input, &dir, procs)?;
    let last = loops.last().ok_or_else(|| DemError::Peer {
        reason: "no 'Loop time' line in the LIGGGHTS output".into(),
    })?;
    Ok(last.particle_steps_per_s())
}

fn main() -> Result<(), DemError> {
    let quick = std::env::var("DEM_BENCH_QUICK").map(|v| v != "0").unwrap_or(true);
    let steps = if quick { 1000 } else { 10_000 };
    let peer = std::env::var("DEM_BENCH_NO_PEER").is_err();
    let sizes: Vec<usize> = std::env::var("DEM_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![900, 9000, 90_000]);
    if peer {
        dem::liggghts::find_binary()?;
    }
    println!(
        "machine: {} logical CPUs; timed steps per run: {steps}; dt = {DT} s",
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0)
    );
    println!(
        "{:>7} {:>6} | {:>10} {:>10} {:>6} | {:>10} {:>10} {:>6} | {:>8}",
        "N", "pairs/N", "ours 1T", "LIG 1P", "ratio", "ours 2T", "LIG 2P", "ratio", "ns/p-s 1T"
    );
    let mut base_cost = None;
    for &n in &sizes {
        let (p, w) = match n {
            900 => settled_bed(1)?,
            9000 => settled_bed(10)?,
            90_000 => {
                let (p, w) = settled_bed(10)?;
                tiled(&p, &w, 10)?
            }
            other => {
                eprintln!("size {other} not supported (900, 9000, 90000)");
                continue;
            }
        };
        let (o1, ppn) = time_ours(&p, &w, 1, steps)?;
        let (o2, _) = time_ours(&p, &w, 2, steps)?;
        let (l1, l2) = if peer {
            (
                time_peer(&p, &w, 1, steps, &n.to_string())?,
                time_peer(&p, &w, 2, steps, &n.to_string())?,
            )
        } else {
            (f64::NAN, f64::NAN)
        };
        let cost = 1e9 / o1;
        base_cost.get_or_insert(cost);
        println!(
            "{:>7} {:>6.2} | {:>9.2}M {:>9.2}M {:>6.2} | {:>9.2}M {:>9.2}M {:>6.2} | {:>8.1}",
            p.len(),
            ppn,
            o1 / 1e6,
            l1 / 1e6,
            o1 / l1,
            o2 / 1e6,
            l2 / 1e6,
            o2 / l2,
            cost
        );
    }
    println!(
        "(M = million particle-sub-steps per second; ratio = ours / LIGGGHTS; ns/p-s = ns per particle-sub-step)"
    );
    Ok(())
}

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

mod setup;

use std::time::Instant;

use dem::{ContactLaw, Dem, DemError, Particles, World};
use setup::{DT, bed_of_size, cache_dir, params};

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
        let (p, w) = bed_of_size(n)?;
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

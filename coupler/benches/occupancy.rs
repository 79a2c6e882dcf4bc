//! Benchmark of the sphere occupancy (`occupancy::compute_with`) on the particle set of the
//! quick scene: the seeded random bed of `sheet-flow-quick` (216 spheres, 185 × 5 mm, 25 × 10
//! mm, 6 × 15 mm) on its grid (48 × 48 × 32 cells of 1.25 mm, periodic x and z, walls y).
//! Reports ms per call with 1 and 2 rayon threads and, in the same run, the serial reference
//! quadrature (`occupancy::compute_reference`, the implementation before the closed form),
//! and checks the outputs: bitwise equal across thread counts, the same entries in the same
//! order as the reference, fractions within the reference's quadrature error.
//!
//! Run: `cargo bench -p coupler --bench occupancy` (timings are for this machine only).
//! The bed is the scene's random insertion before settling: a particle's occupancy cost
//! depends only on its radius and sub-cell position, not on its neighbours.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Counts heap allocations, to show that `compute_with` does not allocate once warmed up.
struct CountingAlloc;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call unchanged to the system allocator. The only unsafe code of
// the benchmark (a global allocator cannot be written without it); nothing in the library.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

use coupler::occupancy::{self, Body, Occupancy, OccupancyParams, OccupancyScratch};

/// CPU time of this process so far (all threads, user + system), s, from /proc/self/stat in
/// clock ticks of 10 ms (Linux); `None` elsewhere. Unlike wall time it does not grow when
/// other jobs share the cores.
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn main() -> anyhow::Result<()> {
    let (grid, centres, radii) = common::quick_bed()?;
    let bodies: Vec<Body> = radii.iter().map(|&r| Body::Sphere { radius_m: r }).collect();
    occupancy::validate_bodies(&grid, &centres, &bodies)?;
    let params = OccupancyParams::default();
    let n = centres.len();
    let particle = |k: usize| (centres[k], bodies[k]);
    println!(
        "occupancy bench: {n} spheres, grid {:?} x {} m, periodic {:?}",
        grid.n, grid.spacing_m, grid.periodic
    );

    let mut reference = Occupancy::default();
    let calls_ref = 3;
    let cpu0 = process_cpu_s();
    let t0 = Instant::now();
    for _ in 0..calls_ref {
        occupancy::compute_reference(&grid, &params, n, particle, &mut reference);
    }
    let ms_ref = t0.elapsed().as_secs_f64() * 1e3 / calls_ref as f64;
    let cpu_ref = cpu0.zip(process_cpu_s()).map(|(a, b)| (b - a) * 1e3 / calls_ref as f64);
    let entries: Vec<usize> = reference.at.iter().map(|s| s.len()).collect();
    println!(
        "reference (serial quadrature): {ms_ref:.1} ms per call (CPU {}); entries per location \
         {entries:?}",
        cpu_ref.map_or("n/a".to_string(), |c| format!("{c:.1} ms"))
    );

    let mut outs = Vec::new();
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
        let mut scratch = OccupancyScratch::default();
        let mut out = Occupancy::default();
        let calls = 200;
        let (mean, best, cpu, allocs) = pool.install(|| {
            for _ in 0..5 {
                occupancy::compute_with(&grid, &params, n, particle, &mut scratch, &mut out);
            }
            let mut best = f64::INFINITY;
            let cpu0 = process_cpu_s();
            let a0 = ALLOCATIONS.load(Ordering::Relaxed);
            let t0 = Instant::now();
            for _ in 0..calls {
                let t = Instant::now();
                occupancy::compute_with(&grid, &params, n, particle, &mut scratch, &mut out);
                best = best.min(t.elapsed().as_secs_f64());
            }
            let wall = t0.elapsed().as_secs_f64() / calls as f64;
            let allocs = ALLOCATIONS.load(Ordering::Relaxed) - a0;
            let cpu = cpu0.zip(process_cpu_s()).map(|(a, b)| (b - a) / calls as f64);
            (wall, best, cpu, allocs)
        });
        println!(
            "closed form, {threads} thread(s): {:.2} ms per call (mean of {calls}; best {:.2} ms; \
             CPU {} per call, all threads); {:.1}x the reference in wall time{}; {allocs} heap \
             allocations in the {calls} calls",
            mean * 1e3,
            best * 1e3,
            cpu.map_or("n/a".to_string(), |c| format!("{:.2} ms", c * 1e3)),
            ms_ref / (mean * 1e3),
            cpu_ref
                .zip(cpu)
                .map_or(String::new(), |(r, c)| format!(", {:.1}x in CPU time", r / (c * 1e3)))
        );
        outs.push(out);
    }

    let bitwise = outs[0] == outs[1];
    let mut same_entries = true;
    let mut max_diff = 0.0f64;
    for (f, r) in outs[0].at.iter().zip(&reference.at) {
        same_entries &= f.particle == r.particle && f.cell == r.cell;
        if f.len() == r.len() {
            for (a, b) in f.fraction.iter().zip(&r.fraction) {
                max_diff = max_diff.max((a - b).abs());
            }
        }
    }
    println!(
        "check: 1 vs 2 threads bitwise equal: {bitwise}; same entries and order as the \
         reference: {same_entries}; max |phi - phi_reference| = {max_diff:.1e} (the \
         reference's own quadrature error is up to ~3e-6)"
    );
    if !(bitwise && same_entries && max_diff < 1e-5) {
        anyhow::bail!("occupancy outputs disagree (see above)");
    }
    Ok(())
}

//! Fluid benchmark: ns per cell per pressure projection (RK3 step / 3; AB2 step / 1) and the
//! Poisson share, for sheet-flow and closed-box boundaries, constant and variable density, 1 and 2 threads;
//! plus a STREAM-like triad and the ratio of the measured cost to the bandwidth floor.
//!
//! Run: `cargo bench -p fluid` (64³, 128³, 256×128×256) or `FLUID_BENCH_QUICK=1 cargo bench -p
//! fluid` (32³, 64³). The wall time per cell is the median over the timed steps (the mean is
//! printed beside it): one stalled step on a shared VM moves a mean of a few steps by 25 %.
//! Bandwidth floor: each RK3 stage must at least read u, v, w, ρ̄, F and H_prev and write u, v,
//! w, H and p once: 17 doubles = 136 bytes per cell (the Poisson transposes and FFT passes come
//! on top).
//!
//! Filters for quick comparisons: `FLUID_BENCH_SIZES=128x128x128,64x64x64`,
//! `FLUID_BENCH_THREADS=2`, `FLUID_BENCH_CASES="sheet flow constant,closed box variable"`;
//! `FLUID_BENCH_SGS=1` turns Smagorinsky (+ van Driest at a no-slip y wall) on;
//! `FLUID_BENCH_INTEGRATOR=ab2` times AB2 steps (one projection each; the printed floor is the
//! RK3 stage's, and an AB2 step moves the history's 48 bytes/cell on top of it);
//! `FLUID_BENCH_HASH=1` prints an FNV-1a hash of the final state's bits per case (two builds
//! with equal hashes produced bitwise identical results).

use std::time::Instant;

use fluid::{Boundaries, FaceField, FluidParams, FluidSolver, FluidState, Grid, Integrator};
use rayon::prelude::*;

const FLOOR_BYTES_PER_CELL: f64 = 136.0;

fn triad_gb_s(threads: usize, n: usize) -> f64 {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    pool.install(|| {
        let mut a = vec![0.0_f64; n];
        let b = vec![1.0_f64; n];
        let c = vec![2.0_f64; n];
        let mut best = f64::INFINITY;
        for rep in 0..5 {
            let s = 1.0 + rep as f64 * 1e-3;
            let t = Instant::now();
            a.par_chunks_mut(1 << 16)
                .zip(b.par_chunks(1 << 16).zip(c.par_chunks(1 << 16)))
                .for_each(|(a, (b, c))| {
                    for i in 0..a.len() {
                        a[i] = b[i] + s * c[i];
                    }
                });
            best = best.min(t.elapsed().as_secs_f64());
        }
        std::hint::black_box(&a);
        24.0 * n as f64 / best / 1e9
    })
}

/// CPU time (user + system, all threads) of this process, s, from /proc/self/stat (Linux; clock
/// ticks of 1/100 s). `None` where unavailable.
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

struct Result {
    /// Median over the timed steps of the wall time per cell per projection, ns (robust to the
    /// sporadic stalls of a shared VM; the verdicts use it).
    ns_per_cell_projection: f64,
    /// Mean over the timed steps, ns.
    mean_ns_per_cell_projection: f64,
    /// CPU time of all threads per cell per projection, ns (robust to other load).
    cpu_ns_per_cell_projection: f64,
    poisson_share: f64,
    /// Shares of momentum, pressure (incl. Poisson), diagnostics.
    shares: [f64; 3],
}

fn bench(
    n: [usize; 3],
    bounds: Boundaries,
    variable: bool,
    threads: usize,
    steps: usize,
) -> Result {
    let grid = Grid::new(n, 1e-3, [0.0; 3]).expect("grid");
    // FLUID_BENCH_SGS=1: Smagorinsky with van Driest damping on (the production scenes' model).
    let smagorinsky = std::env::var("FLUID_BENCH_SGS").is_ok().then_some(fluid::Smagorinsky {
        cs: 0.1,
        van_driest: bounds.low[1] == fluid::BoundaryKind::NoSlip,
        ..fluid::Smagorinsky::default()
    });
    let mut params = FluidParams { threads, smagorinsky, ..FluidParams::default() };
    let integrator = integrator();
    if integrator == Integrator::Ab2 {
        (params.integrator, params.cfl) = (integrator, 0.3);
        params.viscous_number = integrator.viscous_number();
    }
    let mut solver = FluidSolver::new(grid, bounds, params).expect("solver");
    let mut state = FluidState::at_rest(&grid, 1000.0);
    let l = grid.extent_m();
    state.velocity_m_s.set_from(&grid, |a, x| {
        let (sx, sy, sz) = (
            (2.0 * std::f64::consts::PI * x[0] / l[0]).sin(),
            (std::f64::consts::PI * x[1] / l[1]).sin(),
            (2.0 * std::f64::consts::PI * x[2] / l[2]).cos(),
        );
        0.01 * match a.index() {
            0 => sx * sy * sz,
            1 => sy * sz * sz,
            _ => sx * sx * sy,
        }
    });
    if variable {
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let c = grid.cell_centre_m(i, j, k);
                    let r2: f64 = (0..3).map(|a| (c[a] - 0.5 * l[a]).powi(2)).sum();
                    if r2 < (0.2 * l[1]).powi(2) {
                        state.density_kg_m3[grid.index(i, j, k)] = 1318.0;
                    }
                }
            }
        }
    }
    let force = FaceField::zeros(&grid);
    let dt = 0.5 * solver.stable_dt(&state);
    solver.step(&mut state, &force, dt).expect("warm-up step");
    let (mut total, mut poisson) = (0.0, 0.0);
    let mut shares = [0.0; 3];
    let mut per_step = Vec::with_capacity(steps);
    let cpu0 = process_cpu_s();
    for _ in 0..steps {
        let dt = 0.5 * solver.stable_dt(&state);
        let d = solver.step(&mut state, &force, dt).expect("step");
        per_step.push(d.timings.total_s);
        total += d.timings.total_s;
        poisson += d.timings.poisson_s;
        shares[0] += d.timings.momentum_s + d.timings.sgs_s;
        shares[1] += d.timings.pressure_s;
        shares[2] += d.timings.diagnostics_s;
    }
    let cpu = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    for s in &mut shares {
        *s /= total;
    }
    if std::env::var("FLUID_BENCH_HASH").is_ok() {
        // FNV-1a of every bit of the final state: compares builds for bitwise equality.
        let mut h = 0xcbf29ce484222325_u64;
        let v = &state.velocity_m_s.c;
        for a in [&v[0], &v[1], &v[2], &state.pressure_pa, &state.pressure_prev_pa] {
            for x in a.iter() {
                h = (h ^ x.to_bits()).wrapping_mul(0x100000001b3);
            }
        }
        for a in &solver.acceleration().c {
            for x in a.iter() {
                h = (h ^ x.to_bits()).wrapping_mul(0x100000001b3);
            }
        }
        println!("hash {n:?} {bounds:?} variable {variable} threads {threads}: {h:016x}");
    }
    per_step.sort_by(f64::total_cmp);
    let median = if steps % 2 == 1 {
        per_step[steps / 2]
    } else {
        0.5 * (per_step[steps / 2 - 1] + per_step[steps / 2])
    };
    let projections = integrator.projections_per_step() as f64;
    let per_cell = |t: f64| t * 1e9 / (projections * grid.cells() as f64);
    Result {
        ns_per_cell_projection: per_cell(median),
        mean_ns_per_cell_projection: per_cell(total / steps as f64),
        cpu_ns_per_cell_projection: cpu * 1e9 / (steps as f64 * projections * grid.cells() as f64),
        poisson_share: poisson / total,
        shares,
    }
}

/// The integrator benchmarked: RK3, or AB2 with `FLUID_BENCH_INTEGRATOR=ab2` (cfl 0.3,
/// viscous number 0.08; one projection per step instead of three).
fn integrator() -> Integrator {
    match std::env::var("FLUID_BENCH_INTEGRATOR").as_deref() {
        Ok("ab2") => Integrator::Ab2,
        _ => Integrator::Rk3,
    }
}

/// Field arrays at staggered page offsets, as in `cosim` (see `fluid::alloc`); set
/// `FLUID_BENCH_SYSTEM_ALLOC=1` to measure with the plain system allocator instead.
#[global_allocator]
static ALLOC: Switchable = Switchable(fluid::StaggeredAlloc::new());

/// [`fluid::StaggeredAlloc`], or the system allocator when `FLUID_BENCH_SYSTEM_ALLOC` is set
/// at start-up (an A/B switch for the benchmark; decided before the first large block).
struct Switchable(fluid::StaggeredAlloc);

static SYSTEM_ONLY: std::sync::OnceLock<bool> = std::sync::OnceLock::new();

fn system_only() -> bool {
    *SYSTEM_ONLY.get_or_init(|| std::env::var_os("FLUID_BENCH_SYSTEM_ALLOC").is_some())
}

impl Switchable {
    /// The allocator in use.
    fn pick(&self) -> &dyn std::alloc::GlobalAlloc {
        if SYSTEM_ONLY.get() == Some(&true) { &std::alloc::System } else { &self.0 }
    }
}

#[allow(unsafe_code)]
// SAFETY: forwards to one of two allocators; which one is fixed before any large block is
// served (`system_only` is decided at the start of `main`), and the staggered allocator
// serves small blocks through `System` itself, so a block is always freed by the allocator
// that made it. Each method forwards the caller's contract unchanged.
unsafe impl std::alloc::GlobalAlloc for Switchable {
    unsafe fn alloc(&self, l: std::alloc::Layout) -> *mut u8 {
        unsafe { self.pick().alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: std::alloc::Layout) -> *mut u8 {
        unsafe { self.pick().alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: std::alloc::Layout) {
        unsafe { self.pick().dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: std::alloc::Layout, n: usize) -> *mut u8 {
        unsafe { self.pick().realloc(p, l, n) }
    }
}

fn main() {
    let system = system_only();
    let quick =
        std::env::var("FLUID_BENCH_QUICK").is_ok() || std::env::args().any(|a| a == "--quick");
    // Optional filters for quick before/after comparisons: FLUID_BENCH_SIZES="128x128x128,64x64x64",
    // FLUID_BENCH_THREADS="2".
    let sizes: Vec<[usize; 3]> = match std::env::var("FLUID_BENCH_SIZES") {
        Ok(list) => list
            .split(',')
            .map(|s| {
                let v: Vec<usize> = s
                    .split('x')
                    .map(|d| d.trim().parse().expect("FLUID_BENCH_SIZES: NxNxN,…"))
                    .collect();
                [v[0], v[1], v[2]]
            })
            .collect(),
        Err(_) if quick => vec![[32; 3], [64; 3]],
        Err(_) => vec![[64; 3], [128; 3], [256, 128, 256]],
    };
    let thread_counts: Vec<usize> = match std::env::var("FLUID_BENCH_THREADS") {
        Ok(list) => {
            list.split(',').map(|t| t.trim().parse().expect("FLUID_BENCH_THREADS: 1,2")).collect()
        }
        Err(_) => vec![1, 2],
    };
    let triad_n = if quick { 1 << 24 } else { 1 << 26 };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "machine: {cores} hardware threads; fluid benchmark ({}, explicit viscosity, Dodd-Ferrante for variable density)",
        integrator().name().to_uppercase()
    );
    let bw: Vec<f64> = [1, 2].iter().map(|&t| triad_gb_s(t, triad_n)).collect();
    println!(
        "STREAM-like triad a = b + s c, {} MB per array: 1 thread {:.1} GB/s, 2 threads {:.1} GB/s",
        (triad_n * 8) >> 20,
        bw[0],
        bw[1]
    );
    println!("bandwidth floor counted: {FLOOR_BYTES_PER_CELL} bytes/cell/projection");
    println!(
        "allocator: {}",
        if system {
            "system (FLUID_BENCH_SYSTEM_ALLOC: every field array at the same page offset)"
        } else {
            "fluid::StaggeredAlloc (field arrays at staggered page offsets)"
        }
    );
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average at start: {}", load.trim());
    println!(
        "(wall = elapsed per cell per projection; CPU = user+system time of all threads per cell per projection, not inflated by other load)"
    );
    println!();
    println!(
        "| boundaries | cells | density | threads | steps | wall ns/cell/projection, median | mean | CPU ns/cell/projection | Poisson share | momentum / projection / diagnostics | floor ns | wall/floor |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for n in &sizes {
        let cells = n[0] * n[1] * n[2];
        // Enough steps for a median: 40 at 64³, 28 at 128³, 7 at 256×128×256.
        let steps = (6.0e7 / cells as f64).clamp(5.0, 40.0) as usize;
        for (bname, b) in
            [("sheet flow", Boundaries::sheet_flow()), ("closed box", Boundaries::closed_box())]
        {
            for variable in [false, true] {
                // FLUID_BENCH_CASES="sheet flow constant,closed box variable": only those cases.
                let case = format!("{bname} {}", if variable { "variable" } else { "constant" });
                if std::env::var("FLUID_BENCH_CASES")
                    .is_ok_and(|c| !c.split(',').any(|c| c.trim() == case))
                {
                    continue;
                }
                for &threads in &thread_counts {
                    let r = bench(*n, b, variable, threads, steps);
                    let floor = FLOOR_BYTES_PER_CELL / bw[threads.clamp(1, 2) - 1];
                    println!(
                        "| {bname} | {}x{}x{} | {} | {threads} | {steps} | {:.1} | {:.1} | {:.1} | {:.0} % | {:.0}/{:.0}/{:.0} % | {:.1} | {:.1} |",
                        n[0],
                        n[1],
                        n[2],
                        if variable { "variable (1.318)" } else { "constant" },
                        r.ns_per_cell_projection,
                        r.mean_ns_per_cell_projection,
                        r.cpu_ns_per_cell_projection,
                        100.0 * r.poisson_share,
                        100.0 * r.shares[0],
                        100.0 * r.shares[1],
                        100.0 * r.shares[2],
                        floor,
                        r.ns_per_cell_projection / floor
                    );
                }
            }
        }
    }
}

//! Engineering properties of `FluidSolver::step`: no heap allocation inside a step (counted
//! with a global allocator after a warm-up step), and bitwise-identical results on 1 and 2
//! threads (variable density, SGS on, sheet-flow boundaries; Dodd–Ferrante, PCG, and
//! Crank–Nicolson viscosity, with RK3; and AB2, explicit and with Crank–Nicolson).

// A counting `GlobalAlloc` cannot be written without `unsafe`; it only delegates to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use fluid::{
    Boundaries, FaceField, FluidParams, FluidSolver, FluidState, Grid, Integrator, PressureSolver,
    Smagorinsky, ViscousTreatment,
};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: delegates every call unchanged to the system allocator; only counts `alloc`.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const CONFIGS: [(PressureSolver, ViscousTreatment, Integrator); 5] = [
    (PressureSolver::DoddFerrante, ViscousTreatment::Explicit, Integrator::Rk3),
    (
        PressureSolver::Pcg { tolerance: 1e-9, max_iterations: 200 },
        ViscousTreatment::Explicit,
        Integrator::Rk3,
    ),
    (PressureSolver::DoddFerrante, ViscousTreatment::CrankNicolson, Integrator::Rk3),
    (PressureSolver::DoddFerrante, ViscousTreatment::Explicit, Integrator::Ab2),
    (PressureSolver::DoddFerrante, ViscousTreatment::CrankNicolson, Integrator::Ab2),
];

/// Serializes the tests: the allocation counter is process-wide.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn setup(
    threads: usize,
    solver: PressureSolver,
    viscous: ViscousTreatment,
    integrator: Integrator,
) -> (FluidSolver, FluidState, FaceField) {
    let grid = Grid::new([32, 24, 24], 1e-3, [0.0; 3]).expect("grid");
    let params = FluidParams {
        threads,
        pressure_solver: solver,
        viscous,
        smagorinsky: Some(Smagorinsky { cs: 0.17, van_driest: true, van_driest_a_plus: 26.0 }),
        integrator,
        cfl: if integrator == Integrator::Ab2 { 0.3 } else { 0.8 },
        viscous_number: integrator.viscous_number(),
        ..FluidParams::default()
    };
    let s = FluidSolver::new(grid, Boundaries::sheet_flow(), params).expect("solver");
    let mut state = FluidState::at_rest(&grid, 1000.0);
    state.velocity_m_s.set_from(&grid, |a, x| {
        0.01 * ((a.index() + 1) as f64 * 300.0 * x[0]).sin() * (200.0 * x[1]).cos()
    });
    for k in 8..14 {
        for j in 4..10 {
            for i in 10..16 {
                state.density_kg_m3[grid.index(i, j, k)] = 2500.0;
            }
        }
    }
    let mut force = FaceField::zeros(&grid);
    force.set_from(
        &grid,
        |a, x| if a == fluid::Axis::Y { 50.0 * (400.0 * x[2]).sin() } else { 0.0 },
    );
    (s, state, force)
}

#[test]
fn step_does_not_allocate() {
    let _guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (solver, viscous, integrator) in CONFIGS {
        let (mut s, mut state, force) = setup(2, solver, viscous, integrator);
        s.step(&mut state, &force, 1e-3).expect("warm-up");
        let before = ALLOCS.load(Ordering::Relaxed);
        for _ in 0..5 {
            s.step(&mut state, &force, 1e-3).expect("step");
        }
        let n = ALLOCS.load(Ordering::Relaxed) - before;
        assert_eq!(n, 0, "{solver:?} {viscous:?} {integrator:?}: {n} heap allocations in 5 steps");
    }
}

#[test]
fn results_identical_on_one_and_two_threads() {
    let _guard = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (solver, viscous, integrator) in CONFIGS {
        let mut out = Vec::new();
        for threads in [1, 2] {
            let (mut s, mut state, force) = setup(threads, solver, viscous, integrator);
            assert_eq!(s.threads(), threads);
            for _ in 0..4 {
                s.step(&mut state, &force, 1e-3).expect("step");
            }
            out.push(state);
        }
        assert!(
            out[0] == out[1],
            "{solver:?} {viscous:?} {integrator:?}: states differ between 1 and 2 threads"
        );
    }
}

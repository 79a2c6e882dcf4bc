//! Crank–Nicolson viscosity in a closed box wider than 25 cells: a heavy density blob under
//! gravity must give the same flow as explicit viscosity (to 1e-3 relative in max |u| after
//! three steps of Δt = 2e-4 s, far below the explicit viscous limit, so the two schemes differ
//! only by O(Δt²)). Regression: rustdct's FFT-based DST-I (length ≥ 25, used for wall-normal
//! velocity components) needs zeroed scratch; a reused dirty scratch made the first CN step NaN.

use fluid::{Boundaries, FluidParams, FluidSolver, FluidState, ForceField, Grid, ViscousTreatment};

fn max_speed_after_steps(viscous: ViscousTreatment) -> f64 {
    let n = [30, 10, 28];
    let h = 0.0025;
    let grid = Grid::new(n, h, [0.0; 3]).expect("valid grid");
    let params = FluidParams {
        density_kg_m3: 970.0,
        kinematic_viscosity_m2_s: 0.373 / 970.0,
        gravity_m_s2: [0.0, -9.81, 0.0],
        viscous,
        ..Default::default()
    };
    let mut solver =
        FluidSolver::new(grid, Boundaries::closed_box(), params).expect("valid solver");
    let mut state = FluidState::at_rest(&grid, 970.0);
    let centre = [0.5 * n[0] as f64 * h, 0.5 * n[1] as f64 * h, 0.5 * n[2] as f64 * h];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let c = grid.cell_centre_m(i, j, k);
                let r2: f64 = (0..3).map(|d| (c[d] - centre[d]).powi(2)).sum();
                if r2 < 0.006f64.powi(2) {
                    state.density_kg_m3[grid.index(i, j, k)] = 1120.0;
                }
            }
        }
    }
    let force = ForceField::zeros(&grid);
    for _ in 0..3 {
        solver.step(&mut state, &force, 2e-4).expect("finite step");
    }
    state.velocity_m_s.c.iter().flat_map(|c| c.iter()).fold(0.0f64, |m, v| m.max(v.abs()))
}

#[test]
fn crank_nicolson_matches_explicit_in_a_wide_closed_box() {
    let explicit = max_speed_after_steps(ViscousTreatment::Explicit);
    let cn = max_speed_after_steps(ViscousTreatment::CrankNicolson);
    println!("max |u| explicit {explicit:.6e}, Crank–Nicolson {cn:.6e}");
    assert!(explicit > 0.0 && explicit.is_finite());
    assert!(((cn - explicit) / explicit).abs() < 1e-3, "CN {cn} vs explicit {explicit}");
}

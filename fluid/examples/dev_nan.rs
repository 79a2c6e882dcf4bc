//! Temporary: reproduce a NaN.
#![allow(missing_docs)]
use fluid::*;
fn main() {
    let n = [32usize; 3];
    for b in [Boundaries::sheet_flow(), Boundaries::periodic(), Boundaries::closed_box()] {
    let grid = Grid::new(n, 1e-3, [0.0; 3]).unwrap();
    let mut solver = FluidSolver::new(grid, b, FluidParams::default()).unwrap();
    let mut state = FluidState::at_rest(&grid, 1000.0);
    let l = grid.extent_m();
    for k in 0..n[2] { for j in 0..n[1] { for i in 0..n[0] {
        let c = grid.cell_centre_m(i, j, k);
        let r2: f64 = (0..3).map(|a| (c[a] - 0.5 * l[a]).powi(2)).sum();
        if r2 < (0.2 * l[1]).powi(2) { state.density_kg_m3[grid.index(i, j, k)] = 1318.0; }
    }}}
    let force = FaceField::zeros(&grid);
    for s in 0..3 {
        let r = solver.step(&mut state, &force, 1e-3);
        println!("{b:?} step {s}: {:?}", r.map(|d| (d.max_velocity_m_s, d.divergence_relative)));
    }
    }
}

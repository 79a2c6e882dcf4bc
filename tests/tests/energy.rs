//! A dense periodic gas of 250 spheres (solid fraction 0.3) with linear springs, no damping and
//! no friction, run for 2e4 velocity-Verlet steps of t_c/200: relative energy drift below 1e-6 and
//! excursions below 1e-4 (symplectic integration of a conservative system; DESIGN.md §5).
//! `cosim verify energy` runs the full 1000 spheres × 1e5 steps.

use coupler::verify::{Size, energy};

#[test]
fn dense_gas_conserves_energy() {
    let checks = energy::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

//! A neutrally buoyant sphere (ρ_p = ρ) at rest in quiescent fluid in a closed no-slip box
//! under gravity stays at rest: speed below 1e-6 m/s after 1 s (exact hydrostatic rest;
//! the design brief §5 "Coupling", issue 5). Fails if the DEM adds gravity again.

use coupler::verify::{Size, neutral_sphere};

#[test]
fn neutral_sphere_stays_at_rest() {
    let checks = neutral_sphere::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

//! Sphere occupancy: Σ φ Δ³ equals the sphere volume 4/3 π R³ within 0.5 % at D/Δ = 4, 8 and
//! 16, at cell centres and at the three face families; and the hydrodynamic force on a sphere
//! dragged at constant velocity through the fluid has no grid-crossing jumps above 1 % of its
//! mean (second difference of the force history; issue 5, DESIGN §4 "Occupancy").

use coupler::verify::{Size, occupancy};

#[test]
fn occupancy_conserves_volume_and_is_smooth() {
    let checks = occupancy::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

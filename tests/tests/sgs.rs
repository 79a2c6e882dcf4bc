//! Smagorinsky (1963) eddy viscosity equals (C_s Δ)²√(2S:S) for a hand-computed strain (round-off), van Driest damping matches its formula, and an under-resolved Taylor–Green vortex at Re 1600 (Brachet et al. 1983) decays monotonically and stays bounded.

use coupler::verify::{Size, sgs};

#[test]
fn sgs_case_passes() {
    let checks = sgs::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

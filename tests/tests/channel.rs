//! Plane Poiseuille flow (exact steady Navier–Stokes solution) within 0.5 % of u_max; a free-slip channel under a uniform force stays uniform (u = Ft/ρ) to round-off.

use coupler::verify::{Size, channel};

#[test]
fn channel_case_passes() {
    let checks = channel::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

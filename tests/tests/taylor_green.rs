//! Taylor–Green vortex (exact decaying solution, e.g. Chorin 1968; Brachet et al. 1983): the
//! velocity L2 error on 8³, 16³, 32³ periodic grids converges with observed order ≥ 1.9
//! (second-order MAC scheme), energy never grows, divergence at round-off.

use coupler::verify::{Size, taylor_green};

#[test]
fn taylor_green_converges_second_order() {
    let checks = taylor_green::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

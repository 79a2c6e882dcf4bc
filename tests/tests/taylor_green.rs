//! Taylor–Green vortex (exact decaying solution, e.g. Chorin 1968; Brachet et al. 1983): the
//! velocity L2 error on 8³, 16³, 32³ periodic grids converges with observed order ≥ 1.9
//! (second-order MAC scheme), energy never grows, divergence at round-off.

use coupler::verify::{Size, taylor_green};

#[test]
fn taylor_green_converges_second_order() {
    let checks = taylor_green::run(Size::Test).expect("case runs");
    for c in &checks {
        println!(
            "{}: {:e} (reference {}, tolerance {} {}) {}",
            c.metric,
            c.value,
            c.reference,
            c.tolerance,
            c.unit,
            if c.pass { "PASS" } else { "FAIL" }
        );
    }
    let failed: Vec<_> = checks.iter().filter(|c| !c.pass).collect();
    assert!(failed.is_empty(), "failed checks: {failed:#?}");
}

//! Smagorinsky (1963) eddy viscosity equals (C_s Δ)²√(2S:S) for a hand-computed strain (round-off), van Driest damping matches its formula, and an under-resolved Taylor–Green vortex at Re 1600 (Brachet et al. 1983) decays monotonically and stays bounded.

use coupler::verify::{Size, sgs};

#[test]
fn sgs_case_passes() {
    let checks = sgs::run(Size::Test).expect("case runs");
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

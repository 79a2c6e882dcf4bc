//! Pressure projection: divergence at round-off (≤ 1e-10 relative) for density ratios 1, 1.3 and 3; Dodd–Ferrante (2014) and PCG against a PCG reference converged to 1e-13.

use coupler::verify::{Size, projection};

#[test]
fn projection_case_passes() {
    let checks = projection::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

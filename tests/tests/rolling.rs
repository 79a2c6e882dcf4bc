//! A sphere launched sliding without spin on a frictional floor (μ = 0.3) ends rolling at
//! 5/7 of its launch speed (within 0.5 %) at t* = 2v0/(7μg) (within 1 %): rigid-body theory
//! of a sliding ball (e.g. any dynamics textbook); DESIGN.md §5.

use coupler::verify::{Size, rolling};

#[test]
fn sliding_sphere_ends_rolling_at_five_sevenths() {
    let checks = rolling::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

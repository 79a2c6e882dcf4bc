//! DEM normal impacts, sphere–sphere and sphere–wall, e = 0.3, 0.6, 0.9: the measured
//! restitution is within 0.5 % of e and the contact time within 1 % of
//! t_c = π/√(k_n/m* − (c_n/2m*)²) (exact solution of the linear spring–dashpot, DESIGN.md §4).

use coupler::verify::{Size, restitution};

#[test]
fn restitution_and_contact_time_match_the_formula() {
    let checks = restitution::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

//! Ten Cate et al. (2002, Phys. Fluids 14:4012) settling sphere, Re 1.5 and Re 4.1, against
//! the digitized experimental velocity (reference/tencate2002/). At test size (D/Δ = 6, first
//! 1.2 s) the measured errors are +1.6 % / +6.4 % in peak speed and 8.7 % / 6.0 % RMS (Re 1.5
//! / Re 4.1); the tolerances here (10 % peak, 12 % RMS) guard that state at a resolution below
//! the one the 3 % / 5 % target is asked at, which `cosim verify tencate-re1.5
//! tencate-re4.1 --size full` checks at D/Δ = 8, 12, 16.

use coupler::verify::{Size, tencate};

fn check(checks: Vec<coupler::verify::Check>) {
    tests::assert_all_pass(&checks);
}

#[test]
fn tencate_re1_5_settling_speed() {
    check(tencate::run_re1_5(Size::Test).expect("case runs"));
}

#[test]
fn tencate_re4_1_settling_speed() {
    check(tencate::run_re4_1(Size::Test).expect("case runs"));
}

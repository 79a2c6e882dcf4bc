//! Closed box, heavy sphere settling into wall contact: every step the eq. 8 handover equals the
//! exchange's change of mixture momentum, and the particle momentum change equals its
//! hydrodynamic plus contact impulse, to 1e-12 (round-off; issue 5). Also the source-form
//! evidence: its spurious momentum is far above round-off.

use coupler::verify::{Size, momentum};

#[test]
fn momentum_balances_to_round_off() {
    let checks = momentum::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

//! Helpers shared by the cross-crate integration tests in `tests/tests/`.

use coupler::verify::Check;

/// Prints every check of a verification case (shown with `--nocapture`) and fails with the
/// list of failed checks unless all passed.
pub fn assert_all_pass(checks: &[Check]) {
    for c in checks {
        println!(
            "{} = {:e} (reference {:e}, tolerance {:e}) {}",
            c.metric,
            c.value,
            c.reference,
            c.tolerance,
            if c.pass { "PASS" } else { "FAIL" }
        );
    }
    assert!(
        checks.iter().all(|c| c.pass),
        "failed checks: {:?}",
        checks.iter().filter(|c| !c.pass).collect::<Vec<_>>()
    );
}

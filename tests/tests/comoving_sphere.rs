//! A sphere moving with a uniform flow in a fully periodic box stays with it: velocity, centre
//! (x₀ + U t, wrapped) and the flow itself stay exact to 1e-7 relative over 200 steps (exact
//! solution: a uniform field has no pressure gradient, shear or convective residual; issue 5).

use coupler::verify::{Size, comoving_sphere};

#[test]
fn comoving_sphere_stays_with_the_flow() {
    let checks = comoving_sphere::run(Size::Test).expect("case runs");
    for c in &checks {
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

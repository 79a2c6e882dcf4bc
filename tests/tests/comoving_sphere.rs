//! A sphere moving with a uniform flow in a fully periodic box stays with it: velocity, centre
//! (x₀ + U t, wrapped) and the flow itself stay exact to 1e-7 relative over 200 steps (exact
//! solution: a uniform field has no pressure gradient, shear or convective residual; issue 5).

use coupler::verify::{Size, comoving_sphere};

#[test]
fn comoving_sphere_stays_with_the_flow() {
    let checks = comoving_sphere::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

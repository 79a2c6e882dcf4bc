//! Stokes' second problem (Stokes 1851; Schlichting, Boundary-Layer Theory §5): amplitude and phase of u(y) within 1 % at δ/Δ = 8, wall shear leading the free stream by 45° ± 1°.

use coupler::verify::{Size, stokes_layer};

#[test]
fn stokes_layer_case_passes() {
    let checks = stokes_layer::run(Size::Test).expect("case runs");
    tests::assert_all_pass(&checks);
}

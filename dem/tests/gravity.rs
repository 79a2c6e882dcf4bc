//! Gravity is explicit: with `Gravity::Off` (coupled runs, the fluid supplies the submerged
//! weight) a free sphere with no external load stays exactly at rest; with `Gravity::On` it
//! falls as y = y0 − g t²/2 (velocity Verlet is exact for constant acceleration, so to
//! round-off), and an external force held fixed over the sub-steps adds F/m exactly.

use dem::{ContactLaw, Dem, DemParams, Gravity, Particles, Vec3, World};

fn one_ball() -> Particles {
    let mut p = Particles::new();
    p.push_ball(0, 0, Vec3::new(0.0, 0.5, 0.0), 0.005, 1000.0).expect("ball");
    p
}

#[test]
fn gravity_off_means_no_weight_and_on_means_free_fall() {
    let bounds = (Vec3::new(-1.0, 0.0, -1.0), Vec3::new(1.0, 1.0, 1.0));
    let off = World::new(bounds.0, bounds.1, [false; 3], Gravity::Off).expect("world");
    let mut p = one_ball();
    let mut dem = Dem::new(off, ContactLaw::default(), DemParams::default()).expect("dem");
    dem.advance(&mut p, &[], &[], 0.1, 100).expect("advance");
    assert_eq!(p.position_m[0], Vec3::new(0.0, 0.5, 0.0));
    assert_eq!(p.velocity_m_s[0], Vec3::zeros());

    let on = World::new(bounds.0, bounds.1, [false; 3], Gravity::earth_minus_y()).expect("world");
    let mut p = one_ball();
    let mut dem = Dem::new(on, ContactLaw::default(), DemParams::default()).expect("dem");
    dem.advance(&mut p, &[], &[], 0.2, 200).expect("advance");
    let y = 0.5 - 0.5 * 9.81 * 0.2 * 0.2;
    assert!((p.position_m[0].y - y).abs() < 1e-12, "{} vs {y}", p.position_m[0].y);
    assert!((p.velocity_m_s[0].y + 9.81 * 0.2).abs() < 1e-12);

    // An external force equal to the weight, held fixed, cancels gravity.
    let mut p = one_ball();
    let w = Vec3::new(0.0, 9.81 * p.mass_kg[0], 0.0);
    dem.advance(&mut p, &[w], &[], 0.2, 200).expect("advance");
    assert!((p.position_m[0].y - 0.5).abs() < 1e-12);
    // Wrong load length is an error, not a panic.
    assert!(dem.advance(&mut p, &[w, w], &[], 0.1, 1).is_err());
}

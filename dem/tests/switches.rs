//! The physics switches of `DemParams`. With `contacts: false` there is no contact physics:
//! two spheres on a head-on collision course pass through each other with unchanged velocities,
//! and a sphere falls through a floor wall as y = y0 − g t²/2 (exact for velocity Verlet under a
//! constant load, so to round-off), in one sub-step since the stable step is unbounded. With
//! `rotation: false` a sphere launched sliding on a frictional floor never spins up and keeps
//! sliding with the Coulomb deceleration μg (v = v0 − μ g t), instead of ending in rolling at
//! 5/7 v0 (the `rolling` case, which checks the rotating case).

use dem::{ContactLaw, Dem, DemParams, Gravity, Particles, Vec3, Wall, World};

fn world(gravity: Gravity) -> World {
    World::new(Vec3::new(-1.0, -1.0, -1.0), Vec3::new(1.0, 1.0, 1.0), [false; 3], gravity)
        .expect("world")
        .with_wall(
            Wall::new("floor", Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)).expect("wall"),
        )
}

#[test]
fn contacts_off_means_no_contact_forces_at_all() {
    let params = DemParams { contacts: false, ..DemParams::default() };
    let mut dem = Dem::new(world(Gravity::Off), ContactLaw::default(), params).expect("dem");
    let mut p = Particles::new();
    p.push_ball(0, 0, Vec3::new(-0.02, 0.5, 0.0), 0.005, 1000.0).expect("ball");
    p.push_ball(1, 0, Vec3::new(0.02, 0.5, 0.0), 0.005, 1000.0).expect("ball");
    p.velocity_m_s[0] = Vec3::new(0.1, 0.0, 0.0);
    p.velocity_m_s[1] = Vec3::new(-0.1, 0.0, 0.0);
    assert!(dem.stable_step(&p).dt_s.is_infinite());
    assert_eq!(dem.sub_steps_for(&p, 1e-3), 1);
    let report = dem.advance(&mut p, &[], &[], 0.4, 1).expect("advance");
    assert_eq!(report.contacts, 0);
    assert_eq!(p.velocity_m_s[0], Vec3::new(0.1, 0.0, 0.0));
    assert!((p.position_m[0].x - 0.02).abs() < 1e-15, "passed through: {}", p.position_m[0].x);
    assert!((p.position_m[1].x + 0.02).abs() < 1e-15);

    // Through the floor under gravity.
    let mut dem =
        Dem::new(world(Gravity::earth_minus_y()), ContactLaw::default(), params).expect("dem");
    let mut p = Particles::new();
    p.push_ball(0, 0, Vec3::new(0.0, 0.01, 0.0), 0.005, 1000.0).expect("ball");
    dem.advance(&mut p, &[], &[], 0.1, 1).expect("advance");
    let y = 0.01 - 0.5 * 9.81 * 0.1 * 0.1;
    assert!((p.position_m[0].y - y).abs() < 1e-14, "{} vs {y}", p.position_m[0].y);
}

#[test]
fn rotation_off_keeps_sliding_with_coulomb_deceleration() {
    let (mu, v0, r) = (0.4, 0.5, 0.005);
    let law = ContactLaw::from_restitution(1000.0, 0.5, mu, 0.8235).expect("law");
    let params = DemParams { rotation: false, ..DemParams::default() };
    let mut dem = Dem::new(world(Gravity::earth_minus_y()), law, params).expect("dem");
    let mut p = Particles::new();
    p.push_ball(0, 0, Vec3::new(0.0, r, 0.0), r, 1000.0).expect("ball");
    // Let the normal contact come to rest first, then launch.
    let n = dem.sub_steps_for(&p, 0.05);
    dem.advance(&mut p, &[], &[], 0.05, n).expect("settle");
    p.velocity_m_s[0].x = v0;
    let t = 0.05;
    dem.advance(&mut p, &[], &[], t, n).expect("slide");
    assert_eq!(p.omega_rad_s[0], Vec3::zeros(), "no spin without rotation");
    let expected = v0 - mu * 9.81 * t;
    // Tolerance: the normal force oscillates slightly about mg after the launch (damped
    // spring), which perturbs μF_n by well under 1 %.
    let err = (p.velocity_m_s[0].x - expected).abs() / (v0 - expected);
    assert!(
        err < 1e-2,
        "v = {} vs {expected} (relative error of the velocity loss {err:.2e})",
        p.velocity_m_s[0].x
    );
}

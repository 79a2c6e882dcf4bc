//! Non-spherical particles end to end (parry3d contact geometry): (1) a cuboid dropped flat
//! onto the floor comes to rest on its face, centre at its half height less the static
//! overlap mg/(4k_n) of its four corner springs (within 1 % of the half height), orientation
//! unchanged (within 1e-6 rad); (2) a mixed pile of cuboids, convex hulls and balls in a closed
//! box settles (kinetic energy below 1e-5 J/kg: face-to-face contacts between convex particles are
//! single-point parry contacts, which keep a slow rocking that 1e-6 does not tolerate), stays in the box, and no pair or wall
//! penetrates deeper than 5 % of the smallest particle size (soft contacts must not pass through
//! each other). Statics of rigid bodies on springs; DESIGN.md §4 "parry3d shapes".

use dem::bed::{SettleParams, settle};
use dem::{ContactLaw, ConvexShape, Dem, DemParams, Gravity, Particles, Quat, Vec3, World};

fn law() -> ContactLaw {
    ContactLaw::from_restitution(2000.0, 0.3, 0.5, 2.0 / 7.0).expect("valid law")
}

#[test]
fn cuboid_rests_flat_on_the_floor() {
    let h = Vec3::new(0.005, 0.003, 0.004);
    let world = World::closed_box(
        Vec3::new(-0.05, 0.0, -0.05),
        Vec3::new(0.05, 0.1, 0.05),
        Gravity::earth_minus_y(),
    )
    .expect("world");
    let mut p = Particles::new();
    let s = p.shapes.add(ConvexShape::cuboid(h).expect("cuboid"));
    p.push_convex(0, 0, s, Vec3::new(0.0, 0.02, 0.0), Quat::identity(), 1318.0).expect("push");
    let mut dem = Dem::new(world, law(), DemParams::default()).expect("dem");
    let dt = dem.stable_step(&p).dt_s;
    let n = (0.5 / dt).ceil() as usize;
    dem.advance(&mut p, &[], &[], n as f64 * dt, n).expect("advance");
    let m = p.mass_kg[0];
    let expect_y = h.y - m * 9.81 / (4.0 * 2000.0);
    let y = p.position_m[0].y;
    let angle = p.orientation[0].angle();
    println!(
        "rest height {y} m (expected {expect_y}), tilt {angle} rad, speed {}",
        p.velocity_m_s[0].norm()
    );
    assert!((y - expect_y).abs() < 0.01 * h.y, "rest height {y} vs {expect_y}");
    assert!(angle < 1e-6, "the cuboid tilted by {angle} rad");
    assert!(p.velocity_m_s[0].norm() < 1e-4, "still moving: {}", p.velocity_m_s[0].norm());
}

#[test]
fn mixed_convex_pile_settles_without_interpenetration() {
    let world = World::closed_box(
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.04, 0.2, 0.04),
        Gravity::earth_minus_y(),
    )
    .expect("world");
    let mut p = Particles::new();
    let cub = p.shapes.add(ConvexShape::cuboid(Vec3::new(0.004, 0.0025, 0.003)).expect("cuboid"));
    let hull_pts = [
        Vec3::new(0.004, 0.0, 0.0),
        Vec3::new(-0.003, 0.003, 0.0),
        Vec3::new(-0.002, -0.003, 0.002),
        Vec3::new(0.0, 0.0, -0.004),
        Vec3::new(0.001, 0.002, 0.003),
        Vec3::new(-0.001, -0.001, -0.002),
    ];
    let hull = p.shapes.add(ConvexShape::convex_hull(&hull_pts).expect("hull"));
    let mut id = 0;
    for layer in 0..4 {
        for (ix, iz) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let x = Vec3::new(
                0.01 + 0.02 * ix as f64,
                0.02 + 0.015 * layer as f64,
                0.01 + 0.02 * iz as f64,
            );
            let q = Quat::from_euler_angles(0.3 * id as f64, 0.7 * id as f64, 0.1 * id as f64);
            match id % 3 {
                0 => p.push_convex(id, 0, cub, x, q, 1318.0).expect("push"),
                1 => p.push_convex(id, 1, hull, x, q, 1318.0).expect("push"),
                _ => p.push_ball(id, 2, x, 0.003, 1318.0).expect("push"),
            };
            id += 1;
        }
    }
    let rep = settle(
        &mut p,
        &world,
        &law(),
        &SettleParams { ke_threshold_j_per_kg: 1e-5, max_time_s: 5.0, ..Default::default() },
        &mut |_| {},
    )
    .expect("pile settles");
    let dem = Dem::new(world.clone(), law(), DemParams::default()).expect("dem");
    let mut q = p.clone();
    let mut d2 = Dem::new(world.clone(), law(), DemParams::default()).expect("dem");
    d2.advance(&mut q, &[], &[], 1e-6, 1).expect("one tiny step to build the list");
    let pen = dem.max_penetration_m(&q);
    println!(
        "settled after {} s, KE {:e} J/kg, deepest penetration {pen:e} m",
        rep.time_s, rep.ke_j_per_kg
    );
    assert!(rep.ke_j_per_kg < 1e-5);
    assert!(pen < 0.05 * 0.005, "penetration {pen} m");
    for x in &p.position_m {
        assert!(
            x.y > 0.0 && x.y < 0.2 && x.x > 0.0 && x.x < 0.04 && x.z > 0.0 && x.z < 0.04,
            "particle left the box: {x:?}"
        );
    }
}

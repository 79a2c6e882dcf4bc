//! Bitwise determinism for any rayon thread count: 1200 falling and colliding spheres (more
//! than two parallel work items of 512) in a box periodic in x and z, advanced 3000 sub-steps
//! on 1, 2, 3 and 4 threads, end in identical positions, velocities, spins and contact forces.
//! Every reduction is per fixed chunk, and every particle's pair forces are summed in pair
//! order: on one thread by one loop, on more by contiguous particle segments that start with
//! the pairs crossing in from earlier segments and the periodic wrap (`segments.rs`).

use dem::bed::{BedSpec, SizeClass, insert_random};
use dem::{ContactLaw, Dem, DemParams, Gravity, Particles, Vec3, Wall, World};

fn run(threads: usize) -> Particles {
    let world = World::new(
        Vec3::zeros(),
        Vec3::new(0.05, 0.3, 0.05),
        [true, false, true],
        Gravity::earth_minus_y(),
    )
    .expect("world")
    .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0)).expect("wall"));
    let spec = BedSpec {
        classes: vec![
            SizeClass { diameter_m: 0.004, count: 1100, density_kg_m3: 1318.0 },
            SizeClass { diameter_m: 0.008, count: 100, density_kg_m3: 1318.0 },
        ],
        region_min_m: Vec3::zeros(),
        region_max_m: Vec3::new(0.05, 0.1, 0.05),
        seed: 9,
        max_attempts: 20_000,
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    pool.install(|| {
        let mut p = insert_random(&spec, &world).expect("insert");
        let mut dem = Dem::new(world, ContactLaw::default(), DemParams::default()).expect("dem");
        let dt = dem.stable_step(&p).dt_s;
        for _ in 0..30 {
            dem.advance(&mut p, &[], &[], 100.0 * dt, 100).expect("advance");
        }
        p
    })
}

#[test]
fn results_are_bitwise_identical_for_any_thread_count() {
    let a = run(1);
    assert!(a.contacts.pair_count() > 0);
    for t in [2, 3, 4] {
        let b = run(t);
        assert_eq!(a.position_m, b.position_m, "positions differ on {t} threads");
        assert_eq!(a.velocity_m_s, b.velocity_m_s, "velocities differ on {t} threads");
        assert_eq!(a.omega_rad_s, b.omega_rad_s, "spins differ on {t} threads");
        assert_eq!(
            a.contacts.force_n(),
            b.contacts.force_n(),
            "contact forces differ on {t} threads"
        );
    }
}

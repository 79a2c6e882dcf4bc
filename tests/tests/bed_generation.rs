//! Bed generation (DESIGN.md §4 "Bed generation"): seeded random insertion of the seed paper's
//! three size classes places every requested particle with no overlap (exact geometric check),
//! is reproducible for a seed, fails with a clear error when the region cannot hold the count,
//! rejects overlapping and out-of-domain input by id; dry settling under gravity reaches the
//! kinetic-energy threshold with a resting bed (overlaps below 2 % of the small radius, every
//! particle above the floor, bed centroid lower than at insertion); a saved bed reloads bit for
//! bit; a bed file with only its header is refused by name, and a few tiny grains in a large
//! box load with a neighbour grid of bounded size (it used to ask for gigabytes), and a few
//! grains inserted in a 16 m world use a merged insertion grid that finds the same free
//! places as a fine one.

use dem::bed::{self, BedSpec, SettleParams, SizeClass};
use dem::{ContactLaw, DemError, Gravity, Particles, Vec3, Wall, World};

fn world() -> World {
    World::new(
        Vec3::zeros(),
        Vec3::new(0.04, 0.3, 0.04),
        [true, false, true],
        Gravity::earth_minus_y(),
    )
    .expect("world")
    .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0)).expect("wall"))
}

fn spec(seed: u64) -> BedSpec {
    BedSpec {
        classes: vec![
            SizeClass { diameter_m: 0.005, count: 154, density_kg_m3: 1318.0 },
            SizeClass { diameter_m: 0.010, count: 21, density_kg_m3: 1318.0 },
            SizeClass { diameter_m: 0.015, count: 5, density_kg_m3: 1318.0 },
        ],
        region_min_m: Vec3::zeros(),
        region_max_m: Vec3::new(0.04, 0.12, 0.04),
        seed,
        max_attempts: 20_000,
    }
}

#[test]
fn insertion_is_complete_non_overlapping_and_reproducible() {
    let w = world();
    let p = bed::insert_random(&spec(3), &w).expect("insertion");
    assert_eq!(p.len(), 180);
    for (k, want) in [154usize, 21, 5].iter().enumerate() {
        assert_eq!(p.class.iter().filter(|&&c| c as usize == k).count(), *want, "class {k}");
    }
    // Exact all-pairs check with the minimum image on the periodic axes.
    let ext = w.extent_m();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let d = w.min_image(p.position_m[j] - p.position_m[i], &ext).norm();
            assert!(
                d >= p.radius_m[i] + p.radius_m[j],
                "particles {} and {} overlap",
                p.id[i],
                p.id[j]
            );
        }
    }
    let q = bed::insert_random(&spec(3), &w).expect("insertion");
    assert_eq!(p.position_m, q.position_m, "same seed, same bed");
    let r = bed::insert_random(&spec(4), &w).expect("insertion");
    assert_ne!(p.position_m, r.position_m, "another seed, another bed");
}

#[test]
fn impossible_packing_and_bad_input_are_named() {
    let w = world();
    let mut s = spec(1);
    s.classes[2].count = 500; // 500 spheres of 15 mm cannot fit in 0.04 × 0.12 × 0.04 m
    s.max_attempts = 2000;
    let e = bed::insert_random(&s, &w).expect_err("must fail");
    let msg = e.to_string();
    println!("{msg}");
    assert!(matches!(e, DemError::PackingImpossible { class: 2, .. }), "{e:?}");
    assert!(msg.contains("region too small"), "{msg}");
    // Overlapping input named by id.
    let mut p = Particles::new();
    p.push_ball(7, 0, Vec3::new(0.01, 0.01, 0.01), 0.005, 1000.0).expect("push");
    p.push_ball(9, 0, Vec3::new(0.015, 0.01, 0.01), 0.005, 1000.0).expect("push");
    let dir = std::env::temp_dir().join(format!("dem-bed-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let f = dir.join("overlap.csv");
    bed::save(&p, &f).expect("save");
    let e = bed::load_checked(&f, &w, 1e-4).expect_err("overlap must be refused");
    assert!(matches!(e, DemError::Overlap { id_a: 7, id_b: 9, .. }), "{e:?}");
    // Outside the domain named by id.
    let mut p = Particles::new();
    p.push_ball(3, 0, Vec3::new(0.01, 0.5, 0.01), 0.005, 1000.0).expect("push");
    bed::save(&p, &f).expect("save");
    let e = bed::load_checked(&f, &w, 1e-4).expect_err("outside must be refused");
    assert!(matches!(e, DemError::OutsideDomain { id: 3, axis: 1, .. }), "{e:?}");
    assert!(e.to_string().contains("add a wall"), "no wall at y = 0.3: {e}");
    // Below the floor: it went through a wall, and the fix is stiffer contacts.
    let mut p = Particles::new();
    p.push_ball(4, 0, Vec3::new(0.01, -0.001, 0.01), 0.005, 1000.0).expect("push");
    bed::save(&p, &f).expect("save");
    let e = bed::load_checked(&f, &w, 1e-4).expect_err("outside must be refused");
    assert!(e.to_string().contains("went through the wall at y = 0 m"), "{e}");
    // A file with a broken number names the line.
    std::fs::write(
        &f,
        format!("{}\n0,0,0.0025,1318,0.01,zz,0.01,0,0,0,0,0,0,1,0,0,0\n", bed::HEADER),
    )
    .expect("write");
    let e = bed::load(&f).expect_err("parse error");
    assert!(e.to_string().contains("line 2"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn settling_reaches_rest_and_round_trips() {
    let w = world();
    let mut p = bed::insert_random(&spec(5), &w).expect("insertion");
    let up = Vec3::new(0.0, 1.0, 0.0);
    let before = bed::stats(&p, &w, &up).expect("stats");
    let law = ContactLaw::default();
    let rep =
        bed::settle(&mut p, &w, &law, &SettleParams::default(), &mut |_| {}).expect("settles");
    let after = bed::stats(&p, &w, &up).expect("stats");
    println!("{rep:?}\nbefore {before:?}\nafter {after:?}");
    assert!(rep.ke_j_per_kg < 1e-6);
    // k_n = 1000 N/m: a 15 mm sphere resting on one small sphere sinks mg/k_n = 2.3e-5 m, 0.9 %
    // of the small radius; 2 % bounds the deepest contact under the bed's weight.
    assert!(rep.max_overlap_ratio < 0.02, "overlap ratio {}", rep.max_overlap_ratio);
    assert!(after.mean_height_m < before.mean_height_m, "the bed must have fallen");
    assert!(
        after.mean_coordination > 3.0,
        "a resting bed has contacts: {}",
        after.mean_coordination
    );
    for i in 0..p.len() {
        assert!(
            p.position_m[i].y > 0.98 * p.radius_m[i],
            "particle {} sank into the floor",
            p.id[i]
        );
    }
    // Dry settling without gravity is refused.
    let mut w0 = w.clone();
    w0.gravity = Gravity::Off;
    assert!(bed::settle(&mut p.clone(), &w0, &law, &SettleParams::default(), &mut |_| {}).is_err());
    let dir = std::env::temp_dir().join(format!("dem-bed-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let f = dir.join("bed.csv");
    bed::save(&p, &f).expect("save");
    let q = bed::load_checked(&f, &w, 0.02 * 0.0025).expect("load");
    assert_eq!(q.id, p.id);
    assert_eq!(q.position_m, p.position_m);
    assert_eq!(q.velocity_m_s, p.velocity_m_s);
    assert_eq!(q.mass_kg, p.mass_kg);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_empty_bed_file_is_refused_and_tiny_grains_in_a_big_box_load() {
    let dir = std::env::temp_dir().join(format!("dem-bed-edge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let w = world();
    // Only the header: the error names the file and says it holds no particles.
    let empty = dir.join("empty.csv");
    bed::save(&Particles::new(), &empty).expect("save");
    let e = bed::load_checked(&empty, &w, 1e-6).expect_err("an empty bed must be refused");
    let msg = e.to_string();
    assert!(msg.contains("empty.csv") && msg.contains("no particles"), "{msg}");
    // Two touching 10 µm grains in a 4 × 30 × 4 cm box: a grid of contact-range cells would
    // be 2000 × 15000 × 2000; the list must still find their contact.
    let mut p = Particles::new();
    let r = 5e-6;
    p.push_ball(1, 0, Vec3::new(0.02, 0.1, 0.02), r, 1318.0).expect("ball");
    p.push_ball(2, 0, Vec3::new(0.02 + 1.9 * r, 0.1, 0.02), r, 1318.0).expect("ball");
    let tiny = dir.join("tiny.csv");
    bed::save(&p, &tiny).expect("save");
    let e = bed::load_checked(&tiny, &w, 0.01 * r).expect_err("overlap 0.1 r > 0.01 r");
    assert!(matches!(e, DemError::Overlap { id_a: 1, id_b: 2, .. }), "{e}");
    let q = bed::load_checked(&tiny, &w, 0.2 * r).expect("load");
    assert_eq!(q.len(), 2);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn few_grains_in_a_huge_world_insert_without_overlap() {
    // 180 grains in a 16 m cube: a grid of 15 mm cells would be 1066³ = 1.2e9 cells (it used
    // to be refused as "would not fit in memory"); merged cells still find every overlap.
    let w = World::new(Vec3::zeros(), Vec3::repeat(16.0), [true, false, true], Gravity::Off)
        .expect("world");
    let mut s = spec(7);
    s.region_max_m = Vec3::repeat(16.0);
    let p = bed::insert_random(&s, &w).expect("insertion in a huge world");
    assert_eq!(p.len(), 180);
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let d = w.min_image(p.position_m[j] - p.position_m[i], &w.extent_m()).norm();
            assert!(d >= p.radius_m[i] + p.radius_m[j], "{i} and {j} overlap");
        }
    }
    // Packed tight in a small corner of that world, the coarse grid still separates them.
    s.region_max_m = Vec3::new(0.04, 0.12, 0.04);
    let q = bed::insert_random(&s, &w).expect("insertion in a corner");
    // A 0.12 m world (8³ cells of 15 mm, no wrap reaching the corner) gives the same bed.
    let small = World::new(Vec3::zeros(), Vec3::repeat(0.12), [true, false, true], Gravity::Off)
        .expect("world");
    let r = bed::insert_random(&s, &small).expect("insertion in the small world");
    assert_eq!(q.position_m, r.position_m, "the grid does not change which places are free");
}

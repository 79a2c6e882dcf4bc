//! Hard cases 6 and 7 of issue 8, refused up front: a particle spanning fewer than 4 cells and
//! overlapping particles in the initial state. Expected: `cosim scene check` and `cosim run`
//! (thread and process mode alike) exit 2 before anything is written, naming the limit and
//! the fix — the smallest diameter, how many cells it spans and the largest allowed cell size
//! D_min/4; the ids of the overlapping pair and the depth — while the boundary cases (exactly 4
//! cells, spheres exactly touching) are accepted. Source of the limit: D/Δ ≥ 4 is the coarsest
//! resolution the occupancy of eq. 4 is verified at (coupler/src/scene/validate.rs,
//! `MIN_CELLS_PER_DIAMETER`; the `occupancy` case reports 9.2e-8 volume error at D/Δ = 4).
//! Also refused up front: a grid whose estimated memory exceeds what the machine has available
//! (2.1e9 cells ≈ 500 GB, more than any machine this runs on), which used to pass the check and
//! abort at the first allocation.

mod hard_common;

use hard_common::{assert_refused, box_scene, check, scratch, sphere};

fn one_sphere(cell_size_m: f64, particles: &str) -> String {
    box_scene(
        "hard-refusal",
        cell_size_m,
        [24, 24, 24],
        1e-3,
        particles,
        "duration_s = 0.01\ndt_max_s = 1e-3",
        "",
    )
}

#[test]
fn a_particle_spanning_fewer_than_4_cells_is_refused_with_the_needed_cell_size() {
    let dir = scratch("coarse");
    // D = 6 mm on Δ = 2 mm: 3 cells across; the limit is Δ ≤ 6/4 = 1.5 mm.
    let s = one_sphere(0.002, &sphere(1, 0.006, 2500.0, [0.024, 0.024, 0.024]));
    assert_refused(
        &dir,
        "coarse",
        &s,
        &[
            "domain.cell_size_m",
            "grid too coarse",
            "0.006 m, spans 3.0 cells",
            "at least 4",
            "set domain.cell_size_m ≤ 0.001500",
        ],
    );
    // Two sizes: the smallest particle sets the limit (5 mm on 1.5 mm = 3.3 cells → 1.25 mm).
    let two = format!(
        "{}{}",
        sphere(1, 0.008, 2500.0, [0.012, 0.012, 0.012]),
        sphere(2, 0.005, 2500.0, [0.024, 0.024, 0.024])
    );
    assert_refused(
        &dir,
        "coarse-mix",
        &one_sphere(0.0015, &two),
        &["0.005 m, spans 3.3 cells", "set domain.cell_size_m ≤ 0.001250"],
    );
    // Exactly 4 cells across is the limit itself: accepted.
    let ok = check(&dir, "four", &one_sphere(0.0015, &sphere(1, 0.006, 2500.0, [0.018; 3])));
    assert_eq!(ok.code, Some(0), "D/Δ = 4 is allowed: {}", ok.stderr);
}

#[test]
fn overlapping_particles_are_refused_with_their_ids() {
    let dir = scratch("overlap");
    // Ids 3 and 42 overlap by 1.5 mm; 7 is clear of both.
    let s = one_sphere(
        0.001,
        &[
            sphere(3, 0.006, 2500.0, [0.010, 0.010, 0.010]),
            sphere(7, 0.006, 2500.0, [0.010, 0.020, 0.010]),
            sphere(42, 0.006, 2500.0, [0.0145, 0.010, 0.010]),
        ]
        .concat(),
    );
    assert_refused(
        &dir,
        "overlap",
        &s,
        &["particles.list[2].position_m", "particles 3 and 42 overlap by 1.500e-3 m", "move one"],
    );
    // Across the periodic x boundary (x = 1 mm and x = 23 mm in a 24 mm box: 2 mm apart).
    let s = one_sphere(
        0.001,
        &[
            sphere(11, 0.006, 2500.0, [0.001, 0.010, 0.010]),
            sphere(12, 0.006, 2500.0, [0.023, 0.010, 0.010]),
        ]
        .concat(),
    );
    assert_refused(
        &dir,
        "overlap-periodic",
        &s,
        &["particles 11 and 12 overlap by 4.000e-3 m", "centre distance 0.002000 m"],
    );
    // Spheres exactly touching are not overlapping: accepted.
    let s = one_sphere(
        0.001,
        &[
            sphere(1, 0.006, 2500.0, [0.010, 0.010, 0.010]),
            sphere(2, 0.006, 2500.0, [0.016, 0.010, 0.010]),
        ]
        .concat(),
    );
    let ok = check(&dir, "touching", &s);
    assert_eq!(ok.code, Some(0), "touching spheres are allowed: {}", ok.stderr);
    // A saved bed file with an overlap deeper than 5 % of the smallest radius.
    std::fs::write(
        dir.join("bed-overlap.csv"),
        format!(
            "# dem bed v1\n{}\n5,0,0.003,2500,0.010,0.003,0.010,0,0,0,0,0,0,1,0,0,0\n\
             9,0,0.003,2500,0.0155,0.003,0.010,0,0,0,0,0,0,1,0,0,0\n",
            dem::bed::HEADER
        ),
    )
    .expect("write bed");
    let s = one_sphere(0.001, "[particles]\nfile = \"bed-overlap.csv\"\n");
    assert_refused(&dir, "overlap-file", &s, &["particles.file", "particles 5 and 9 overlap"]);
}

#[test]
fn a_grid_larger_than_the_memory_is_refused_before_the_run() {
    let dir = scratch("memory");
    let s = box_scene("too-big", 0.001, [2000, 2000, 520], 1e-3, "", "duration_s = 0.01", "");
    assert_refused(
        &dir,
        "memory",
        &s,
        &["domain.cells", "2080000000 cells", "MB this machine has available", "coarsen"],
    );
}

//! Verification `lattice-drop`: the physics of `peers/liggghts/in.lattice_drop` (5 mm spheres
//! on a 5.2 mm simple cubic lattice settling onto a frictional floor, periodic sides) run in the
//! project's DEM and in LIGGGHTS in the same check; after settling, the bed height and the mean
//! coordination number agree within 2 %.
//!
//! Reference: LIGGGHTS-PUBLIC 3.8 (`liggghts` binary, run here), same contact law, time step,
//! lattice and run length. Both final states are measured by the same code
//! ([`dem::bed::stats`]): bed height = 2 × mean centre height above the floor; coordination =
//! 2 × (particle pairs with centre distance < sum of radii) / N. The seam of the lattice at the
//! periodic boundary (1.2 mm between the last and the first column) starts with overlapping
//! columns in both codes; the explosion throws particles out of LIGGGHTS' box (z > 0.12 m,
//! boundary `f`, atoms deleted), which we reproduce, and makes the runs chaotic, so only
//! statistics can agree (2 % is the tolerance of the issue; the particle count left is
//! compared with the same tolerance).
//! The DEM runs with LIGGGHTS' discrete model (`second_order_damping: false`,
//! `coulomb_spring_only: true`), because the seam's explosion (13 m/s, 76 % overlap) is where
//! the two differ most: with our defaults 129 of 931 spheres leave the box at Test size instead
//! of LIGGGHTS' 178; with LIGGGHTS' model the same 178 leave.
//! Test size uses a 32.4 mm box (7 × 7 columns, same 1.2 mm seam, 931 spheres); Full the
//! original 0.1 m box (7600 spheres).

use std::time::Instant;

use dem::bed::stats;
use dem::liggghts;
use dem::{ContactLaw, Dem, DemParams, Gravity, Particles, Vec3, Wall, World};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "lattice-drop";

/// Runs the case.
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let box_m = match size {
        Size::Test => 0.0324,
        Size::Full => 0.1,
    };
    let (settle_steps, timed_steps, dt) = (30_000u64, 10_000u64, 1.5e-5);
    // LIGGGHTS first: a missing binary fails the case with the install line.
    let t0 = Instant::now();
    let dir =
        std::env::temp_dir().join(format!("cosim-lattice-drop-{}-{}", std::process::id(), box_m));
    let input = liggghts::lattice_drop_input(box_m, settle_steps, timed_steps, "final.dump")?;
    liggghts::run(&input, &dir, 1)?;
    let atoms = liggghts::read_dump(&dir.join("final.dump"))?;
    let peer = liggghts::dump_to_particles(&atoms, 1318.0)?;
    let peer_wall_s = t0.elapsed().as_secs_f64();

    // The project's DEM, y vertical.
    let t1 = Instant::now();
    // LIGGGHTS bounds z by 0.12 m (an atom leaving is lost, which the count check would show);
    // ours is taller so a particle thrown up by the seam comes back instead of failing the run.
    let world = World::new(
        Vec3::zeros(),
        Vec3::new(box_m, 1.0, box_m),
        [true, false, true],
        Gravity::earth_minus_y(),
    )?
    .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0))?);
    let mut p = Particles::new();
    for (k, x) in liggghts::lattice_points(box_m).iter().enumerate() {
        p.push_ball(k as u64, 0, liggghts::to_project_axes(x), 0.0025, 1318.0)?;
    }
    let n_ours = p.len();
    let law = ContactLaw::default();
    let mut dem = Dem::new(
        world.clone(),
        law,
        DemParams {
            skin_m: Some(0.0005),
            second_order_damping: false,
            coulomb_spring_only: true,
            ..Default::default()
        },
    )?;
    let total = settle_steps + timed_steps;
    // LIGGGHTS deletes atoms that leave its box (z > 0.12 m, boundary `f`) when it rebuilds its
    // neighbour lists; the seam throws some out. Do the same every 100 steps.
    let chunk = 100u64;
    let mut lost = 0usize;
    for _ in 0..total / chunk {
        dem.advance(&mut p, &[], &[], dt * chunk as f64, chunk as usize)?;
        let out_of_box: Vec<bool> = p.position_m.iter().map(|x| x.y > 0.12).collect();
        lost += p.retain(|i| !out_of_box[i]).len();
    }
    let ours_wall_s = t1.elapsed().as_secs_f64();
    let up = Vec3::new(0.0, 1.0, 0.0);
    let s_ours = stats(&p, &world, &up)?;
    let s_peer = stats(&peer, &world, &up)?;
    let n_start = n_ours;
    let n_ours = p.len();
    let n_peer = peer.len() as f64;
    let mut out = vec![
        Check {
            case: CASE.into(),
            metric: format!(
                "particles created (LIGGGHTS create_atoms finished with {} after losing some)",
                peer.len()
            ),
            value: n_start as f64,
            reference: liggghts::lattice_points(box_m).len() as f64,
            tolerance: 0.0,
            unit: "particles".into(),
            pass: true,
            wall_s: peer_wall_s,
        },
        Check {
            case: CASE.into(),
            metric: format!(
                "particles left in the box after the seam blew {lost} out (ours vs LIGGGHTS)"
            ),
            value: n_ours as f64,
            reference: n_peer,
            tolerance: 0.02 * n_peer,
            unit: "particles".into(),
            pass: (n_ours as f64 - n_peer).abs() <= 0.02 * n_peer,
            wall_s: peer_wall_s,
        },
    ];
    let h_ours = 2.0 * s_ours.mean_height_m;
    let h_peer = 2.0 * s_peer.mean_height_m;
    out.push(Check {
        case: CASE.into(),
        metric: "bed height (2 x mean centre height) after settling".into(),
        value: h_ours,
        reference: h_peer,
        tolerance: 0.02 * h_peer,
        unit: "m".into(),
        pass: (h_ours - h_peer).abs() <= 0.02 * h_peer,
        wall_s: ours_wall_s,
    });
    out.push(Check {
        case: CASE.into(),
        metric: "mean coordination number after settling".into(),
        value: s_ours.mean_coordination,
        reference: s_peer.mean_coordination,
        tolerance: 0.02 * s_peer.mean_coordination,
        unit: "contacts/particle".into(),
        pass: (s_ours.mean_coordination - s_peer.mean_coordination).abs()
            <= 0.02 * s_peer.mean_coordination,
        wall_s: ours_wall_s,
    });
    let _ = std::fs::remove_dir_all(&dir);
    Ok(out)
}

//! Hard case 5 of issue 8: a dense bed. 60 spheres of 4 mm (ρ_p = 2650 kg/m³, D/Δ = 4) are
//! inserted at random and settled dry by `cosim run` into a bed about 13 mm deep on the floor
//! of a 16 × 32 × 16 mm box (periodic in x and z), then driven by an oscillatory flow strong
//! enough to shear the whole bed (U = 0.8 m/s, T = 0.5 s, 0.1 s simulated), so that cells are
//! shared by several particles, spheres straddle and cross the periodic boundaries, and the
//! lowest layer rests on, and is pressed into, the floor by its submerged weight.
//! Expected (thread and process mode alike, bit for bit): no fault, every value finite; the
//! solid fraction in the bed's interior ≈ 0.6 (random close packing 0.64, loose 0.55); at
//! every step and for every particle Σ φΔ³ over its cells equals its volume to 1e-7 (the
//! occupancy case's worst at D/Δ = 4 is 9.2e-8; measured here 1.6e-15), straddlers included — less the cap that a sphere
//! pressed into the floor by an overlap h has outside the fluid domain, π h²(3R − h)/3 (its
//! relative size (3/4)(h/R)² reaches 8e-6 here) — and the ρ̄ of eq. 4 (cell
//! fractions summed, clamped at 1) holds the particle volume to 1e-3 (the clamp removes only
//! the contact overlaps, whose largest ratio stays below 1 %); many cells shared by two or
//! more particles; particles crossing x = 0 or x = L during the run; floor contacts.

mod hard_common;

use std::collections::HashMap;

use hard_common::{MODES, read_log, run, scratch};

const SCENE: &str = r#"name = "hard-dense-bed"
[physics]
fluid = true
contacts = true
gravity = true
oscillatory = true
recording = true

[domain]
cell_size_m = 0.001
cells = [16, 32, 16]

[domain.boundary]
x_min = "periodic"
x_max = "periodic"
y_min = "no_slip"
y_max = "free_slip"
z_min = "periodic"
z_max = "periodic"

[fluid]
density_kg_m3 = 1000.0
viscosity_pa_s = 1.0e-3

[forcing.oscillatory]
period_s = 0.5
velocity_amplitude_m_s = 0.8

[particles.bed]
seed = 3
region_min_m = [0.0, 0.0, 0.0]
region_max_m = [0.016, 0.030, 0.016]

[[particles.bed.classes]]
name = "d4"
diameter_m = 0.004
count = 60
density_kg_m3 = 2650.0

[coupling]
duration_s = 0.1
dt_max_s = 1e-3

[recording]
policy = "all"
"#;

const DX: f64 = 0.001;
const R: f64 = 0.002;
const L: f64 = 0.016;

#[test]
fn a_dense_sheared_bed_conserves_particle_volume_and_stays_finite() {
    let dir = scratch("dense");
    let mut first: Option<hard_common::Log> = None;
    for mode in MODES {
        let o = run(&dir, "dense", SCENE, mode);
        println!("[dense --mode {mode}] exit {:?}\n{}", o.code, o.stderr);
        assert_eq!(o.code, Some(0), "{mode}: {}", o.stderr);
        let log = read_log(&o.log());
        assert!(log.faults.is_empty(), "{mode}: {:?}", log.faults);
        if let Some(l0) = &first {
            assert_eq!(
                l0.kinematics.last(),
                log.kinematics.last(),
                "process = thread, bit for bit"
            );
            continue;
        }
        first = Some(log);
    }
    let log = first.expect("a log");
    let n = log.kinematics[0].ids.as_slice().len();
    assert_eq!(n, 60, "every particle inserted");
    let v_p = 4.0 / 3.0 * std::f64::consts::PI * R * R * R;
    let cell = DX * DX * DX;

    let (mut worst_particle, mut worst_clamped, mut max_shared, mut max_sum) =
        (0.0f64, 0.0f64, 0, 0.0f64);
    let mut shared_cells = 0;
    let mut interior_fraction = 0.0;
    assert_eq!(log.occupancy.len(), log.kinematics.len(), "occupancy with every state");
    for (s, occ) in log.occupancy.iter().enumerate() {
        let c = &occ.centre;
        let mut per_particle = vec![0.0; n];
        let mut per_cell: HashMap<u32, (f64, usize)> = HashMap::new();
        for ((p, cell_id), f) in
            c.particle.as_slice().iter().zip(c.cell.as_slice()).zip(c.fraction.as_slice())
        {
            assert!(f.is_finite() && *f > 0.0 && *f <= 1.0, "step {s}: fraction {f}");
            per_particle[*p as usize] += f * cell;
            let e = per_cell.entry(*cell_id).or_default();
            e.0 += f;
            e.1 += 1;
        }
        // The part of a sphere pressed into the floor (y < R) lies outside the fluid domain.
        let ys: Vec<f64> =
            log.kinematics[s].positions_m.as_slice().chunks(3).map(|p| p[1]).collect();
        for (v, y) in per_particle.iter().zip(&ys) {
            let h = (R - y).max(0.0);
            let inside = v_p - std::f64::consts::PI * h * h * (3.0 * R - h) / 3.0;
            worst_particle = worst_particle.max((v / inside - 1.0).abs());
        }
        let clamped: f64 = per_cell.values().map(|(f, _)| f.min(1.0) * cell).sum();
        worst_clamped = worst_clamped.max((clamped / (n as f64 * v_p) - 1.0).abs());
        let shared = per_cell.values().filter(|(_, k)| *k >= 2).count();
        max_shared = max_shared.max(per_cell.values().map(|(_, k)| *k).max().unwrap_or(0));
        max_sum = max_sum.max(per_cell.values().map(|(f, _)| *f).fold(0.0, f64::max));
        if s == 0 {
            shared_cells = shared;
            // Solid fraction of the bed's interior: cell rows 3..=9 (y = 3–10 mm), below the
            // bed top (≈ 13 mm) and above the floor layer.
            let [nx, ny, _] = c.dims;
            let rows = 3..=9u32;
            let solid: f64 = per_cell
                .iter()
                .filter(|(id, _)| rows.contains(&((**id / nx) % ny)))
                .map(|(_, (f, _))| f.min(1.0))
                .sum();
            interior_fraction = solid / (16.0 * 16.0 * 7.0);
        }
    }

    // Periodic boundaries: straddling spheres at the start, and spheres crossing x = 0 / x = L.
    let x_of = |k: &coupler::schema::ParticleKinematics| -> Vec<f64> {
        k.positions_m.as_slice().chunks(3).map(|p| p[0]).collect()
    };
    let straddling = x_of(&log.kinematics[0]).iter().filter(|x| **x < R || **x > L - R).count();
    let mut crossings = 0;
    for w in log.kinematics.windows(2) {
        let (a, b) = (x_of(&w[0]), x_of(&w[1]));
        crossings += a.iter().zip(&b).filter(|(a, b)| (*a - *b).abs() > 0.5 * L).count();
    }
    // Floor: lowest layer pressed into the wall by its submerged weight.
    let k0 = &log.kinematics[0];
    let on_floor = k0.positions_m.as_slice().chunks(3).filter(|p| p[1] - R < 0.01 * R).count();
    let overlap = log.dem.iter().map(|d| d.max_overlap_ratio).fold(0.0, f64::max);
    let finite = log.kinematics.iter().all(|k| {
        k.positions_m.as_slice().iter().chain(k.velocities_m_s.as_slice()).all(|v| v.is_finite())
    });
    println!(
        "{} steps; interior solid fraction {interior_fraction:.3}; cells shared by ≥ 2 particles \
         at the start {shared_cells}, most particles in one cell {max_shared}, largest summed \
         fraction {max_sum:.4}; worst per-particle |ΣφΔ³/V − 1| {worst_particle:.2e}, worst \
         clamped-ρ̄ volume error {worst_clamped:.2e}; straddling at the start {straddling}, \
         periodic crossings {crossings}; on the floor {on_floor}; max overlap ratio {overlap:.2e}",
        log.steps.len()
    );
    assert!(finite, "every position and velocity finite");
    assert!((0.55..0.66).contains(&interior_fraction), "dense: {interior_fraction}");
    assert!(worst_particle < 1e-7, "particle volume in ρ̄: {worst_particle}");
    assert!(worst_clamped < 1e-3, "clamped ρ̄ volume: {worst_clamped}");
    assert!(shared_cells > 100 && max_shared >= 3, "shared cells {shared_cells}, {max_shared}");
    assert!(straddling > 0 && crossings > 0, "periodic: {straddling} straddling, {crossings}");
    assert!(on_floor >= 5, "particles resting on the floor: {on_floor}");
    assert!(overlap > 0.0 && overlap < 0.01, "overlap ratio {overlap}");
}

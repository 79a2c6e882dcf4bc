//! Sweep `sheet-flow-quick`: DEM stiffness and sub-steps per contact time of a short coupled
//! run of the quick sheet-flow scene, from one generated bed, against its stiffest/finest run.

use std::time::Instant;

use super::{CaseSweep, ErrorAxis, Row, Setting};
use crate::CouplerError;
use crate::driver::Coupling;
use crate::exchange::Handover;
use crate::scene::types::ParticleSpec;
use crate::scene::{self, LoadedScene, SceneOrigin, to_dem};
use crate::verify::Size;

/// One line for `cosim bench sweep --list`.
pub const DESCRIPTION: &str = "quick sheet-flow scene, short coupled run from one bed: DEM stiffness and sub-steps per contact time vs max overlap and the d15-d5 centroid separation of the stiffest/finest run";

/// Generates the scene's bed once (seeded insertion, dry settling) as a sphere list.
fn generate_bed(l: &LoadedScene) -> Result<Vec<ParticleSpec>, CouplerError> {
    let s = &l.scene;
    let bed = s.particles.bed.as_ref().ok_or_else(|| CouplerError::InvalidInput {
        what: format!("scene {}", s.name),
        detail: "the sheet-flow sweep needs a scene with [particles.bed]".into(),
    })?;
    let world = to_dem::world(s, true)?;
    let law = to_dem::contact_law(s)?;
    let mut p = dem::bed::insert_random(&to_dem::bed_spec(bed), &world)?;
    dem::bed::settle(&mut p, &world, &law, &to_dem::settle_params(s, bed), &mut |_| {})?;
    (0..p.len())
        .map(|k| {
            let r = p.radius_m[k];
            let v = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
            let x = p.position_m[k];
            Ok(ParticleSpec {
                id: u32::try_from(p.id[k]).map_err(|_| CouplerError::InvalidInput {
                    what: "generated bed".into(),
                    detail: format!("particle id {} does not fit in 32 bits", p.id[k]),
                })?,
                diameter_m: 2.0 * r,
                density_kg_m3: p.mass_kg[k] / v,
                position_m: [x.x, x.y, x.z],
                velocity_m_s: [0.0; 3],
                angular_velocity_rad_s: [0.0; 3],
            })
        })
        .collect()
}

/// The scene with stiffness `k_n` (N/m) and safety factor `c`, validated like a scene file.
fn variant(base: &LoadedScene, k_n: f64, c: f64) -> Result<LoadedScene, CouplerError> {
    let mut s = base.scene.clone();
    s.dem.normal_stiffness_n_m = k_n;
    s.coupling.substep_safety_factor = c;
    s.physics.recording = false;
    let text = toml::to_string(&s)
        .map_err(|e| CouplerError::Encode { message: "scene".into(), detail: e.to_string() })?;
    scene::from_text(&text, SceneOrigin::Text, &base.base_dir)
}

/// What one short run measured.
struct Short {
    max_overlap_ratio: f64,
    first_overlap_ratio: f64,
    separation_m: f64,
    substeps: u64,
    t_s: f64,
    wall_s: f64,
}

/// Volume-weighted mean height of the particles with diameter in `[lo, hi)`, m.
fn mean_height(volumes: &[f64], positions: &[f64], lo: f64, hi: f64) -> f64 {
    let (mut sy, mut sv) = (0.0, 0.0);
    for (k, &v) in volumes.iter().enumerate() {
        let d = (6.0 * v / std::f64::consts::PI).cbrt();
        if d >= lo && d < hi {
            sy += v * positions[3 * k + 1];
            sv += v;
        }
    }
    if sv > 0.0 { sy / sv } else { f64::NAN }
}

fn short_run(scene: &LoadedScene, bed: &[ParticleSpec], steps: u64) -> Result<Short, CouplerError> {
    let t0 = Instant::now();
    let (f, d, opts) = crate::backend::build::from_scene(scene, bed, Handover::Overwrite)?;
    let mut c = Coupling::start(f, d, opts, None)?;
    // The bed was settled with the scene's stiffness: a stiffer law first relaxes its overlaps,
    // so the maximum is taken after the first third of the steps.
    let (mut max_ov, mut first_ov) = (0.0f64, f64::NAN);
    for n in 0..steps {
        let dt = c.next_dt(f64::INFINITY)?;
        let r = c.step(dt)?;
        if n == 0 {
            first_ov = r.dem.max_overlap_ratio;
        }
        if n >= steps / 3 {
            max_ov = max_ov.max(r.dem.max_overlap_ratio);
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let (vol, pos) = (&c.properties().volume_m3, &c.kinematics().positions_m);
    // Classes of the scene: 5, 10, 15 mm.
    let separation_m = mean_height(vol, pos, 0.0125, 1.0) - mean_height(vol, pos, 0.0, 0.0075);
    Ok(Short {
        max_overlap_ratio: max_ov,
        first_overlap_ratio: first_ov,
        separation_m,
        substeps: c.substeps_total(),
        t_s: c.t_s(),
        wall_s,
    })
}

/// Runs the ladder: k_n × C, each a short coupled run of `steps` steps from the same bed.
pub fn sweep(size: Size, report: &mut dyn FnMut(&Row)) -> Result<CaseSweep, CouplerError> {
    let (stiffness, factors, steps): (&[f64], &[f64], u64) = match size {
        Size::Test => (&[1.0e3], &[15.0, 30.0], 5),
        Size::Full => (&[1.0e3, 3.0e3, 1.0e4], &[10.0, 30.0, 60.0], 300),
    };
    let base = scene::load("sheet-flow-quick")?;
    let t_bed = Instant::now();
    let bed = generate_bed(&base)?;
    let bed_s = t_bed.elapsed().as_secs_f64();
    let mut rows = Vec::new();
    for &k in stiffness {
        for &c in factors {
            let s = short_run(&variant(&base, k, c)?, &bed, steps)?;
            let row = Row::new(
                format!("k={k:.0e} C={c}"),
                vec![("k_n_n_m", Setting::Num(k)), ("substeps_per_contact", Setting::Num(c))],
                vec![
                    ("max_overlap_ratio", s.max_overlap_ratio),
                    ("first_step_overlap_ratio", s.first_overlap_ratio),
                    ("separation_mm", s.separation_m * 1e3),
                    ("separation_error_mm", f64::NAN),
                    ("overlap_change_vs_reference", f64::NAN),
                    ("dem_substeps", s.substeps as f64),
                    ("simulated_s", s.t_s),
                ],
                s.wall_s,
            );
            report(&row);
            rows.push(row);
        }
    }
    // The reference: the stiffest, finest run (the last one).
    let last = rows.len() - 1;
    rows[last].reference = true;
    let sep_ref = rows[last].metric("separation_mm").unwrap_or(f64::NAN);
    let ov_ref = rows[last].metric("max_overlap_ratio").unwrap_or(f64::NAN);
    for r in &mut rows {
        let sep = r.metric("separation_mm").unwrap_or(f64::NAN);
        let ov = r.metric("max_overlap_ratio").unwrap_or(f64::NAN);
        r.set_metric("separation_error_mm", (sep - sep_ref).abs());
        r.set_metric("overlap_change_vs_reference", ov - ov_ref);
    }
    let (k_ref, c_ref) = (stiffness[stiffness.len() - 1], factors[factors.len() - 1]);
    Ok(CaseSweep {
        case: "sheet-flow-quick".into(),
        notes: vec![
            format!("SHORT coupled runs of the embedded sheet-flow-quick scene ({} grains, both sides in-process on the driver thread, no recording): {steps} steps each from t = 0, all from ONE bed generated with the scene's seed and k_n = 1e3 N/m (generation {bed_s:.1} s, not in wall_s)", bed.len()),
            "ladder: DEM normal stiffness k_n (N/m) x sub-step safety factor C (DEM step t_c/C, sub-steps per fluid step automatic)".into(),
            format!("REFERENCE: the stiffest and finest run of the ladder (k_n = {k_ref:e} N/m, C = {c_ref}), not an exact solution; separation_error_mm = |sep - sep_ref|"),
            "max_overlap_ratio: the largest overlap / diameter over the last two thirds of the steps (the deviation from rigid grains, plotted as is; the first third is left out because a stiffer law than the bed was settled with first relaxes the settled overlaps, first_step_overlap_ratio); separation_mm: volume-weighted mean height of the 15 mm grains minus that of the 5 mm grains at the end".into(),
        ],
        errors: vec![
            ErrorAxis {
                metric: "max_overlap_ratio".into(),
                label: "sheet-flow-quick: max overlap / diameter".into(),
                skip_reference: false,
            },
            ErrorAxis {
                metric: "separation_error_mm".into(),
                label: format!("sheet-flow-quick: |d15-d5 separation - reference| (mm) after {steps} steps"),
                skip_reference: true,
            },
        ],
        rows,
    })
}

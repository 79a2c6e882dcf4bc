//! Sweep `occupancy`: sample points per cell axis of the sampled (general-shape) occupancy of
//! a sphere, and the exact sphere integration, against the closed-form sphere volume.

use std::time::Instant;

use super::{CaseSweep, ErrorAxis, Row, Setting};
use crate::CouplerError;
use crate::occupancy::{self, Body, GridSpec, LOCATIONS, Occupancy, OccupancyParams};
use crate::verify::Size;
use crate::verify::occupancy::{SampledSphere, volume_error_with};

/// One line for `cosim bench sweep --list`.
pub const DESCRIPTION: &str = "occupancy sub-sampling (n^3 points per cell) of a sphere and the exact integration: volume error vs 4/3 pi R^3 and the volume jump along a dragged path";

/// Path increments of the dragged sphere (each 1/20 cell).
const PATH_STEPS: usize = 40;

/// Max over the four locations of |Δ²V| / V along a straight path of [`PATH_STEPS`] steps of
/// Δ/20 (direction (0.37, 0.61, 0.13), normalised): the step-to-step jump of the volume the
/// fluid sees, which the hydrodynamic force inherits (the force is an integral over φ).
fn volume_jump(d_over_h: f64, samples_per_axis: Option<usize>) -> f64 {
    let h = 1.0 / d_over_h;
    let n = (3.0 * d_over_h) as usize;
    let g = GridSpec { n: [n; 3], spacing_m: h, origin_m: [0.0; 3], periodic: [true; 3] };
    let r = 0.5;
    let v = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let sampled = SampledSphere { radius_m: r };
    let (params, body) = match samples_per_axis {
        None => (OccupancyParams::default(), Body::Sphere { radius_m: r }),
        Some(s) => (
            OccupancyParams { samples_per_axis: s },
            Body::General { shape: &sampled, orientation: [0.0, 0.0, 0.0, 1.0] },
        ),
    };
    let dir: [f64; 3] = [0.37, 0.61, 0.13];
    let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
    let dir = dir.map(|x| x / len);
    let mut occ = Occupancy::default();
    let mut vols = vec![[0.0; 4]; PATH_STEPS + 1];
    for (k, vk) in vols.iter_mut().enumerate() {
        let s = k as f64 * h / 20.0;
        let c = [1.5 + s * dir[0], 1.5 + s * dir[1], 1.5 + s * dir[2]];
        occupancy::compute(&g, &params, &[c], &[body], &mut occ);
        for loc in LOCATIONS {
            vk[loc.index()] = occ.volume_m3(&g, loc, 0);
        }
    }
    let mut worst = 0.0f64;
    for w in vols.windows(3) {
        for l in 0..4 {
            worst = worst.max((w[2][l] - 2.0 * w[1][l] + w[0][l]).abs() / v);
        }
    }
    worst
}

/// Repeats of each run; the fastest is its wall time.
const REPEATS: usize = 3;

/// Runs the ladder: D/Δ × (exact, sampled with n = 1 … 8 points per axis).
pub fn sweep(size: Size, report: &mut dyn FnMut(&Row)) -> Result<CaseSweep, CouplerError> {
    let (resolutions, samples): (&[f64], &[usize]) = match size {
        Size::Test => (&[4.0], &[1, 2, 4]),
        Size::Full => (&[4.0, 8.0], &[1, 2, 3, 4, 6, 8]),
    };
    let mut rows = Vec::new();
    for &d in resolutions {
        let methods = std::iter::once(None).chain(samples.iter().map(|&n| Some(n)));
        for m in methods {
            // Millisecond runs: the wall time is the fastest of REPEATS (same results each).
            let (mut err, mut jump, mut wall_s) = (f64::NAN, f64::NAN, f64::INFINITY);
            for _ in 0..REPEATS {
                let t0 = Instant::now();
                err = volume_error_with(d, m);
                jump = volume_jump(d, m);
                wall_s = wall_s.min(t0.elapsed().as_secs_f64());
            }
            let (method, label) = match m {
                None => ("exact".to_string(), format!("D/Δ={d} exact")),
                Some(n) => ("sampled".to_string(), format!("D/Δ={d} n={n}")),
            };
            let row = Row::new(
                label,
                vec![
                    ("d_over_dx", Setting::Num(d)),
                    ("method", Setting::Text(method)),
                    ("samples_per_axis", Setting::Num(m.map_or(f64::NAN, |n| n as f64))),
                ],
                vec![("volume_rel_error", err), ("volume_jump_rel", jump)],
                wall_s,
            );
            report(&row);
            rows.push(row);
        }
    }
    Ok(CaseSweep {
        case: "occupancy".into(),
        notes: vec![
            "ladder: D/dx x occupancy method: the exact sphere integration, or the sphere as a general shape sampled with n^3 point queries per cell (n = samples_per_axis; the coupler's default for non-spheres is 4)".into(),
            "volume_rel_error: worst |sum(phi dx^3) - 4/3 pi R^3| / V over 5 positions and the 4 grid locations (verify::occupancy::volume_error_with)".into(),
            format!("volume_jump_rel: max |second difference of sum(phi dx^3)| / V along a dragged path of {PATH_STEPS} steps of dx/20, worst location: the occupancy's share of the force-jump metric of verify occupancy (the fluid is not run here)"),
            format!("wall_s: both metrics (5 + 41 occupancy evaluations), fastest of {REPEATS} repeats"),
        ],
        errors: vec![
            ErrorAxis {
                metric: "volume_rel_error".into(),
                label: "occupancy: worst relative volume error".into(),
                skip_reference: false,
            },
            ErrorAxis {
                metric: "volume_jump_rel".into(),
                label: "occupancy: max volume jump |Δ²V|/V along a path".into(),
                skip_reference: false,
            },
        ],
        rows,
    })
}

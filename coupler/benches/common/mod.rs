//! The particle set shared by the coupler benchmarks: the seeded random bed of
//! `sheet-flow-quick` (216 spheres) on that scene's fluid grid.

use coupler::occupancy::GridSpec;
use coupler::scene::{self, Boundary, to_dem};

/// The quick scene's grid, and its bed's sphere centres (m) and radii (m), before settling (a
/// particle's occupancy cost depends only on its radius and sub-cell position).
pub fn quick_bed() -> anyhow::Result<(GridSpec, Vec<[f64; 3]>, Vec<f64>)> {
    let loaded = scene::load("sheet-flow-quick")?;
    let s = &loaded.scene;
    let bed = s.particles.bed.as_ref().ok_or_else(|| anyhow::anyhow!("scene has no bed"))?;
    let world = to_dem::world(s, true)?;
    let p = dem::bed::insert_random(&to_dem::bed_spec(bed), &world)?;
    let b = &s.domain.boundary;
    let grid = GridSpec {
        n: s.domain.cells.map(|n| n as usize),
        spacing_m: s.domain.cell_size_m,
        origin_m: [0.0; 3],
        periodic: [
            b.x_min == Boundary::Periodic,
            b.y_min == Boundary::Periodic,
            b.z_min == Boundary::Periodic,
        ],
    };
    let centres = p.position_m.iter().map(|x| [x.x, x.y, x.z]).collect();
    Ok((grid, centres, p.radius_m.clone()))
}

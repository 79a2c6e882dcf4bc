//! Foxglove viewing messages of a run, every `recording.foxglove_every` steps: the particles as
//! `foxglove.SceneUpdate` spheres coloured by size class (`/viz/particles`) and a
//! `foxglove.Grid` of the solid fraction φ on the mid-span x–y plane (`/viz/grid`), decimated
//! to at most [`MAX_GRID_CELLS`] cells per axis.

use crate::CouplerError;
use crate::occupancy::GridSpec;
use crate::output::{SizeClasses, equivalent_diameter_m};
use crate::record::RecorderSender;
use crate::schema::foxglove::{field_grid, particles_scene_update};
use crate::schema::{Occupancy, ParticleKinematics};

/// Largest number of grid cells per axis of the published slice.
pub const MAX_GRID_CELLS: usize = 256;

/// Frame of every viz message (the fluid box's corner is the origin).
pub const FRAME_ID: &str = "cosim";

/// Builds and sends the viz messages; owns the per-particle size data and the slice buffer.
#[derive(Debug)]
pub struct VizPublisher {
    every: u64,
    grid: GridSpec,
    diameters_m: Vec<f64>,
    class_of: Vec<u32>,
    stride: usize,
    slice: Vec<f32>,
}

impl VizPublisher {
    /// A publisher every `every` steps (≥ 1) for particles of `volumes_m3` sorted into the
    /// classes of `class_diameters_m`.
    pub fn new(
        every: u64,
        grid: &GridSpec,
        class_diameters_m: &[f64],
        volumes_m3: &[f64],
    ) -> Result<Self, CouplerError> {
        let classes = SizeClasses::new(class_diameters_m)?;
        let diameters_m: Vec<f64> = volumes_m3.iter().map(|v| equivalent_diameter_m(*v)).collect();
        let mut class_of = vec![0usize; diameters_m.len()];
        classes.classify_all(&diameters_m, &mut class_of);
        let stride = grid.n[0].max(grid.n[1]).div_ceil(MAX_GRID_CELLS).max(1);
        let (cols, rows) = (grid.n[0].div_ceil(stride), grid.n[1].div_ceil(stride));
        Ok(Self {
            every: every.max(1),
            grid: grid.clone(),
            diameters_m,
            class_of: class_of.iter().map(|&c| c as u32).collect(),
            stride,
            slice: vec![0.0; cols * rows],
        })
    }

    /// Whether step `step` publishes.
    pub fn wants(&self, step: u64) -> bool {
        step.is_multiple_of(self.every)
    }

    /// Sends the particles and the φ slice of the state at `t_s` (end of step `step`).
    pub fn publish(
        &mut self,
        rec: &RecorderSender,
        step: u64,
        t_s: f64,
        kin: &ParticleKinematics,
        occ: &Occupancy,
    ) -> Result<(), CouplerError> {
        if let Some(u) = particles_scene_update(
            t_s,
            FRAME_ID,
            kin.positions_m.as_slice(),
            kin.orientations.as_slice(),
            &self.diameters_m,
            &self.class_of,
        ) {
            rec.record(step, t_s, u)?;
        }
        let g = &self.grid;
        let (s, k_mid) = (self.stride, g.n[2] / 2);
        let cols = g.n[0].div_ceil(s);
        let rows = g.n[1].div_ceil(s);
        self.slice.iter_mut().for_each(|v| *v = 0.0);
        let c = &occ.centre;
        let (nx, ny) = (g.n[0], g.n[1]);
        for (&cell, &f) in c.cell.iter().zip(c.fraction.iter()) {
            let cell = cell as usize;
            let (i, j, k) = (cell % nx, (cell / nx) % ny, cell / (nx * ny));
            if k == k_mid {
                // Mean over the s × s block of cells behind each slice cell.
                self.slice[i / s + cols * (j / s)] += (f / (s * s) as f64) as f32;
            }
        }
        let h = g.spacing_m;
        let corner = [g.origin_m[0], g.origin_m[1], g.origin_m[2] + (k_mid as f64 + 0.5) * h];
        let cell = [h * s as f64, h * s as f64];
        if let Some(grid) = field_grid(
            t_s,
            FRAME_ID,
            "solid_fraction",
            corner,
            cell,
            cols as u32,
            rows as u32,
            &self.slice,
        ) {
            rec.record(step, t_s, grid)?;
        }
        Ok(())
    }
}

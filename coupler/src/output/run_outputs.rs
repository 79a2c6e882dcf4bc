//! All outputs of one run behind three calls: [`RunOutputs::new`], [`RunOutputs::observe`]
//! after a coupling step, [`RunOutputs::finish`] at the end; each writer on its own cadence.
//!
//! Layout of the run folder: `figures/` (centroids.csv, centroids.png, snapshot_t…s.png,
//! tau_…_t…s.png/.csv) and `vtk/` (fluid_NNNNNN.vti, particles_NNNNNN.vtp, fluid.pvd,
//! particles.pvd). The centroid CSV is rewritten at every snapshot too, so a killed run keeps it.

use std::path::{Path, PathBuf};

use fluid::{Boundaries, Grid};

use super::{
    CentroidSeries, Domain, FilterAxes, FluidFields, Particles, SizeClasses, SnapshotOptions,
    StressFilter, VtkSeries, equivalent_diameter_m, write_side_view,
};
use crate::CouplerError;

/// Cadences and sizes of the run outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputOptions {
    /// Centroid sample every this many coupling steps (0 = never). Default 10.
    pub centroid_every_steps: u64,
    /// VTK files every this many coupling steps (0 = never). Default 500.
    pub vtk_every_steps: u64,
    /// Side-view snapshot every this much simulated time, s (0 = never; the first at t = 0).
    /// Default 1.25 (a quarter of the 5 s wave period).
    pub snapshot_every_s: f64,
    /// Stress maps every this much simulated time, s (0 = never). Default 1.25 (phases 0, π/2,
    /// π, 3π/2 of the 5 s wave).
    pub stress_every_s: f64,
    /// Box-filter width of the stress maps, m. Default 0.0099 (the volume-weighted mean
    /// diameter of the seed mixture, DESIGN §2).
    pub filter_width_m: f64,
    /// Axes of the stress filter. Default [`FilterAxes::Horizontal`] (x–z).
    pub filter_axes: FilterAxes,
    /// Width of the snapshot and stress-map PNGs, px. Default 1000.
    pub figure_width_px: u32,
    /// Centroid samples reserved up front (no allocation in `observe` until exceeded). Default 100 000.
    pub centroid_capacity: usize,
}

impl Default for OutputOptions {
    fn default() -> Self {
        Self {
            centroid_every_steps: 10,
            vtk_every_steps: 500,
            snapshot_every_s: 1.25,
            stress_every_s: 1.25,
            filter_width_m: 0.0099,
            filter_axes: FilterAxes::Horizontal,
            figure_width_px: 1000,
            centroid_capacity: 100_000,
        }
    }
}

/// The schedule and series of a run's output writers, for a checkpoint: a resumed run picks up
/// the centroid series, the next snapshot and stress-map times, the figure list and the VTK
/// time series where the checkpoint left them.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutputsState {
    /// Centroid sample times, s.
    pub centroid_t_s: Vec<f64>,
    /// Centroid samples, row-major (sample, class), m.
    pub centroid_m: Vec<f64>,
    /// Time of the next side-view snapshot, s.
    pub next_snapshot_s: f64,
    /// Time of the next stress map, s.
    pub next_stress_s: f64,
    /// Figure files written so far.
    pub written: Vec<PathBuf>,
    /// VTK fluid series (time, file name in `vtk/`).
    pub vtk_fluid: Vec<(f64, String)>,
    /// VTK particle series (time, file name in `vtk/`).
    pub vtk_particles: Vec<(f64, String)>,
}

/// The writers of one run and their schedule.
#[derive(Debug)]
pub struct RunOutputs {
    figures: PathBuf,
    grid: Grid,
    bounds: Boundaries,
    opts: OutputOptions,
    classes: SizeClasses,
    diameters_m: Vec<f64>,
    class_of: Vec<usize>,
    centroids: CentroidSeries,
    stress: Option<StressFilter>,
    vtk: Option<VtkSeries>,
    next_snapshot_s: f64,
    next_stress_s: f64,
    written: Vec<PathBuf>,
}

impl RunOutputs {
    /// Outputs into `out_dir` for particles of volumes `volumes_m3` (run order), sorted into
    /// the classes of nominal diameters `class_diameters_m` by nearest volume-equivalent diameter.
    pub fn new(
        out_dir: &Path,
        grid: &Grid,
        bounds: &Boundaries,
        class_diameters_m: &[f64],
        volumes_m3: &[f64],
        opts: OutputOptions,
    ) -> Result<Self, CouplerError> {
        let classes = SizeClasses::new(class_diameters_m)?;
        if let Some(i) = volumes_m3.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(CouplerError::InvalidInput {
                what: "particle volumes for output".into(),
                detail: format!(
                    "particle {i} has volume {} m³; volumes must be finite and > 0",
                    volumes_m3[i]
                ),
            });
        }
        let diameters_m: Vec<f64> = volumes_m3.iter().map(|v| equivalent_diameter_m(*v)).collect();
        let mut class_of = vec![0; diameters_m.len()];
        classes.classify_all(&diameters_m, &mut class_of);
        let figures = out_dir.join("figures");
        super::ensure_parent(&figures.join("x"))?;
        let stress = if opts.stress_every_s > 0.0 {
            Some(StressFilter::new(grid, bounds, opts.filter_width_m, opts.filter_axes)?)
        } else {
            None
        };
        let vtk = if opts.vtk_every_steps > 0 {
            Some(VtkSeries::new(&out_dir.join("vtk"))?)
        } else {
            None
        };
        Ok(Self {
            figures,
            grid: *grid,
            bounds: *bounds,
            centroids: CentroidSeries::new(classes.clone(), opts.centroid_capacity),
            classes,
            diameters_m,
            class_of,
            stress,
            vtk,
            next_snapshot_s: 0.0,
            next_stress_s: 0.0,
            written: Vec::new(),
            opts,
        })
    }

    /// Whether [`RunOutputs::observe`] at `step`, `t_s` would use the fluid fields (a stress
    /// map or a VTK file is due), so the caller fetches them only then.
    pub fn wants_fluid(&self, step: u64, t_s: f64) -> bool {
        let o = &self.opts;
        let stress = self.stress.is_some() && t_s >= self.next_stress_s - 1e-9 * o.stress_every_s;
        let vtk = self.vtk.is_some() && step.is_multiple_of(o.vtk_every_steps);
        stress || vtk
    }

    /// The size class of each particle (run order).
    pub fn classes_of_particles(&self) -> &[usize] {
        &self.class_of
    }
    /// The centroid series so far.
    pub fn centroids(&self) -> &CentroidSeries {
        &self.centroids
    }

    /// Call after coupling step `step` (ending at `t_s`) with the particle positions (and
    /// velocities, for VTK) and, when the fluid state is at hand, its fields. Writes what is due.
    pub fn observe(
        &mut self,
        step: u64,
        t_s: f64,
        positions_m: &[f64],
        velocities_m_s: Option<&[f64]>,
        fluid: Option<&FluidFields>,
    ) -> Result<(), CouplerError> {
        let p = Particles {
            positions_m,
            diameters_m: &self.diameters_m,
            classes: &self.class_of,
            velocities_m_s,
        };
        let o = &self.opts;
        if o.centroid_every_steps > 0 && step.is_multiple_of(o.centroid_every_steps) {
            self.centroids.push(t_s, &p)?;
        }
        if o.snapshot_every_s > 0.0 && t_s >= self.next_snapshot_s - 1e-9 * o.snapshot_every_s {
            let opts = SnapshotOptions { width_px: o.figure_width_px, ..Default::default() };
            let snap = write_side_view(
                &self.figures,
                t_s,
                &p,
                &self.classes,
                &Domain::from_grid(&self.grid),
                &opts,
            )?;
            self.written.push(snap.path);
            while self.next_snapshot_s <= t_s + 1e-9 * o.snapshot_every_s {
                self.next_snapshot_s += o.snapshot_every_s;
            }
            if !self.centroids.is_empty() {
                self.centroids.write_csv(&self.figures.join("centroids.csv"))?;
            }
        }
        if let (Some(f), Some(filter)) = (fluid, self.stress.as_mut())
            && t_s >= self.next_stress_s - 1e-9 * o.stress_every_s
        {
            filter.compute(f.velocity_m_s, f.density_kg_m3)?;
            self.written.extend(filter.write_maps(
                &self.figures,
                t_s,
                o.figure_width_px.max(300),
            )?);
            while self.next_stress_s <= t_s + 1e-9 * o.stress_every_s {
                self.next_stress_s += o.stress_every_s;
            }
        }
        if let Some(vtk) = self.vtk.as_mut()
            && step.is_multiple_of(o.vtk_every_steps)
        {
            if let Some(f) = fluid {
                vtk.write_fluid(t_s, &self.grid, &self.bounds, f)?;
            }
            vtk.write_particles(t_s, &p, self.classes.len())?;
        }
        Ok(())
    }

    /// The writers' schedule and series now (see [`OutputsState`]).
    pub fn state(&self) -> OutputsState {
        let (centroid_t_s, centroid_m) = self.centroids.samples();
        let (vtk_fluid, vtk_particles) = match &self.vtk {
            Some(v) => v.entries(),
            None => (Vec::new(), Vec::new()),
        };
        OutputsState {
            centroid_t_s: centroid_t_s.to_vec(),
            centroid_m: centroid_m.to_vec(),
            next_snapshot_s: self.next_snapshot_s,
            next_stress_s: self.next_stress_s,
            written: self.written.clone(),
            vtk_fluid,
            vtk_particles,
        }
    }

    /// Continues from a saved [`OutputsState`] (a resumed run).
    pub fn restore(&mut self, s: OutputsState) -> Result<(), CouplerError> {
        self.centroids.restore(s.centroid_t_s, s.centroid_m)?;
        self.next_snapshot_s = s.next_snapshot_s;
        self.next_stress_s = s.next_stress_s;
        self.written = s.written;
        if let Some(v) = self.vtk.as_mut() {
            v.restore(s.vtk_fluid, s.vtk_particles);
        }
        Ok(())
    }

    /// Writes the centroid CSV and PNG; returns every figure file written by the run.
    pub fn finish(&mut self) -> Result<Vec<PathBuf>, CouplerError> {
        if !self.centroids.is_empty() {
            let csv = self.figures.join("centroids.csv");
            self.centroids.write_csv(&csv)?;
            let png = self.figures.join("centroids.png");
            self.centroids.write_png(
                &png,
                "concentration centroid of each size class",
                1000,
                650,
            )?;
            for f in [csv, png] {
                if !self.written.contains(&f) {
                    self.written.push(f);
                }
            }
        }
        Ok(self.written.clone())
    }
}

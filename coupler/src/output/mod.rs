//! Run outputs, written from caller-provided plain data: the paper's figures and ParaView files.
//!
//! - [`centroid`]: concentration centroid (mean height) of each size class over time, CSV + PNG
//!   (the paper's Fig. 2).
//! - [`snapshot`]: side view of the bed, particles as discs coloured by size class (Fig. 1).
//! - [`stress`]: the additional stress τ_ij of the resolved field coarse-grained by a
//!   grain-sized box filter (Fig. 3), maps as PNG + CSV.
//! - [`vtk`]: fluid field as VTK ImageData (.vti), particles as PolyData (.vtp), and .pvd time
//!   series rewritten at every step.
//! - [`run_outputs`]: all of the above behind `new` / `observe` / `finish`, for the driver.
//! - [`cells`]: cell-centred velocity from the MAC faces (shared by [`stress`] and [`vtk`]).
//! - [`plot`]: the PNG rasterising shared by the figures (plotters into an RGB buffer, embedded
//!   DejaVu Sans font, PNG encoding).
//!
//! Cost model: the writers are meant to be called every N coupling steps, outside the step
//! itself. [`centroid::CentroidSeries::push`] and [`stress::StressFilter::compute`] do not
//! allocate (the series reserves its capacity up front); the file writers reuse their own
//! buffers where the data are large (VTK) and allocate small things freely (figures).

pub mod cells;
pub mod centroid;
pub mod plot;
pub mod run_outputs;
pub mod snapshot;
pub mod stress;
pub mod vtk;

use std::path::Path;

use crate::CouplerError;

pub use centroid::CentroidSeries;
pub use run_outputs::{OutputOptions, OutputsState, RunOutputs};
pub use snapshot::{Snapshot, SnapshotOptions, write_side_view};
pub use stress::{FilterAxes, StressFilter};
pub use vtk::{FluidFields, VtkSeries};

/// A borrowed view of the particles at one instant; every array in the same particle order.
#[derive(Debug, Clone, Copy)]
pub struct Particles<'a> {
    /// Centre positions, m, interleaved `[x0, y0, z0, x1, …]` (y vertical).
    pub positions_m: &'a [f64],
    /// Diameters, m, one per particle (for a non-spherical particle, the volume-equivalent one).
    pub diameters_m: &'a [f64],
    /// Size class of each particle, an index into the run's [`SizeClasses`].
    pub classes: &'a [usize],
    /// Translational velocities, m/s, interleaved like the positions; optional (VTK only).
    pub velocities_m_s: Option<&'a [f64]>,
}

impl Particles<'_> {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.diameters_m.len()
    }
    /// Whether there is no particle.
    pub fn is_empty(&self) -> bool {
        self.diameters_m.is_empty()
    }
    /// Checks array lengths, finiteness and class indices against `n_classes`.
    pub fn validate(&self, n_classes: usize) -> Result<(), CouplerError> {
        let n = self.len();
        let bad = |detail: String| CouplerError::InvalidInput {
            what: "particles for output".into(),
            detail,
        };
        if self.positions_m.len() != 3 * n {
            return Err(bad(format!(
                "{} position values for {n} diameters; positions must be 3 per particle (x, y, z)",
                self.positions_m.len()
            )));
        }
        if self.classes.len() != n {
            return Err(bad(format!(
                "{} classes for {n} diameters; give one class per particle",
                self.classes.len()
            )));
        }
        if let Some(v) = self.velocities_m_s
            && v.len() != 3 * n
        {
            return Err(bad(format!(
                "{} velocity values for {n} particles; velocities must be 3 per particle",
                v.len()
            )));
        }
        if let Some(p) = self.positions_m.iter().position(|x| !x.is_finite()) {
            return Err(bad(format!(
                "position of particle {} is not finite ({})",
                p / 3,
                self.positions_m[p]
            )));
        }
        if let Some(p) = self.diameters_m.iter().position(|d| !(d.is_finite() && *d > 0.0)) {
            return Err(bad(format!(
                "diameter of particle {p} is {} m; it must be finite and > 0",
                self.diameters_m[p]
            )));
        }
        if let Some(p) = self.classes.iter().position(|&c| c >= n_classes) {
            return Err(bad(format!(
                "particle {p} has class {} but only {n_classes} size classes are defined (0..{n_classes})",
                self.classes[p]
            )));
        }
        Ok(())
    }
}

/// Diameters of the size classes of a run, m, in class order (e.g. 0.005, 0.010, 0.015).
#[derive(Debug, Clone, PartialEq)]
pub struct SizeClasses {
    /// Nominal diameter of each class, m.
    pub diameters_m: Vec<f64>,
}

impl SizeClasses {
    /// Classes with the given nominal diameters; each finite and > 0, at least one.
    pub fn new(diameters_m: &[f64]) -> Result<Self, CouplerError> {
        if diameters_m.is_empty() {
            return Err(CouplerError::InvalidInput {
                what: "size classes".into(),
                detail: "no class given; give at least one class diameter".into(),
            });
        }
        if let Some(d) = diameters_m.iter().find(|d| !(d.is_finite() && **d > 0.0)) {
            return Err(CouplerError::InvalidInput {
                what: "size classes".into(),
                detail: format!(
                    "class diameter {d} m; every class diameter must be finite and > 0"
                ),
            });
        }
        Ok(Self { diameters_m: diameters_m.to_vec() })
    }
    /// Number of classes.
    pub fn len(&self) -> usize {
        self.diameters_m.len()
    }
    /// Never true (validated non-empty).
    pub fn is_empty(&self) -> bool {
        self.diameters_m.is_empty()
    }
    /// The class whose nominal diameter is nearest (in log ratio) to `diameter_m`.
    pub fn classify(&self, diameter_m: f64) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (c, d) in self.diameters_m.iter().enumerate() {
            let e = (diameter_m / d).ln().abs();
            if e < best.0 {
                best = (e, c);
            }
        }
        best.1
    }
    /// Fills `classes` with [`SizeClasses::classify`] of each diameter (no allocation).
    pub fn classify_all(&self, diameters_m: &[f64], classes: &mut [usize]) {
        for (c, d) in classes.iter_mut().zip(diameters_m) {
            *c = self.classify(*d);
        }
    }
    /// Label of class `c` for legends and CSV headers, e.g. `d = 5.0 mm`.
    pub fn label(&self, c: usize) -> String {
        format!("d = {:.1} mm", self.diameters_m[c] * 1e3)
    }
}

/// Diameter of the sphere of volume `volume_m3`, m.
pub fn equivalent_diameter_m(volume_m3: f64) -> f64 {
    (6.0 * volume_m3 / std::f64::consts::PI).cbrt()
}

/// The box seen in the figures: low and high corners, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Domain {
    /// Low corner (x, y, z), m.
    pub lo_m: [f64; 3],
    /// High corner (x, y, z), m.
    pub hi_m: [f64; 3],
}

impl Domain {
    /// The box of a fluid grid.
    pub fn from_grid(grid: &fluid::Grid) -> Self {
        let e = grid.extent_m();
        let o = grid.origin_m;
        Self { lo_m: o, hi_m: [o[0] + e[0], o[1] + e[1], o[2] + e[2]] }
    }
    /// Checks that every side has positive finite length.
    pub fn validate(&self) -> Result<(), CouplerError> {
        for a in 0..3 {
            let (l, h) = (self.lo_m[a], self.hi_m[a]);
            if !(l.is_finite() && h.is_finite() && h > l) {
                return Err(CouplerError::InvalidInput {
                    what: "output domain".into(),
                    detail: format!(
                        "axis {a}: low {l} m, high {h} m; the high corner must exceed the low one"
                    ),
                });
            }
        }
        Ok(())
    }
}

/// Creates the parent folder of `path` if needed.
pub(crate) fn ensure_parent(path: &Path) -> Result<(), CouplerError> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|source| CouplerError::Io {
            action: "creating output folder".into(),
            path: dir.to_path_buf(),
            source,
        })?;
    }
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a reader (or a killed
/// run) never sees a half-written file.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CouplerError> {
    ensure_parent(path)?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|source| CouplerError::Io {
        action: "writing".into(),
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, path).map_err(|source| CouplerError::Io {
        action: "renaming temporary file onto".into(),
        path: path.to_path_buf(),
        source,
    })
}

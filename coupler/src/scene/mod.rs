//! Scenes: the TOML files that describe a run, their validation, and the embedded scenes.
//!
//! Entry points: [`load`] (an embedded scene name or a file path), [`from_text`], and
//! [`embedded::all`]. A [`LoadedScene`] has passed every check and carries the quantities
//! derived from it ([`Derived`]: oscillation amplitude, contact time, sub-steps, Δt estimate).

pub mod derive;
pub mod embedded;
mod parse;
pub mod reference;
pub mod summary;
pub mod to_dem;
pub mod types;
mod validate;

use std::fmt;
use std::path::{Path, PathBuf};

pub use derive::ShieldsDerivation;
pub use parse::scene_schema;
pub use types::*;
pub use validate::{MAX_CFL, MIN_CELLS_PER_DIAMETER};

use crate::CouplerError;

/// One problem found in a scene: the field (dotted path), what is wrong and how to fix it, and
/// where in the file it is (1-based line and column) when known.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneProblem {
    /// Dotted path of the field, e.g. `domain.cell_size_m` or `particles.list[3].position_m`;
    /// `<toml syntax>` for a syntax error, empty for the whole file.
    pub field: String,
    /// What is wrong, the value, the allowed range and why, in words.
    pub message: String,
    /// 1-based line in the file, when known.
    pub line: Option<usize>,
    /// 1-based column (characters) in the file, when known.
    pub column: Option<usize>,
}

impl SceneProblem {
    /// A problem with no location yet.
    pub fn new(field: &str, message: impl Into<String>) -> Self {
        Self { field: field.to_string(), message: message.into(), line: None, column: None }
    }
}

impl fmt::Display for SceneProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let (Some(l), Some(c)) = (self.line, self.column) {
            write!(f, "line {l}, column {c}: ")?;
        }
        if self.field.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}: {}", self.field, self.message)
        }
    }
}

/// Where a scene came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SceneOrigin {
    /// An embedded scene, by name.
    Embedded(String),
    /// A file on disk.
    File(PathBuf),
    /// Text given directly (tests, tools).
    Text,
}

impl fmt::Display for SceneOrigin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneOrigin::Embedded(n) => write!(f, "embedded scene '{n}'"),
            SceneOrigin::File(p) => write!(f, "{}", p.display()),
            SceneOrigin::Text => write!(f, "scene text"),
        }
    }
}

/// A size class of the particles of a scene (generated classes, or one per distinct diameter
/// and density of an explicit list or file).
#[derive(Debug, Clone, PartialEq)]
pub struct ClassInfo {
    /// Class name.
    pub name: String,
    /// Diameter, m.
    pub diameter_m: f64,
    /// Density, kg/m³.
    pub density_kg_m3: f64,
    /// Number of particles.
    pub count: u64,
}

/// The oscillatory forcing as the run uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct Oscillation {
    /// Free-stream velocity amplitude U, m/s (given or derived from the Shields number).
    pub velocity_amplitude_m_s: f64,
    /// Angular frequency Ω = 2π/T, rad/s.
    pub omega_rad_s: f64,
    /// Phase at t = 0, rad.
    pub phase_rad: f64,
    /// The Shields-number derivation, when the amplitude came from one.
    pub shields: Option<ShieldsDerivation>,
}

/// Quantities derived from a valid scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Derived {
    /// Domain lengths Lx, Ly, Lz, m.
    pub lengths_m: [f64; 3],
    /// Total number of fluid cells.
    pub cell_count: u64,
    /// Particle size classes (generated classes; per distinct diameter and density of a list;
    /// per class of a bed file). Empty when the scene has no particles.
    pub classes: Vec<ClassInfo>,
    /// Oscillatory forcing, when on.
    pub oscillation: Option<Oscillation>,
    /// Shortest contact period of the stiffest pair (normal contact time or tangential stick
    /// period, from `dem::ContactLaw::stable_step`), s.
    pub contact_time_s: Option<f64>,
    /// Stable DEM step t_c / C, s.
    pub dem_dt_s: Option<f64>,
    /// Velocity scale used for the CFL estimate (oscillation amplitude or terminal speed), m/s.
    pub velocity_scale_m_s: Option<f64>,
    /// Estimated fluid step: min(dt_max, CFL·Δ/U, Δ²/(6ν)), s (coupled scenes).
    pub fluid_dt_s: Option<f64>,
    /// Which limit sets `fluid_dt_s`: "CFL", "viscous" or "dt_max_s".
    pub fluid_dt_limit: &'static str,
    /// DEM sub-steps per fluid step at `fluid_dt_s` (coupled scenes with contacts).
    pub substeps: Option<u64>,
    /// Advice that does not make the scene invalid (e.g. a table of a switched-off term).
    pub notes: Vec<String>,
}

/// A scene that passed every check.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    /// The scene's content.
    pub scene: Scene,
    /// The TOML text it was read from (attached to logs).
    pub text: String,
    /// Where it came from.
    pub origin: SceneOrigin,
    /// Folder relative paths in the scene (the particle file) are resolved against.
    pub base_dir: PathBuf,
    /// Quantities derived from it.
    pub derived: Derived,
}

impl LoadedScene {
    /// The output folder: `override_dir`, else `output.dir`, else `runs/<name>`.
    pub fn output_dir(&self, override_dir: Option<&Path>) -> PathBuf {
        match (override_dir, &self.scene.output.dir) {
            (Some(d), _) => d.to_path_buf(),
            (None, Some(d)) => PathBuf::from(d),
            (None, None) => Path::new("runs").join(&self.scene.name),
        }
    }

    /// The particle file of `particles.file`, resolved against [`Self::base_dir`].
    pub fn particle_file(&self) -> Option<PathBuf> {
        self.scene.particles.file.as_ref().map(|f| self.base_dir.join(f))
    }
}

/// Parses and validates scene text. `base_dir` resolves relative paths in the scene.
pub fn from_text(
    text: &str,
    origin: SceneOrigin,
    base_dir: &Path,
) -> Result<LoadedScene, CouplerError> {
    let invalid = |problems| CouplerError::SceneInvalid { scene: origin.to_string(), problems };
    let scene = parse::parse_scene(text).map_err(invalid)?;
    let (mut problems, derived) = validate::validate(&scene, base_dir);
    if !problems.is_empty() {
        for p in &mut problems {
            if p.line.is_none()
                && let Some(span) = parse::locate(text, &p.field)
            {
                let (l, c) = parse::line_column(text, span.start);
                p.line = Some(l);
                p.column = Some(c);
            }
        }
        return Err(invalid(problems));
    }
    Ok(LoadedScene {
        scene,
        text: text.to_string(),
        origin,
        base_dir: base_dir.to_path_buf(),
        derived,
    })
}

/// Loads a scene by embedded name or file path. An argument that names an existing file, or
/// looks like a path (contains a `/` or ends in `.toml`), is read as a file; otherwise it must
/// be the name of an embedded scene.
pub fn load(name_or_path: &str) -> Result<LoadedScene, CouplerError> {
    let path = Path::new(name_or_path);
    let looks_like_path = name_or_path.contains('/')
        || name_or_path.contains(std::path::MAIN_SEPARATOR)
        || name_or_path.ends_with(".toml");
    if path.is_file() || looks_like_path {
        let text = std::fs::read_to_string(path)
            .map_err(|source| CouplerError::SceneRead { path: path.to_path_buf(), source })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        return from_text(&text, SceneOrigin::File(path.to_path_buf()), &base);
    }
    match embedded::get(name_or_path) {
        Some(e) => from_text(e.text, SceneOrigin::Embedded(e.name.to_string()), Path::new("")),
        None => Err(CouplerError::SceneNotFound {
            name: name_or_path.to_string(),
            known: embedded::names().join(", "),
        }),
    }
}

//! VTK XML output for ParaView: the fluid as ImageData (.vti, cell data), the particles as
//! PolyData (.vtp, point data) and one .pvd collection per kind, rewritten after every file.
//!
//! Data arrays are `format="binary"`: base64 of (UInt64 byte count, little-endian) followed by
//! the raw little-endian values, header and values encoded as one stream (VTK's uncompressed
//! inline binary). Every file, the .pvd included, is written to a temporary name and renamed,
//! so a killed run leaves a valid .pvd that lists every complete step.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use fluid::{Boundaries, FluidState, Grid};

use super::Particles;
use super::cells::{cell_velocity, compact_cells};
use crate::CouplerError;

/// The fluid fields to write, each in the padded layout of the grid (`Grid::len` values).
#[derive(Debug, Clone, Copy)]
pub struct FluidFields<'a> {
    /// Face velocities (`FaceField::c`), m/s; written cell-centred.
    pub velocity_m_s: &'a [Vec<f64>; 3],
    /// Pressure (hydrostatic part of the fluid removed), Pa.
    pub pressure_pa: &'a [f64],
    /// Mixture density ρ̄, kg/m³.
    pub density_kg_m3: &'a [f64],
    /// Solid fraction φ of each cell (0..1), if the caller has it.
    pub occupancy: Option<&'a [f64]>,
}

impl<'a> FluidFields<'a> {
    /// The fields of a fluid state, with an optional occupancy (padded layout).
    pub fn from_state(state: &'a FluidState, occupancy: Option<&'a [f64]>) -> Self {
        Self {
            velocity_m_s: &state.velocity_m_s.c,
            pressure_pa: &state.pressure_pa,
            density_kg_m3: &state.density_kg_m3,
            occupancy,
        }
    }
}

/// One .pvd collection: its path and the (time, file name) of each data set so far.
#[derive(Debug, Clone)]
struct Collection {
    path: PathBuf,
    entries: Vec<(f64, String)>,
}

impl Collection {
    fn write(&self, text: &mut String) -> Result<(), CouplerError> {
        text.clear();
        text.push_str("<?xml version=\"1.0\"?>\n");
        text.push_str("<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n");
        for (t, f) in &self.entries {
            let _ = writeln!(
                text,
                "    <DataSet timestep=\"{t}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        text.push_str("  </Collection>\n</VTKFile>\n");
        super::write_atomic(&self.path, text.as_bytes())
    }
}

/// Writes numbered .vti/.vtp files into one folder and keeps `fluid.pvd` and `particles.pvd`
/// up to date. Reuses its buffers: after the first call of each kind, writing allocates only
/// the growth of the collections.
#[derive(Debug, Clone)]
pub struct VtkSeries {
    dir: PathBuf,
    fluid: Collection,
    particles: Collection,
    text: String,
    bytes: Vec<u8>,
    cell_u: [Vec<f64>; 3],
    cell_s: Vec<f64>,
}

impl VtkSeries {
    /// A series writing into folder `dir` (created if missing). Existing .pvd files there are
    /// replaced on the first write.
    pub fn new(dir: &Path) -> Result<Self, CouplerError> {
        std::fs::create_dir_all(dir).map_err(|source| CouplerError::Io {
            action: "creating VTK output folder".into(),
            path: dir.to_path_buf(),
            source,
        })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            fluid: Collection { path: dir.join("fluid.pvd"), entries: Vec::new() },
            particles: Collection { path: dir.join("particles.pvd"), entries: Vec::new() },
            text: String::new(),
            bytes: Vec::new(),
            cell_u: [Vec::new(), Vec::new(), Vec::new()],
            cell_s: Vec::new(),
        })
    }
    /// Path of the fluid collection.
    pub fn fluid_pvd(&self) -> &Path {
        &self.fluid.path
    }
    /// Path of the particle collection.
    pub fn particles_pvd(&self) -> &Path {
        &self.particles.path
    }

    fn check_time(c: &Collection, t_s: f64, what: &str) -> Result<(), CouplerError> {
        if !t_s.is_finite() || c.entries.last().is_some_and(|e| t_s < e.0) {
            return Err(CouplerError::InvalidInput {
                what: format!("{what} VTK time"),
                detail: format!(
                    "t = {t_s} s; times must be finite and not decrease (last {:?})",
                    c.entries.last().map(|e| e.0)
                ),
            });
        }
        Ok(())
    }

    /// Appends base64 of (u64 byte count ‖ values) to `self.text`.
    fn push_f64(&mut self, values: impl ExactSizeIterator<Item = f64>) {
        self.bytes.clear();
        self.bytes.extend_from_slice(&((values.len() * 8) as u64).to_le_bytes());
        for v in values {
            self.bytes.extend_from_slice(&v.to_le_bytes());
        }
        base64::engine::general_purpose::STANDARD.encode_string(&self.bytes, &mut self.text);
    }
    fn push_i64(&mut self, values: impl ExactSizeIterator<Item = i64>) {
        self.bytes.clear();
        self.bytes.extend_from_slice(&((values.len() * 8) as u64).to_le_bytes());
        for v in values {
            self.bytes.extend_from_slice(&v.to_le_bytes());
        }
        base64::engine::general_purpose::STANDARD.encode_string(&self.bytes, &mut self.text);
    }
    fn open_array(&mut self, ty: &str, name: &str, comps: usize) {
        let _ = write!(
            self.text,
            "        <DataArray type=\"{ty}\" Name=\"{name}\" NumberOfComponents=\"{comps}\" format=\"binary\">\n          "
        );
    }
    fn close_array(&mut self) {
        self.text.push_str("\n        </DataArray>\n");
    }

    /// The fluid and particle series so far: (time, file name) each.
    #[allow(clippy::type_complexity)]
    pub fn entries(&self) -> (Vec<(f64, String)>, Vec<(f64, String)>) {
        (self.fluid.entries.clone(), self.particles.entries.clone())
    }

    /// Continues saved series (a resumed run): the next files are numbered after them, and the
    /// .pvd files are rewritten from them at the next write.
    pub fn restore(&mut self, fluid: Vec<(f64, String)>, particles: Vec<(f64, String)>) {
        self.fluid.entries = fluid;
        self.particles.entries = particles;
    }

    /// Writes `fluid_<n>.vti` (cell data: velocity_m_s, pressure_pa, density_kg_m3 and, if
    /// given, occupancy) at time `t_s` and rewrites `fluid.pvd`; returns the file's path.
    pub fn write_fluid(
        &mut self,
        t_s: f64,
        grid: &Grid,
        bounds: &Boundaries,
        f: &FluidFields,
    ) -> Result<PathBuf, CouplerError> {
        Self::check_time(&self.fluid, t_s, "fluid")?;
        grid.validate()?;
        let n = grid.cells();
        for v in &mut self.cell_u {
            v.resize(n, 0.0);
        }
        self.cell_s.resize(n, 0.0);
        cell_velocity(grid, bounds, f.velocity_m_s, &mut self.cell_u)?;
        // Validate the scalar fields before writing anything.
        compact_cells(grid, "pressure_pa", f.pressure_pa, &mut self.cell_s)?;
        compact_cells(grid, "density_kg_m3", f.density_kg_m3, &mut self.cell_s)?;
        if let Some(o) = f.occupancy {
            compact_cells(grid, "occupancy", o, &mut self.cell_s)?;
        }
        let name = format!("fluid_{:06}.vti", self.fluid.entries.len());
        let path = self.dir.join(&name);
        let [nx, ny, nz] = grid.n;
        let (o, d) = (grid.origin_m, grid.dx_m);
        self.text.clear();
        self.text.push_str("<?xml version=\"1.0\"?>\n");
        self.text.push_str(
            "<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n",
        );
        let _ = writeln!(
            self.text,
            "  <ImageData WholeExtent=\"0 {nx} 0 {ny} 0 {nz}\" Origin=\"{} {} {}\" Spacing=\"{d} {d} {d}\">",
            o[0], o[1], o[2]
        );
        let _ = writeln!(
            self.text,
            "    <FieldData>\n      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{t_s}</DataArray>\n    </FieldData>"
        );
        let _ = writeln!(self.text, "    <Piece Extent=\"0 {nx} 0 {ny} 0 {nz}\">");
        self.text.push_str("      <CellData Vectors=\"velocity_m_s\" Scalars=\"pressure_pa\">\n");
        self.open_array("Float64", "velocity_m_s", 3);
        let cu = std::mem::take(&mut self.cell_u);
        self.push_f64((0..3 * n).map(|q| cu[q % 3][q / 3]));
        self.cell_u = cu;
        self.close_array();
        let scalars: [(&str, Option<&[f64]>); 3] = [
            ("pressure_pa", Some(f.pressure_pa)),
            ("density_kg_m3", Some(f.density_kg_m3)),
            ("occupancy", f.occupancy),
        ];
        for (label, field) in scalars {
            if let Some(field) = field {
                let mut cs = std::mem::take(&mut self.cell_s);
                compact_cells(grid, label, field, &mut cs)?;
                self.open_array("Float64", label, 1);
                self.push_f64(cs.iter().copied());
                self.close_array();
                self.cell_s = cs;
            }
        }
        self.text.push_str("      </CellData>\n    </Piece>\n  </ImageData>\n</VTKFile>\n");
        super::write_atomic(&path, self.text.as_bytes())?;
        self.fluid.entries.push((t_s, name));
        self.fluid.write(&mut self.text)?;
        Ok(path)
    }

    /// Writes `particles_<n>.vtp` (points with diameter_m, radius_m, class and, if given,
    /// velocity_m_s) at time `t_s` and rewrites `particles.pvd`; returns the file's path.
    /// `n_classes` bounds the class indices.
    pub fn write_particles(
        &mut self,
        t_s: f64,
        p: &Particles,
        n_classes: usize,
    ) -> Result<PathBuf, CouplerError> {
        Self::check_time(&self.particles, t_s, "particle")?;
        p.validate(n_classes)?;
        let n = p.len();
        let name = format!("particles_{:06}.vtp", self.particles.entries.len());
        let path = self.dir.join(&name);
        self.text.clear();
        self.text.push_str("<?xml version=\"1.0\"?>\n");
        self.text.push_str(
            "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <PolyData>\n",
        );
        let _ = writeln!(
            self.text,
            "    <FieldData>\n      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{t_s}</DataArray>\n    </FieldData>"
        );
        let _ = writeln!(
            self.text,
            "    <Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">"
        );
        self.text.push_str("      <PointData Scalars=\"diameter_m\"");
        if p.velocities_m_s.is_some() {
            self.text.push_str(" Vectors=\"velocity_m_s\"");
        }
        self.text.push_str(">\n");
        self.open_array("Float64", "diameter_m", 1);
        self.push_f64(p.diameters_m.iter().copied());
        self.close_array();
        self.open_array("Float64", "radius_m", 1);
        self.push_f64(p.diameters_m.iter().map(|d| 0.5 * d));
        self.close_array();
        self.open_array("Int64", "class", 1);
        self.push_i64(p.classes.iter().map(|&c| c as i64));
        self.close_array();
        if let Some(v) = p.velocities_m_s {
            self.open_array("Float64", "velocity_m_s", 3);
            self.push_f64(v.iter().copied());
            self.close_array();
        }
        self.text.push_str("      </PointData>\n      <Points>\n");
        self.open_array("Float64", "Points", 3);
        self.push_f64(p.positions_m.iter().copied());
        self.close_array();
        self.text.push_str("      </Points>\n      <Verts>\n");
        self.open_array("Int64", "connectivity", 1);
        self.push_i64((0..n).map(|i| i as i64));
        self.close_array();
        self.open_array("Int64", "offsets", 1);
        self.push_i64((0..n).map(|i| i as i64 + 1));
        self.close_array();
        self.text.push_str("      </Verts>\n    </Piece>\n  </PolyData>\n</VTKFile>\n");
        super::write_atomic(&path, self.text.as_bytes())?;
        self.particles.entries.push((t_s, name));
        self.particles.write(&mut self.text)?;
        Ok(path)
    }
}

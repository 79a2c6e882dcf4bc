//! The additional stress of the coarse-grained resolved field (the paper's Fig. 3).
//!
//! # Definition
//!
//! Let ρ̄ be the mixture density and u_i the resolved velocity interpolated to the cell centres
//! ([`super::cells::cell_velocity`]). Let ⟨·⟩ be a discrete box (top-hat) filter over a window
//! of `2h+1` cells along each filtered axis (width W = (2h+1)Δ, chosen ≈ one grain diameter),
//! applied separably: along a periodic axis the window wraps round; along a wall axis it is cut
//! at the wall and the mean is taken over the cells it still covers. The Favre (density-weighted)
//! filtered velocity and the additional stress are
//!
//! ρ̂ = ⟨ρ̄⟩,   ũ_i = ⟨ρ̄ u_i⟩ / ρ̂,   τ_ij = ⟨ρ̄ u_i u_j⟩ / ρ̂ − ũ_i ũ_j,
//!
//! the stress that appears in the momentum equation of the coarse-grained field (per unit
//! filtered density, m²/s²; ρ̂ τ_ij is in Pa). It is 0 for a uniform velocity whatever the
//! density, and for a single Fourier mode u = a sin(kz) along a filtered axis it is
//! τ = a²/2 (1 − G(2k) cos 2kz) − a² G(k)² sin² kz, with the discrete box-filter gain
//! G(k) = sin((2h+1)kΔ/2) / ((2h+1) sin(kΔ/2)) (tested in `tests/tests/output_stress.rs`).
//!
//! The maps of the figure are spanwise (z) averages of τ_ij on the x–y plane.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use fluid::{Axis, Boundaries, Grid};
use plotters::prelude::*;

use super::cells::{cell_velocity, compact_cells};
use super::plot::{self, FONT, Frame, Image};
use crate::CouplerError;

/// Which axes the box filter acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterAxes {
    /// x and z (the homogeneous directions of the sheet flow); y is not filtered.
    Horizontal,
    /// x, y and z.
    All,
}

/// Index of τ_xx in [`StressFilter::tau`] components (order xx, yy, zz, xy, xz, yz).
pub const XX: usize = 0;
/// Index of τ_yy.
pub const YY: usize = 1;
/// Index of τ_zz.
pub const ZZ: usize = 2;
/// Index of τ_xy.
pub const XY: usize = 3;
/// Index of τ_xz.
pub const XZ: usize = 4;
/// Index of τ_yz.
pub const YZ: usize = 5;
/// Names of the six components, in index order.
pub const NAMES: [&str; 6] = ["xx", "yy", "zz", "xy", "xz", "yz"];
const PAIRS: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];

/// Box filter and Favre stress on a fixed grid; owns all scratch (allocated in [`Self::new`]),
/// so [`Self::compute`] does not allocate.
#[derive(Debug, Clone)]
pub struct StressFilter {
    grid: Grid,
    bounds: Boundaries,
    half: [usize; 3],
    /// Cell velocity, compact.
    u: [Vec<f64>; 3],
    /// Cell density, compact.
    rho: Vec<f64>,
    /// Filtered ρ̂.
    rho_hat: Vec<f64>,
    /// Filtered ⟨ρ u_i⟩ then ũ_i.
    u_tilde: [Vec<f64>; 3],
    /// τ_ij, the six components.
    tau: [Vec<f64>; 6],
    line: Vec<f64>,
    /// Spanwise averages: τ (6) then ρ̂, each nx·ny.
    slice: [Vec<f64>; 7],
}

impl StressFilter {
    /// A filter of width ≈ `width_m` (rounded to an odd number of cells, at least 1) on the
    /// axes `axes` of `grid`.
    pub fn new(
        grid: &Grid,
        bounds: &Boundaries,
        width_m: f64,
        axes: FilterAxes,
    ) -> Result<Self, CouplerError> {
        grid.validate()?;
        bounds.validate()?;
        if !(width_m.is_finite() && width_m > 0.0) {
            return Err(CouplerError::InvalidInput {
                what: "stress filter width_m".into(),
                detail: format!("{width_m} m; give a finite width > 0, about one grain diameter"),
            });
        }
        let cells = width_m / grid.dx_m;
        let h = ((cells - 1.0) / 2.0).round().max(0.0) as usize;
        let mut half = [h, h, h];
        if axes == FilterAxes::Horizontal {
            half[1] = 0;
        }
        for a in 0..3 {
            if 2 * half[a] + 1 > grid.n[a] {
                return Err(CouplerError::InvalidInput {
                    what: "stress filter width_m".into(),
                    detail: format!(
                        "{width_m} m is {} cells, wider than the {} cells of axis {a}; use a narrower filter",
                        2 * half[a] + 1,
                        grid.n[a]
                    ),
                });
            }
        }
        let n = grid.cells();
        let s = grid.n[0] * grid.n[1];
        let z = || vec![0.0; n];
        Ok(Self {
            grid: *grid,
            bounds: *bounds,
            half,
            u: [z(), z(), z()],
            rho: z(),
            rho_hat: z(),
            u_tilde: [z(), z(), z()],
            tau: [z(), z(), z(), z(), z(), z()],
            line: vec![0.0; *grid.n.iter().max().unwrap_or(&2)],
            slice: std::array::from_fn(|_| vec![0.0; s]),
        })
    }

    /// Half-widths of the window per axis, cells (window = 2h+1 cells).
    pub fn half_widths(&self) -> [usize; 3] {
        self.half
    }
    /// Filter width along x, m ((2h+1)Δ).
    pub fn width_m(&self) -> f64 {
        (2 * self.half[0] + 1) as f64 * self.grid.dx_m
    }

    /// Computes ρ̂, ũ and τ from the face velocities (`FaceField::c`) and the padded density.
    pub fn compute(
        &mut self,
        faces: &[Vec<f64>; 3],
        density_kg_m3: &[f64],
    ) -> Result<(), CouplerError> {
        cell_velocity(&self.grid, &self.bounds, faces, &mut self.u)?;
        compact_cells(&self.grid, "density_kg_m3", density_kg_m3, &mut self.rho)?;
        if let Some(c) = self.rho.iter().position(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(CouplerError::InvalidInput {
                what: "density_kg_m3".into(),
                detail: format!(
                    "cell {c} has density {}; densities must be finite and > 0",
                    self.rho[c]
                ),
            });
        }
        // ρ̂
        self.rho_hat.copy_from_slice(&self.rho);
        self.filter_field(FieldSel::RhoHat);
        // ũ_i = ⟨ρ u_i⟩ / ρ̂
        for a in 0..3 {
            for c in 0..self.rho.len() {
                self.u_tilde[a][c] = self.rho[c] * self.u[a][c];
            }
            self.filter_field(FieldSel::UTilde(a));
            for c in 0..self.rho.len() {
                self.u_tilde[a][c] /= self.rho_hat[c];
            }
        }
        // τ_ij = ⟨ρ u_i u_j⟩ / ρ̂ − ũ_i ũ_j
        for (m, &(i, j)) in PAIRS.iter().enumerate() {
            for c in 0..self.rho.len() {
                self.tau[m][c] = self.rho[c] * self.u[i][c] * self.u[j][c];
            }
            self.filter_field(FieldSel::Tau(m));
            for c in 0..self.rho.len() {
                self.tau[m][c] =
                    self.tau[m][c] / self.rho_hat[c] - self.u_tilde[i][c] * self.u_tilde[j][c];
            }
        }
        // Spanwise averages.
        let [nx, ny, nz] = self.grid.n;
        let s = nx * ny;
        for v in &mut self.slice {
            v.fill(0.0);
        }
        for k in 0..nz {
            for c in 0..s {
                for m in 0..6 {
                    self.slice[m][c] += self.tau[m][k * s + c];
                }
                self.slice[6][c] += self.rho_hat[k * s + c];
            }
        }
        let inv = 1.0 / nz as f64;
        for v in &mut self.slice {
            v.iter_mut().for_each(|x| *x *= inv);
        }
        Ok(())
    }

    /// Box-filters the selected field in place along each axis with a non-zero half-width.
    fn filter_field(&mut self, sel: FieldSel) {
        let [nx, ny, nz] = self.grid.n;
        let strides = [1, nx, nx * ny];
        for a in 0..3 {
            let h = self.half[a];
            if h == 0 {
                continue;
            }
            let n = self.grid.n[a];
            let periodic = self.bounds.is_periodic(Axis::ALL[a]);
            let st = strides[a];
            let f = match sel {
                FieldSel::RhoHat => &mut self.rho_hat,
                FieldSel::UTilde(i) => &mut self.u_tilde[i],
                FieldSel::Tau(m) => &mut self.tau[m],
            };
            let line = &mut self.line[..n];
            // Every line along axis a: its first cell has coordinate 0 along a.
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let l = [i, j, k];
                        if l[a] != 0 {
                            continue;
                        }
                        let start = i + nx * (j + ny * k);
                        for (m, v) in line.iter_mut().enumerate() {
                            *v = f[start + m * st];
                        }
                        // Running window sum: O(n) per line whatever the width.
                        let (ni, hi) = (n as isize, h as isize);
                        let at = |q: isize| -> Option<f64> {
                            if periodic {
                                Some(line[q.rem_euclid(ni) as usize])
                            } else if (0..ni).contains(&q) {
                                Some(line[q as usize])
                            } else {
                                None
                            }
                        };
                        let (mut sum, mut count) = (0.0, 0usize);
                        for q in -hi..=hi {
                            if let Some(v) = at(q) {
                                sum += v;
                                count += 1;
                            }
                        }
                        for m in 0..ni {
                            f[start + m as usize * st] = sum / count as f64;
                            if let Some(v) = at(m + hi + 1) {
                                sum += v;
                                count += 1;
                            }
                            if let Some(v) = at(m - hi) {
                                sum -= v;
                                count -= 1;
                            }
                        }
                    }
                }
            }
        }
    }

    /// τ component `m` (see [`XX`] … [`YZ`]) at cell (i, j, k), m²/s².
    pub fn tau(&self, m: usize, i: usize, j: usize, k: usize) -> f64 {
        self.tau[m][i + self.grid.n[0] * (j + self.grid.n[1] * k)]
    }
    /// Filtered density ρ̂ at cell (i, j, k), kg/m³.
    pub fn rho_hat(&self, i: usize, j: usize, k: usize) -> f64 {
        self.rho_hat[i + self.grid.n[0] * (j + self.grid.n[1] * k)]
    }
    /// Favre-filtered velocity component `a` at cell (i, j, k), m/s.
    pub fn u_tilde(&self, a: usize, i: usize, j: usize, k: usize) -> f64 {
        self.u_tilde[a][i + self.grid.n[0] * (j + self.grid.n[1] * k)]
    }
    /// Spanwise average of τ component `m` on the x–y plane, `i + nx j`, m²/s².
    pub fn slice(&self, m: usize) -> &[f64] {
        &self.slice[m]
    }

    /// The spanwise-averaged slice as CSV: `i,j,x_m,y_m,rho_hat_kg_m3,tau_xx_m2_s2,…,tau_yz_m2_s2`.
    pub fn slice_csv(&self) -> String {
        let [nx, ny, _] = self.grid.n;
        let mut s = String::from("i,j,x_m,y_m,rho_hat_kg_m3");
        for n in NAMES {
            let _ = write!(s, ",tau_{n}_m2_s2");
        }
        s.push('\n');
        for j in 0..ny {
            for i in 0..nx {
                let p = self.grid.cell_centre_m(i, j, 0);
                let c = i + nx * j;
                let _ = write!(s, "{i},{j},{},{},{}", p[0], p[1], self.slice[6][c]);
                for m in 0..6 {
                    let _ = write!(s, ",{}", self.slice[m][c]);
                }
                s.push('\n');
            }
        }
        s
    }

    /// Writes, into `dir`, the CSV `tau_t<time>s.csv` and heat maps `tau_<xx|yy|xy>_t<time>s.png`
    /// of the spanwise-averaged slice (call after [`Self::compute`]); returns the paths.
    pub fn write_maps(
        &self,
        dir: &Path,
        t_s: f64,
        width_px: u32,
    ) -> Result<Vec<PathBuf>, CouplerError> {
        if !(300..=8000).contains(&width_px) {
            return Err(CouplerError::InvalidInput {
                what: "stress map width_px".into(),
                detail: format!("{width_px} px; use 300..=8000"),
            });
        }
        let csv = dir.join(format!("tau_t{t_s:09.4}s.csv"));
        super::write_atomic(&csv, self.slice_csv().as_bytes())?;
        let mut out = vec![csv];
        for m in [XY, XX, YY] {
            let path = dir.join(format!("tau_{}_t{t_s:09.4}s.png", NAMES[m]));
            self.write_map(&path, m, t_s, width_px)?;
            out.push(path);
        }
        Ok(out)
    }

    /// Heat map of slice component `m` with a symmetric diverging scale ±max|τ| and a colour bar.
    pub fn write_map(
        &self,
        path: &Path,
        m: usize,
        t_s: f64,
        width_px: u32,
    ) -> Result<(), CouplerError> {
        plot::ensure_font(path)?;
        let [nx, ny, _] = self.grid.n;
        let o = self.grid.origin_m;
        let e = self.grid.extent_m();
        let (x0, x1) = (o[0] * 100.0, (o[0] + e[0]) * 100.0);
        let (y0, y1) = (o[1] * 100.0, (o[1] + e[1]) * 100.0);
        let vmax = self.slice[m]
            .iter()
            .fold(0.0f64, |a, v| if v.is_finite() { a.max(v.abs()) } else { a });
        let vmax = if vmax > 0.0 { vmax } else { 1.0 };
        const MARGIN: u32 = 12;
        const TOP: u32 = 44;
        const XL: u32 = 50;
        const YL: u32 = 60;
        const BAR: u32 = 170;
        let map_w = width_px - BAR;
        let plot_w = (map_w - 2 * MARGIN - YL) as f64;
        let plot_h = (plot_w * e[1] / e[0]).clamp(80.0, 8000.0);
        let h = plot_h.round() as u32 + TOP + MARGIN + XL;
        let mut img = Image::new(width_px, h);
        let (map, bar);
        {
            let err = plot::draw_err(path, "stress map");
            let root = BitMapBackend::with_buffer(&mut img.rgb, (width_px, h)).into_drawing_area();
            root.fill(&WHITE).map_err(&err)?;
            root.draw_text(
                &format!(
                    "τ_{} (m²/s²), spanwise mean, filter {:.2} cm, t = {t_s:.3} s",
                    NAMES[m],
                    self.width_m() * 100.0
                ),
                &(FONT, 20).into_font().color(&BLACK),
                (MARGIN as i32 + YL as i32, 10),
            )
            .map_err(&err)?;
            let (left, right) = root.split_horizontally(map_w);
            let mut chart = ChartBuilder::on(&left)
                .margin(MARGIN)
                .margin_top(TOP)
                .x_label_area_size(XL)
                .y_label_area_size(YL)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(&err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("x (cm)")
                .y_desc("y (cm)")
                .label_style((FONT, 15))
                .axis_desc_style((FONT, 17))
                .draw()
                .map_err(&err)?;
            let (rx, ry) = chart.plotting_area().get_pixel_range();
            map = Frame {
                px_x: (rx.start, rx.end),
                px_y: (ry.start, ry.end),
                x: (x0, x1),
                y: (y0, y1),
            };
            let mut cb = ChartBuilder::on(&right)
                .margin(MARGIN)
                .margin_top(TOP)
                .margin_left(20)
                .margin_right(30)
                .x_label_area_size(XL)
                .right_y_label_area_size(90)
                .build_cartesian_2d(0.0..1.0, -vmax..vmax)
                .map_err(&err)?;
            cb.configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .y_label_formatter(&|v| {
                    if v.abs() < 1e-9 * vmax { "0".into() } else { format!("{v:.2e}") }
                })
                .label_style((FONT, 14))
                .draw()
                .map_err(&err)?;
            let (bx, by) = cb.plotting_area().get_pixel_range();
            bar = Frame {
                px_x: (bx.start, bx.end),
                px_y: (by.start, by.end),
                x: (0.0, 1.0),
                y: (-vmax, vmax),
            };
            root.present().map_err(&err)?;
        }
        let (dx_cm, v) = (self.grid.dx_m * 100.0, &self.slice[m]);
        for py in map.px_y.0..map.px_y.1 {
            for px in map.px_x.0..map.px_x.1 {
                let (x, y) = map.to_data(px, py);
                let i = (((x - x0) / dx_cm).floor().max(0.0) as usize).min(nx - 1);
                let j = (((y - y0) / dx_cm).floor().max(0.0) as usize).min(ny - 1);
                img.put(px, py, plot::diverging(v[i + nx * j] / vmax));
            }
        }
        for py in bar.px_y.0..bar.px_y.1 {
            let (_, val) = bar.to_data(0, py);
            let c = plot::diverging(val / vmax);
            for px in bar.px_x.0..bar.px_x.1 {
                img.put(px, py, c);
            }
        }
        img.outline(map.px_x.0 - 1, map.px_y.0 - 1, map.px_x.1 + 1, map.px_y.1 + 1, 1, [0, 0, 0]);
        img.outline(bar.px_x.0 - 1, bar.px_y.0 - 1, bar.px_x.1 + 1, bar.px_y.1 + 1, 1, [0, 0, 0]);
        img.save_png(path)
    }
}

#[derive(Clone, Copy)]
enum FieldSel {
    RhoHat,
    UTilde(usize),
    Tau(usize),
}

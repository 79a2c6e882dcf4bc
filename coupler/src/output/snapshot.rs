//! Side view of the bed (the paper's Fig. 1): particles projected on the x–y plane as filled
//! discs coloured by size class, drawn back to front, with the domain outline and the time.
//!
//! The viewer looks along +z from z = −∞: a particle of larger z is farther away and is drawn
//! first, so nearer particles cover it. Axes are in cm with equal scales. x is periodic: a disc
//! that crosses the left or right edge of the domain is drawn again on the other side.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::plot::{self, FONT, Frame, Image};
use super::{Domain, Particles, SizeClasses};
use crate::CouplerError;

/// Options of [`write_side_view`].
#[derive(Debug, Clone, PartialEq)]
pub struct SnapshotOptions {
    /// Image width, px (the height follows from the domain's aspect ratio). Default 1000.
    pub width_px: u32,
    /// Text before the time in the title. Default "side view".
    pub title: String,
    /// File name prefix; the file is `<prefix>_t<seconds, 4 decimals, 9 wide>s.png`.
    /// Default "snapshot".
    pub prefix: String,
}

impl Default for SnapshotOptions {
    fn default() -> Self {
        Self { width_px: 1000, title: "side view".into(), prefix: "snapshot".into() }
    }
}

/// The file name of the snapshot at `t_s`, e.g. `snapshot_t0012.5000s.png`.
pub fn snapshot_name(prefix: &str, t_s: f64) -> String {
    format!("{prefix}_t{t_s:09.4}s.png")
}

const MARGIN: u32 = 12;
const TOP: u32 = 44;
const X_LABEL: u32 = 50;
const Y_LABEL: u32 = 60;

/// What [`write_side_view`] wrote: the file and where the domain lies in its pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// The PNG file.
    pub path: PathBuf,
    /// Pixel rectangle of the domain and its data coordinates (cm).
    pub frame: Frame,
}

/// Writes the side view at `t_s` into folder `dir`; returns the file's path and frame.
pub fn write_side_view(
    dir: &Path,
    t_s: f64,
    p: &Particles,
    classes: &SizeClasses,
    domain: &Domain,
    opts: &SnapshotOptions,
) -> Result<Snapshot, CouplerError> {
    p.validate(classes.len())?;
    domain.validate()?;
    if !(200..=8000).contains(&opts.width_px) {
        return Err(CouplerError::InvalidInput {
            what: "snapshot width_px".into(),
            detail: format!("{} px; use 200..=8000", opts.width_px),
        });
    }
    if !t_s.is_finite() {
        return Err(CouplerError::InvalidInput {
            what: "snapshot time".into(),
            detail: format!("t = {t_s} s is not finite"),
        });
    }
    let path = dir.join(snapshot_name(&opts.prefix, t_s));
    plot::ensure_font(&path)?;
    let (lx, ly) = (domain.hi_m[0] - domain.lo_m[0], domain.hi_m[1] - domain.lo_m[1]);
    let w = opts.width_px;
    let plot_w = (w - 2 * MARGIN - Y_LABEL) as f64;
    let plot_h = (plot_w * ly / lx).clamp(60.0, 8000.0);
    let h = plot_h.round() as u32 + TOP + MARGIN + X_LABEL;
    let (x0, x1) = (domain.lo_m[0] * 100.0, domain.hi_m[0] * 100.0);
    let (y0, y1) = (domain.lo_m[1] * 100.0, domain.hi_m[1] * 100.0);
    let mut img = Image::new(w, h);
    let frame;
    {
        let e = plot::draw_err(&path, "side view");
        let root = BitMapBackend::with_buffer(&mut img.rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        root.draw_text(
            &format!("{}, t = {t_s:.3} s", opts.title),
            &(FONT, 22).into_font().color(&BLACK),
            (MARGIN as i32 + Y_LABEL as i32, 10),
        )
        .map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(MARGIN)
            .margin_top(TOP)
            .x_label_area_size(X_LABEL)
            .y_label_area_size(Y_LABEL)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (cm)")
            .y_desc("y (cm)")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(&e)?;
        let (rx, ry) = chart.plotting_area().get_pixel_range();
        frame =
            Frame { px_x: (rx.start, rx.end), px_y: (ry.start, ry.end), x: (x0, x1), y: (y0, y1) };
        root.present().map_err(&e)?;
    }
    // Back to front: larger z first.
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by(|&a, &b| p.positions_m[3 * b + 2].total_cmp(&p.positions_m[3 * a + 2]));
    let s = frame.scale_x();
    for &i in &order {
        let (x, y) = (p.positions_m[3 * i] * 100.0, p.positions_m[3 * i + 1] * 100.0);
        let r_cm = 50.0 * p.diameters_m[i];
        let colour = plot::class_colour(p.classes[i]);
        let edge = [colour[0] / 2, colour[1] / 2, colour[2] / 2];
        let lx_cm = x1 - x0;
        for shift in [0.0, -lx_cm, lx_cm] {
            let xs = x + shift;
            if xs + r_cm < x0 || xs - r_cm > x1 {
                continue;
            }
            let (cx, cy) = frame.to_px(xs, y);
            let r = r_cm * s;
            img.fill_disc(cx, cy, r, edge, &frame);
            img.fill_disc(cx, cy, r - 1.0, colour, &frame);
        }
    }
    img.outline(
        frame.px_x.0 - 1,
        frame.px_y.0 - 1,
        frame.px_x.1 + 1,
        frame.px_y.1 + 1,
        2,
        [0, 0, 0],
    );
    img.save_png(&path)?;
    Ok(Snapshot { path, frame })
}

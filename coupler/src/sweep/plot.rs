//! The sweep's PNG: per error metric one log–log panel of |error| against wall time, one
//! marker per run labelled with its settings, the Pareto-front runs joined and highlighted.

use std::path::Path;

use plotters::prelude::*;

use super::{CaseSweep, Machine};
use crate::CouplerError;
use crate::output::plot::{self, FONT, Image};

/// Errors at or below this are drawn at this value (a log axis has no 0).
const ERROR_FLOOR: f64 = 1e-16;

const PANEL_W: u32 = 720;
const PANEL_H: u32 = 560;

fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    // Half a decade of margin either side (labels need room), at least one decade in all.
    let (mut lo, mut hi) = (lo / 10f64.powf(0.35), hi * 10f64.powf(0.35));
    if hi / lo < 10.0 {
        let mid = (lo * hi).sqrt();
        (lo, hi) = (mid / 10f64.sqrt(), mid * 10f64.sqrt());
    }
    (lo, hi)
}

/// Draws `sweep` into `path` (one panel per error axis, side by side).
pub fn write_png(path: &Path, sweep: &CaseSweep, machine: &Machine) -> Result<(), CouplerError> {
    let panels = sweep.errors.len().max(1) as u32;
    let (w, h) = (PANEL_W * panels, PANEL_H + 64);
    plot::ensure_font(path)?;
    let mut img = Image::new(w, h);
    {
        let e = plot::draw_err(path, "sweep plot");
        let root = BitMapBackend::with_buffer(&mut img.rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let root = root
            .titled(&format!("{}: |error| against wall time", sweep.case), (FONT, 18))
            .map_err(&e)?;
        let (top, root) = root.split_vertically(24);
        top.draw(&Text::new(
            format!(
                "red: Pareto front (no other run both faster and more accurate; errors within 0.1 % count as equal), joined; grey: dominated. {}",
                machine.describe()
            ),
            (10, 4),
            (FONT, 13),
        ))
        .map_err(&e)?;
        let areas = root.split_evenly((1, panels as usize));
        let front_colour = RGBColor(214, 39, 40);
        let other_colour = RGBColor(90, 90, 90);
        for (axis, area) in sweep.errors.iter().zip(areas.iter()) {
            let pts = sweep.points(axis);
            let front = sweep.front(axis);
            let (x0, x1) = log_range(pts.iter().map(|p| p.1));
            let (y0, y1) = log_range(pts.iter().map(|p| p.2.max(ERROR_FLOOR)));
            let mut chart = ChartBuilder::on(area)
                .caption(&axis.label, (FONT, 16))
                .margin(14)
                .x_label_area_size(45)
                .y_label_area_size(75)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(&e)?;
            chart
                .configure_mesh()
                .x_desc("wall time (s)")
                .y_desc("|error|")
                .y_label_formatter(&|v| format!("{v:.0e}"))
                .x_label_formatter(&|v| {
                    if *v >= 1.0 { format!("{v:.0}") } else { format!("{v:.0e}") }
                })
                .x_labels(6)
                .y_labels(8)
                .light_line_style(TRANSPARENT)
                .label_style((FONT, 13))
                .axis_desc_style((FONT, 15))
                .draw()
                .map_err(&e)?;
            let front_pts: Vec<(f64, f64)> = front
                .iter()
                .filter_map(|&i| pts.iter().find(|p| p.0 == i).map(|p| (p.1, p.2.max(ERROR_FLOOR))))
                .collect();
            chart
                .draw_series(LineSeries::new(front_pts.clone(), front_colour.stroke_width(2)))
                .map_err(&e)?;
            let others: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| !front.contains(&p.0))
                .map(|p| (p.1, p.2.max(ERROR_FLOOR)))
                .collect();
            chart
                .draw_series(
                    others.iter().map(|&(x, y)| Circle::new((x, y), 4, other_colour.filled())),
                )
                .map_err(&e)?;
            chart
                .draw_series(
                    front_pts.iter().map(|&(x, y)| Circle::new((x, y), 6, front_colour.filled())),
                )
                .map_err(&e)?;
            // Labels alternate above and below their markers in order of wall time, so runs
            // close in time do not print over each other.
            let mut by_time: Vec<&(usize, f64, f64)> = pts.iter().collect();
            by_time.sort_by(|a, b| a.1.total_cmp(&b.1));
            for (rank, &&(i, x, y)) in by_time.iter().enumerate() {
                let dy = if rank % 2 == 0 { -16 } else { 5 };
                let on = front.contains(&i);
                let style = TextStyle::from((FONT, 11).into_font()).color(if on {
                    &front_colour
                } else {
                    &other_colour
                });
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at((x, y.max(ERROR_FLOOR)))
                            + Text::new(sweep.rows[i].label.clone(), (7, dy), style),
                    ))
                    .map_err(&e)?;
            }
        }
        root.present().map_err(&e)?;
    }
    img.save_png(path)
}

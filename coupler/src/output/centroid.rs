//! Concentration centroid (mean height) of each size class over time: the paper's Fig. 2.
//!
//! Definition: for size class c at time t, ȳ_c(t) = Σ_{p∈c} V_p y_p / Σ_{p∈c} V_p, with
//! V_p = π d_p³ / 6 the particle volume and y_p the height of its centre (y vertical). This is
//! the centroid of the class's solid-volume concentration; for a class of equal diameters it is
//! the plain mean height. A class with no particle has centroid NaN (written as `NaN`).

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;

use super::plot::{self, FONT, Image};
use super::{Particles, SizeClasses};
use crate::CouplerError;

/// Volume-weighted mean height of each class: `out[c]` = Σ V y / Σ V over class c (NaN if the
/// class is empty). `sums` is scratch of length 2 · classes. No allocation.
pub fn centroids(
    p: &Particles,
    n_classes: usize,
    sums: &mut [f64],
    out: &mut [f64],
) -> Result<(), CouplerError> {
    p.validate(n_classes)?;
    if sums.len() != 2 * n_classes || out.len() != n_classes {
        return Err(CouplerError::InvalidInput {
            what: "centroid buffers".into(),
            detail: format!(
                "sums {} (need {}), out {} (need {n_classes})",
                sums.len(),
                2 * n_classes,
                out.len()
            ),
        });
    }
    sums.fill(0.0);
    for (i, (&d, &c)) in p.diameters_m.iter().zip(p.classes).enumerate() {
        let v = std::f64::consts::FRAC_PI_6 * d * d * d;
        sums[2 * c] += v * p.positions_m[3 * i + 1];
        sums[2 * c + 1] += v;
    }
    for c in 0..n_classes {
        out[c] = if sums[2 * c + 1] > 0.0 { sums[2 * c] / sums[2 * c + 1] } else { f64::NAN };
    }
    Ok(())
}

/// The time series of the class centroids, appended one sample at a time.
#[derive(Debug, Clone)]
pub struct CentroidSeries {
    classes: SizeClasses,
    t_s: Vec<f64>,
    /// Row-major: sample s, class c at `s · classes + c`, m.
    centroid_m: Vec<f64>,
    sums: Vec<f64>,
    row: Vec<f64>,
}

impl CentroidSeries {
    /// An empty series for `classes`, with room for `capacity` samples (so [`Self::push`]
    /// does not allocate until that many samples are held).
    pub fn new(classes: SizeClasses, capacity: usize) -> Self {
        let n = classes.len();
        Self {
            t_s: Vec::with_capacity(capacity),
            centroid_m: Vec::with_capacity(capacity * n),
            sums: vec![0.0; 2 * n],
            row: vec![0.0; n],
            classes,
        }
    }
    /// The size classes.
    pub fn classes(&self) -> &SizeClasses {
        &self.classes
    }
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }
    /// Whether no sample was pushed.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
    /// Sample times, s.
    pub fn times_s(&self) -> &[f64] {
        &self.t_s
    }
    /// Centroids of sample `s`, one per class, m.
    pub fn sample(&self, s: usize) -> &[f64] {
        let n = self.classes.len();
        &self.centroid_m[s * n..(s + 1) * n]
    }
    /// Centroid of class `c` over all samples (copied), m.
    pub fn class_series(&self, c: usize) -> Vec<f64> {
        (0..self.len()).map(|s| self.sample(s)[c]).collect()
    }
    /// Appends the centroids of `p` at time `t_s` (must not precede the last sample).
    pub fn push(&mut self, t_s: f64, p: &Particles) -> Result<(), CouplerError> {
        if !t_s.is_finite() || self.t_s.last().is_some_and(|&l| t_s < l) {
            return Err(CouplerError::InvalidInput {
                what: "centroid sample time".into(),
                detail: format!(
                    "t = {t_s} s after last sample {:?}; samples must be finite and in time order",
                    self.t_s.last()
                ),
            });
        }
        centroids(p, self.classes.len(), &mut self.sums, &mut self.row)?;
        self.t_s.push(t_s);
        self.centroid_m.extend_from_slice(&self.row);
        Ok(())
    }

    /// The samples: times, s, and the row-major (sample, class) centroids, m.
    pub fn samples(&self) -> (&[f64], &[f64]) {
        (&self.t_s, &self.centroid_m)
    }

    /// Replaces the samples by saved ones (a resumed run); errors if the rows do not match the
    /// classes or the times are not in order.
    pub fn restore(&mut self, t_s: Vec<f64>, centroid_m: Vec<f64>) -> Result<(), CouplerError> {
        let ordered = t_s.windows(2).all(|w| w[0] <= w[1]);
        if centroid_m.len() != t_s.len() * self.classes.len() || !ordered {
            return Err(CouplerError::InvalidInput {
                what: "saved centroid series".into(),
                detail: format!(
                    "{} values for {} samples of {} classes{}: the checkpoint is of another scene",
                    centroid_m.len(),
                    t_s.len(),
                    self.classes.len(),
                    if ordered { "" } else { ", times out of order" }
                ),
            });
        }
        self.t_s = t_s;
        self.centroid_m = centroid_m;
        Ok(())
    }

    /// CSV header: `t_s,ybar_m_d5.0mm,…` (one column per class, labelled by its diameter).
    fn header(&self) -> String {
        let mut h = String::from("t_s");
        for d in &self.classes.diameters_m {
            let _ = write!(h, ",ybar_m_d{:.1}mm", d * 1e3);
        }
        h
    }

    /// The series as CSV text (shortest round-trip float format).
    pub fn to_csv(&self) -> String {
        let mut s = self.header();
        s.push('\n');
        for i in 0..self.len() {
            let _ = write!(s, "{}", self.t_s[i]);
            for v in self.sample(i) {
                let _ = write!(s, ",{v}");
            }
            s.push('\n');
        }
        s
    }

    /// Writes the CSV to `path` (atomically: a killed run leaves the previous complete file).
    pub fn write_csv(&self, path: &Path) -> Result<(), CouplerError> {
        super::write_atomic(path, self.to_csv().as_bytes())
    }

    /// Parses a CSV written by [`Self::write_csv`] back into a series.
    pub fn read_csv(path: &Path) -> Result<Self, CouplerError> {
        let text = std::fs::read_to_string(path).map_err(|source| CouplerError::Io {
            action: "reading centroid CSV".into(),
            path: path.to_path_buf(),
            source,
        })?;
        let bad = |line: usize, detail: String| CouplerError::InvalidInput {
            what: format!("centroid CSV {} line {line}", path.display()),
            detail,
        };
        let mut lines = text.lines();
        let header = lines
            .next()
            .ok_or_else(|| bad(1, "empty file; expected a header `t_s,ybar_m_d…mm,…`".into()))?;
        let mut cols = header.split(',');
        if cols.next() != Some("t_s") {
            return Err(bad(1, format!("header `{header}` must start with `t_s`")));
        }
        let mut diameters = Vec::new();
        for c in cols {
            let d = c
                .strip_prefix("ybar_m_d")
                .and_then(|r| r.strip_suffix("mm"))
                .and_then(|r| r.parse::<f64>().ok())
                .ok_or_else(|| bad(1, format!("column `{c}` is not `ybar_m_d<diameter>mm`")))?;
            diameters.push(d * 1e-3);
        }
        let mut out = Self::new(SizeClasses::new(&diameters)?, 0);
        for (n, line) in lines.enumerate() {
            let vals: Result<Vec<f64>, _> = line.split(',').map(str::parse::<f64>).collect();
            let vals = vals.map_err(|e| bad(n + 2, format!("`{line}`: {e}")))?;
            if vals.len() != diameters.len() + 1 {
                return Err(bad(
                    n + 2,
                    format!("{} values, expected {}", vals.len(), diameters.len() + 1),
                ));
            }
            out.t_s.push(vals[0]);
            out.centroid_m.extend_from_slice(&vals[1..]);
        }
        Ok(out)
    }

    /// Line plot like the paper's Fig. 2: time (s) on x, mean height (cm) on y, one line per
    /// class in [`plot::class_colour`], with a legend. Needs at least one sample.
    pub fn write_png(
        &self,
        path: &Path,
        title: &str,
        width_px: u32,
        height_px: u32,
    ) -> Result<(), CouplerError> {
        if self.is_empty() {
            return Err(CouplerError::InvalidInput {
                what: "centroid plot".into(),
                detail: "no sample yet; push at least one sample before plotting".into(),
            });
        }
        if !(200..=8000).contains(&width_px) || !(150..=8000).contains(&height_px) {
            return Err(CouplerError::InvalidInput {
                what: "centroid plot size".into(),
                detail: format!("{width_px}×{height_px} px; use 200..=8000 × 150..=8000"),
            });
        }
        plot::ensure_font(path)?;
        let (mut t0, mut t1) = (self.t_s[0], self.t_s[self.len() - 1]);
        if t1 <= t0 {
            t0 -= 0.5;
            t1 += 0.5;
        }
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in self.centroid_m.iter().filter(|v| v.is_finite()) {
            y0 = y0.min(*v * 100.0);
            y1 = y1.max(*v * 100.0);
        }
        if !y0.is_finite() {
            (y0, y1) = (0.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.08).max(0.05);
        let (y0, y1) = (y0 - pad, y1 + pad);
        let mut img = Image::new(width_px, height_px);
        {
            let e = plot::draw_err(path, "centroid plot");
            let root =
                BitMapBackend::with_buffer(&mut img.rgb, (width_px, height_px)).into_drawing_area();
            root.fill(&WHITE).map_err(&e)?;
            let mut chart = ChartBuilder::on(&root)
                .caption(title, (FONT, 22))
                .margin(12)
                .x_label_area_size(45)
                .y_label_area_size(65)
                .build_cartesian_2d(t0..t1, y0..y1)
                .map_err(&e)?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc("mean height of class (cm)")
                .light_line_style(TRANSPARENT)
                .label_style((FONT, 15))
                .axis_desc_style((FONT, 17))
                .draw()
                .map_err(&e)?;
            let n = self.classes.len();
            for c in 0..n {
                let [r, g, b] = plot::class_colour(c);
                let colour = RGBColor(r, g, b);
                let pts: Vec<(f64, f64)> = (0..self.len())
                    .map(|s| (self.t_s[s], self.centroid_m[s * n + c] * 100.0))
                    .filter(|p| p.1.is_finite())
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, colour.stroke_width(3)))
                    .map_err(&e)?
                    .label(self.classes.label(c))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font((FONT, 15))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(&e)?;
            root.present().map_err(&e)?;
        }
        img.save_png(path)
    }
}

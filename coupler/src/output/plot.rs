//! PNG rasterising shared by the figures: embedded font, class colours, a diverging colour
//! scale, pixel fills into an RGB buffer and PNG encoding.
//!
//! Axes, ticks and text are drawn by `plotters` into a caller-held RGB buffer (its bitmap
//! backend, no `image` crate); text uses DejaVu Sans embedded from `coupler/assets/` (see
//! `coupler/assets/SOURCE.md`), so no system font is needed. Data pixels (discs, heat-map cells,
//! colour bars) are filled directly into the same buffer afterwards.

use std::path::Path;
use std::sync::OnceLock;

use crate::CouplerError;

/// The font family name under which the embedded font is registered with plotters.
pub const FONT: &str = "sans-serif";

static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static FONT_OK: OnceLock<bool> = OnceLock::new();

/// Registers the embedded font with plotters once per process.
pub fn ensure_font(path: &Path) -> Result<(), CouplerError> {
    let ok = *FONT_OK.get_or_init(|| {
        plotters::style::register_font(FONT, plotters::style::FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(CouplerError::Output {
            action: "loading the embedded font for".into(),
            path: path.to_path_buf(),
            detail:
                "coupler/assets/DejaVuSans.ttf is not a valid font (rebuild from a clean checkout)"
                    .into(),
        })
    }
}

/// Colours of the size classes (class 0 first), RGB; cycled for more classes. Chosen far
/// apart in hue (blue, orange, green, red, purple, brown) so the tests can find each one.
pub const CLASS_COLOURS: [[u8; 3]; 6] =
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75]];

/// The colour of class `c`.
pub fn class_colour(c: usize) -> [u8; 3] {
    CLASS_COLOURS[c % CLASS_COLOURS.len()]
}

/// Diverging blue–white–red scale: `s` in [−1, 1] (clamped) → RGB; −1 blue (59, 76, 192),
/// 0 white, +1 red (180, 4, 38), linear in each channel on either side.
pub fn diverging(s: f64) -> [u8; 3] {
    const NEG: [f64; 3] = [59.0, 76.0, 192.0];
    const POS: [f64; 3] = [180.0, 4.0, 38.0];
    let s = if s.is_finite() { s.clamp(-1.0, 1.0) } else { 0.0 };
    let end = if s < 0.0 { NEG } else { POS };
    let t = s.abs();
    let mut out = [0u8; 3];
    for c in 0..3 {
        out[c] = (255.0 + (end[c] - 255.0) * t).round() as u8;
    }
    out
}

/// An RGB image buffer, row-major, 3 bytes per pixel.
#[derive(Debug, Clone)]
pub struct Image {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// RGB bytes, `3 · width · height`.
    pub rgb: Vec<u8>,
}

/// A pixel rectangle `[x0, x1) × [y0, y1)` (y downwards) that data are drawn into, with the
/// data coordinates of its edges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Pixel columns.
    pub px_x: (i32, i32),
    /// Pixel rows (top, bottom).
    pub px_y: (i32, i32),
    /// Data x at the left and right edges.
    pub x: (f64, f64),
    /// Data y at the bottom and top edges.
    pub y: (f64, f64),
}

impl Frame {
    /// Pixel position (fractional) of data point (x, y).
    pub fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        let fx = (x - self.x.0) / (self.x.1 - self.x.0);
        let fy = (y - self.y.0) / (self.y.1 - self.y.0);
        (
            self.px_x.0 as f64 + fx * (self.px_x.1 - self.px_x.0) as f64,
            self.px_y.1 as f64 - fy * (self.px_y.1 - self.px_y.0) as f64,
        )
    }
    /// Pixels per data unit along x.
    pub fn scale_x(&self) -> f64 {
        (self.px_x.1 - self.px_x.0) as f64 / (self.x.1 - self.x.0)
    }
    /// Data coordinates of the centre of pixel (px, py).
    pub fn to_data(&self, px: i32, py: i32) -> (f64, f64) {
        let fx = (px as f64 + 0.5 - self.px_x.0 as f64) / (self.px_x.1 - self.px_x.0) as f64;
        let fy = (self.px_y.1 as f64 - (py as f64 + 0.5)) / (self.px_y.1 - self.px_y.0) as f64;
        (self.x.0 + fx * (self.x.1 - self.x.0), self.y.0 + fy * (self.y.1 - self.y.0))
    }
}

impl Image {
    /// A white image.
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, rgb: vec![255; 3 * width as usize * height as usize] }
    }
    /// Sets pixel (x, y) if inside the image.
    #[inline]
    pub fn put(&mut self, x: i32, y: i32, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let o = 3 * (y as usize * self.width as usize + x as usize);
            self.rgb[o..o + 3].copy_from_slice(&c);
        }
    }
    /// The colour of pixel (x, y); `None` outside.
    pub fn get(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x < self.width && y < self.height {
            let o = 3 * (y as usize * self.width as usize + x as usize);
            Some([self.rgb[o], self.rgb[o + 1], self.rgb[o + 2]])
        } else {
            None
        }
    }
    /// Fills the disc of centre (cx, cy) and radius r (px), clipped to `clip` = frame pixels.
    pub fn fill_disc(&mut self, cx: f64, cy: f64, r: f64, c: [u8; 3], clip: &Frame) {
        let r = r.max(0.7);
        let x0 = ((cx - r).floor() as i32).max(clip.px_x.0);
        let x1 = ((cx + r).ceil() as i32).min(clip.px_x.1 - 1);
        let y0 = ((cy - r).floor() as i32).max(clip.px_y.0);
        let y1 = ((cy + r).ceil() as i32).min(clip.px_y.1 - 1);
        let r2 = r * r;
        for y in y0..=y1 {
            let dy = y as f64 + 0.5 - cy;
            for x in x0..=x1 {
                let dx = x as f64 + 0.5 - cx;
                if dx * dx + dy * dy <= r2 {
                    self.put(x, y, c);
                }
            }
        }
    }
    /// Draws the outline of a pixel rectangle, `w` px thick, inside `[x0, x1) × [y0, y1)`.
    pub fn outline(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, w: i32, c: [u8; 3]) {
        for y in y0..y1 {
            for x in x0..x1 {
                if x < x0 + w || x >= x1 - w || y < y0 + w || y >= y1 - w {
                    self.put(x, y, c);
                }
            }
        }
    }
    /// Encodes as an 8-bit RGB PNG and writes it to `path` (via a temporary file).
    pub fn save_png(&self, path: &Path) -> Result<(), CouplerError> {
        let mut bytes = Vec::with_capacity(self.rgb.len() / 4 + 1024);
        {
            let mut enc = png::Encoder::new(&mut bytes, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let err = |e: png::EncodingError| CouplerError::Output {
                action: "encoding PNG".into(),
                path: path.to_path_buf(),
                detail: e.to_string(),
            };
            let mut w = enc.write_header().map_err(err)?;
            w.write_image_data(&self.rgb).map_err(err)?;
            w.finish().map_err(err)?;
        }
        super::write_atomic(path, &bytes)
    }
}

/// Maps a plotters error to [`CouplerError::Output`].
pub fn draw_err<E: std::fmt::Display>(
    path: &Path,
    what: &str,
) -> impl Fn(E) -> CouplerError + use<E> {
    let (what, path) = (what.to_string(), path.to_path_buf());
    move |e| CouplerError::Output {
        action: format!("drawing {what} into"),
        path: path.clone(),
        detail: e.to_string(),
    }
}

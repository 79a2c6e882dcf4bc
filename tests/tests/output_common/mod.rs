//! Helpers shared by the output_* tests: a scratch folder and a PNG reader.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A fresh, empty scratch folder for test `name`.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cosim_output_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir is writable");
    d
}

/// A decoded 8-bit RGB PNG.
pub struct Png {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Png {
    /// Reads and decodes `path` (panics with the reason if it is not an 8-bit RGB PNG).
    pub fn read(path: &Path) -> Png {
        let f =
            std::fs::File::open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
        let dec = png::Decoder::new(std::io::BufReader::new(f));
        let mut r =
            dec.read_info().unwrap_or_else(|e| panic!("PNG header of {}: {e}", path.display()));
        let mut buf = vec![0; r.output_buffer_size().expect("image size fits in memory")];
        let info = r
            .next_frame(&mut buf)
            .unwrap_or_else(|e| panic!("PNG data of {}: {e}", path.display()));
        assert_eq!(info.color_type, png::ColorType::Rgb, "{} is RGB", path.display());
        assert_eq!(info.bit_depth, png::BitDepth::Eight, "{} is 8-bit", path.display());
        buf.truncate(info.buffer_size());
        Png { width: info.width, height: info.height, rgb: buf }
    }
    /// Colour of pixel (x, y).
    pub fn at(&self, x: u32, y: u32) -> [u8; 3] {
        let o = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[o], self.rgb[o + 1], self.rgb[o + 2]]
    }
    /// Pixels of exactly colour `c` within columns `x0..x1`: count and mean row.
    pub fn find(&self, c: [u8; 3], x0: u32, x1: u32) -> (usize, f64) {
        self.find_rect(c, x0, x1, 0, self.height)
    }
    /// Pixels of exactly colour `c` within `[x0, x1) × [y0, y1)`: count and mean row.
    pub fn find_rect(&self, c: [u8; 3], x0: u32, x1: u32, y0: u32, y1: u32) -> (usize, f64) {
        let (mut n, mut sum) = (0usize, 0.0);
        for y in y0..y1.min(self.height) {
            for x in x0..x1.min(self.width) {
                if self.at(x, y) == c {
                    n += 1;
                    sum += y as f64;
                }
            }
        }
        (n, if n > 0 { sum / n as f64 } else { f64::NAN })
    }
}

//! Uniform staggered (MAC) grid: sizes, boundaries, the padded array layout and its index helpers.
//!
//! # Array layout (every field of the crate uses it)
//!
//! All fields — the three face-velocity components, pressure, density, forces, accelerations —
//! are flat `Vec<f64>` of length [`Grid::len`] = (nx+2)(ny+2)(nz+2): the cells plus ONE ghost
//! layer on every side. x varies fastest, then y, then z. Padded indices run 0..n+2 per axis;
//! the index of a logical location `(i, j, k)` (each in `0..=n`) is
//! `(i+1) + (nx+2)·((j+1) + (ny+2)·(k+1))`, see [`Grid::index`].
//!
//! - Cell centre `(i, j, k)`, `i in 0..nx`: position origin + ((i+½)Δ, (j+½)Δ, (k+½)Δ).
//!   Pressure and density live here.
//! - u at x-face `(i, j, k)`: the LEFT (low-x) face of cell `(i, j, k)`, position
//!   origin + (iΔ, (j+½)Δ, (k+½)Δ). v at the low-y face: (iΔ+½Δ, jΔ, kΔ+½Δ) etc.
//! - Periodic axis: faces `0..n` are unknowns; face `n` is the ghost copy of face 0.
//! - Wall axis (no-slip or free-slip): face 0 (low wall) and face `n` (high wall, stored in the
//!   high ghost slot) hold the wall-normal velocity, always 0; faces `1..n` are unknowns.
//! - Ghost slots are owned by the solver: it refills them at the start of every stage, so a
//!   caller writes only the interior (cells `0..n`, faces as above) and may ignore ghosts.

use crate::FluidError;

/// Index of a Cartesian axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Axis {
    /// Streamwise x (direction of the oscillatory forcing).
    X = 0,
    /// Vertical y (gravity acts in −y).
    Y = 1,
    /// Spanwise z.
    Z = 2,
}

impl Axis {
    /// The three axes in order.
    pub const ALL: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Condition on one face of the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BoundaryKind {
    /// Periodic: both faces of the axis must be periodic.
    Periodic,
    /// No-slip wall: all velocity components vanish on the wall.
    NoSlip,
    /// Free-slip wall: zero normal velocity and zero tangential stress.
    FreeSlip,
}

/// Boundary conditions of the six faces: `low[a]` at the low end of axis `a`, `high[a]` at the
/// high end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Boundaries {
    /// Low faces (x = x0, y = y0, z = z0).
    pub low: [BoundaryKind; 3],
    /// High faces (x = x0 + nxΔ, …).
    pub high: [BoundaryKind; 3],
}

impl Boundaries {
    /// All six faces periodic.
    pub fn periodic() -> Self {
        Self { low: [BoundaryKind::Periodic; 3], high: [BoundaryKind::Periodic; 3] }
    }
    /// Closed box: all six faces no-slip walls.
    pub fn closed_box() -> Self {
        Self { low: [BoundaryKind::NoSlip; 3], high: [BoundaryKind::NoSlip; 3] }
    }
    /// Sheet flow: periodic x and z, no-slip bottom (low y), free-slip top (high y).
    pub fn sheet_flow() -> Self {
        use BoundaryKind::*;
        Self { low: [Periodic, NoSlip, Periodic], high: [Periodic, FreeSlip, Periodic] }
    }
    /// Whether axis `a` is periodic.
    pub fn is_periodic(&self, a: Axis) -> bool {
        self.low[a.index()] == BoundaryKind::Periodic
    }
    /// Checks that periodic faces come in pairs.
    pub fn validate(&self) -> Result<(), FluidError> {
        for a in Axis::ALL {
            let (l, h) = (self.low[a.index()], self.high[a.index()]);
            if (l == BoundaryKind::Periodic) != (h == BoundaryKind::Periodic) {
                return Err(FluidError::InvalidParameter {
                    field: format!("boundaries.{:?}", a),
                    value: format!("low {l:?}, high {h:?}"),
                    allowed: "both faces Periodic, or both walls".into(),
                    reason: "a periodic axis wraps round: one side cannot be a wall".into(),
                });
            }
        }
        Ok(())
    }
}

/// A uniform grid of cubic cells.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Grid {
    /// Cell counts (nx, ny, nz).
    pub n: [usize; 3],
    /// Cell size Δ, m.
    pub dx_m: f64,
    /// Position of the low corner of the box, m.
    pub origin_m: [f64; 3],
}

impl Grid {
    /// A grid with `n` cells of size `dx_m`, low corner at `origin_m`; validated.
    pub fn new(n: [usize; 3], dx_m: f64, origin_m: [f64; 3]) -> Result<Self, FluidError> {
        let g = Self { n, dx_m, origin_m };
        g.validate()?;
        Ok(g)
    }

    /// Checks sizes and spacing.
    pub fn validate(&self) -> Result<(), FluidError> {
        for a in Axis::ALL {
            let n = self.n[a.index()];
            if !(2..=1 << 16).contains(&n) {
                return Err(FluidError::InvalidParameter {
                    field: format!("grid.n[{}]", a.index()),
                    value: n.to_string(),
                    allowed: "2 ..= 65536".into(),
                    reason: "the stencils need two cells per axis".into(),
                });
            }
        }
        if !(self.dx_m.is_finite() && self.dx_m > 0.0) {
            return Err(FluidError::InvalidParameter {
                field: "grid.dx_m".into(),
                value: self.dx_m.to_string(),
                allowed: "finite and > 0".into(),
                reason: "cell size".into(),
            });
        }
        if self.origin_m.iter().any(|o| !o.is_finite()) {
            return Err(FluidError::InvalidParameter {
                field: "grid.origin_m".into(),
                value: format!("{:?}", self.origin_m),
                allowed: "finite".into(),
                reason: "position of the box".into(),
            });
        }
        Ok(())
    }

    /// Number of cells nx·ny·nz.
    pub fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }
    /// Padded sizes (nx+2, ny+2, nz+2).
    pub fn padded(&self) -> [usize; 3] {
        [self.n[0] + 2, self.n[1] + 2, self.n[2] + 2]
    }
    /// Length of every field array, (nx+2)(ny+2)(nz+2).
    pub fn len(&self) -> usize {
        let p = self.padded();
        p[0] * p[1] * p[2]
    }
    /// Never true (a grid has at least 2 cells per axis); present for clippy's `len` rule.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Strides of the padded layout along x, y, z: (1, nx+2, (nx+2)(ny+2)).
    pub fn strides(&self) -> [usize; 3] {
        let p = self.padded();
        [1, p[0], p[0] * p[1]]
    }
    /// Flat index of logical location `(i, j, k)`, each `0..=n` (the value `n` reaches the high
    /// ghost slot, which holds the high wall face for a wall axis).
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        let s = self.strides();
        (i + 1) + s[1] * (j + 1) + s[2] * (k + 1)
    }
    /// Inverse of the padded index: padded (ip, jp, kp) each in `0..n+2` (logical = padded − 1).
    #[inline]
    pub fn padded_coords(&self, id: usize) -> [usize; 3] {
        let s = self.strides();
        [id % s[1], (id / s[1]) % (self.n[1] + 2), id / s[2]]
    }
    /// Physical size of the box along each axis, m.
    pub fn extent_m(&self) -> [f64; 3] {
        [self.n[0] as f64 * self.dx_m, self.n[1] as f64 * self.dx_m, self.n[2] as f64 * self.dx_m]
    }
    /// Position of the centre of cell `(i, j, k)`, m.
    pub fn cell_centre_m(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        let d = self.dx_m;
        [
            self.origin_m[0] + (i as f64 + 0.5) * d,
            self.origin_m[1] + (j as f64 + 0.5) * d,
            self.origin_m[2] + (k as f64 + 0.5) * d,
        ]
    }
    /// Position of the face carrying velocity component `axis` at logical `(i, j, k)`: the
    /// low face of cell `(i, j, k)` normal to `axis`, m.
    pub fn face_centre_m(&self, axis: Axis, i: usize, j: usize, k: usize) -> [f64; 3] {
        let mut p = self.cell_centre_m(i, j, k);
        p[axis.index()] -= 0.5 * self.dx_m;
        p
    }
    /// Range of logical face indices along `axis` that are unknowns of velocity component
    /// `axis` (the wall faces are excluded; they stay 0).
    pub fn face_range(&self, axis: Axis, b: &Boundaries) -> std::ops::Range<usize> {
        if b.is_periodic(axis) { 0..self.n[axis.index()] } else { 1..self.n[axis.index()] }
    }
}

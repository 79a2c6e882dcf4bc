//! Occupancy: the fraction of each fluid control volume (cell centres and the three staggered
//! face locations) covered by each particle, stored sparsely as (particle, cell, fraction).
//!
//! Spheres are integrated exactly: a cell whose control volume lies inside the sphere is 1,
//! one outside is skipped, and a cut cell gets the sphere–box intersection volume in closed
//! form, as a signed sum (inclusion–exclusion over its corners, mirrored into the orthants
//! facing away from the centre) of ball volumes in orthants {x>a, y>b, z>c}, a, b, c ≥ 0.
//! Those orthant volumes come from tables over the particle's bounding box (2-D tables of atan
//! terms, then a few flops per vertex, shared by the cells around each vertex), so a particle
//! costs O(n²) transcendentals for n cells across.
//! The result agrees with a converged quadrature to 3e-13 of a cell or better for r/Δ ≤ 8
//! (tests), conserves the sphere volume to round-off and is a smooth function of the particle
//! position (no sampling noise as the particle crosses cells). Slivers below 1e-9 of a cell,
//! where the signed sum's round-off would dominate, use the quadrature [`sphere_box_volume`]; [`compute_reference`] keeps the
//! former all-quadrature routine for tests and the benchmark (`benches/occupancy.rs`).
//! General shapes are sampled with point-inside queries (`samples_per_axis`³ points per cell).
//! Periodic axes wrap; on wall axes control volumes outside the domain are dropped. Only the
//! cells inside a particle's bounding box are visited. Particles are processed in parallel
//! (rayon) into per-chunk buffers joined in particle order, so the output does not depend on
//! the thread count.

use rayon::prelude::*;

use crate::CouplerError;

/// Uniform staggered (MAC) grid description, sent by the fluid side at the handshake.
///
/// Cell (i, j, k) spans `origin_m + [i, i+1]·spacing_m` along each axis; its centre holds the
/// pressure and ρ̄. The x-velocity of face (i, j, k) sits at
/// `origin_m + (i, j+½, k+½)·spacing_m` (likewise y, z). On a periodic axis there are `n` faces
/// along that axis (face `n` is face 0); on a wall axis there are `n + 1` (faces 0 and `n` on the
/// walls).
#[derive(Debug, Clone, PartialEq)]
pub struct GridSpec {
    /// Number of cells along x, y, z.
    pub n: [usize; 3],
    /// Cell size Δ, m (cubic cells).
    pub spacing_m: f64,
    /// Position of the domain corner (lowest x, y, z), m.
    pub origin_m: [f64; 3],
    /// Whether each axis is periodic (otherwise bounded by walls).
    pub periodic: [bool; 3],
}

/// A grid location where a field lives: cell centres or one of the three staggered faces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// Cell centres (pressure, ρ̄, φ for eq. 4).
    Centre,
    /// Faces normal to axis 0, 1 or 2 (velocity component of that axis).
    Face(usize),
}

/// The four locations in storage order: centre, x-faces, y-faces, z-faces.
pub const LOCATIONS: [Location; 4] =
    [Location::Centre, Location::Face(0), Location::Face(1), Location::Face(2)];

impl Location {
    /// Storage index 0..4 (centre, x-face, y-face, z-face).
    pub fn index(self) -> usize {
        match self {
            Location::Centre => 0,
            Location::Face(a) => 1 + a,
        }
    }

    /// Offset of index (0,0,0) from the domain origin, in cells.
    fn offset(self) -> [f64; 3] {
        match self {
            Location::Centre => [0.5; 3],
            Location::Face(a) => {
                let mut o = [0.5; 3];
                o[a] = 0.0;
                o
            }
        }
    }
}

impl GridSpec {
    /// Checks the grid is usable: positive finite spacing, at least one cell per axis, and
    /// linear indices that fit in `u32` (the sparse occupancy stores cell indices as `u32`).
    pub fn validate(&self) -> Result<(), CouplerError> {
        if !(self.spacing_m.is_finite() && self.spacing_m > 0.0) {
            return Err(CouplerError::InvalidInput {
                what: "grid.spacing_m".into(),
                detail: format!(
                    "{} is not a positive finite length; give the cell size in m",
                    self.spacing_m
                ),
            });
        }
        if self.n.contains(&0) {
            return Err(CouplerError::InvalidInput {
                what: "grid.n".into(),
                detail: format!(
                    "{:?} has an axis with no cells; every axis needs at least 1",
                    self.n
                ),
            });
        }
        let faces: usize = (self.n[0] + 1) * (self.n[1] + 1) * (self.n[2] + 1);
        if faces >= u32::MAX as usize {
            return Err(CouplerError::InvalidInput {
                what: "grid.n".into(),
                detail: format!("{:?} has more than 2^32 cells; use a coarser grid", self.n),
            });
        }
        if self.origin_m.iter().any(|o| !o.is_finite()) {
            return Err(CouplerError::InvalidInput {
                what: "grid.origin_m".into(),
                detail: format!("{:?} is not finite", self.origin_m),
            });
        }
        Ok(())
    }

    /// Number of points of `loc` along each axis.
    pub fn dims(&self, loc: Location) -> [usize; 3] {
        let mut d = self.n;
        if let Location::Face(a) = loc
            && !self.periodic[a]
        {
            d[a] += 1;
        }
        d
    }

    /// Number of points of `loc`.
    pub fn len(&self, loc: Location) -> usize {
        let d = self.dims(loc);
        d[0] * d[1] * d[2]
    }

    /// Whether the grid has no cells (never true for a validated grid).
    pub fn is_empty(&self) -> bool {
        self.n.contains(&0)
    }

    /// Linear index of `idx` at `loc`: `i + nx·(j + ny·k)` with the dims of `loc`.
    #[inline]
    pub fn linear(&self, loc: Location, idx: [usize; 3]) -> usize {
        let d = self.dims(loc);
        idx[0] + d[0] * (idx[1] + d[1] * idx[2])
    }

    /// Inverse of [`GridSpec::linear`].
    #[inline]
    pub fn unlinear(&self, loc: Location, lin: usize) -> [usize; 3] {
        let d = self.dims(loc);
        [lin % d[0], (lin / d[0]) % d[1], lin / (d[0] * d[1])]
    }

    /// Physical position of point `idx` of `loc`, m.
    #[inline]
    pub fn position(&self, loc: Location, idx: [usize; 3]) -> [f64; 3] {
        let o = loc.offset();
        std::array::from_fn(|a| self.origin_m[a] + (idx[a] as f64 + o[a]) * self.spacing_m)
    }

    /// Domain length along each axis, m.
    pub fn length_m(&self) -> [f64; 3] {
        std::array::from_fn(|a| self.n[a] as f64 * self.spacing_m)
    }

    /// Minimum-image form of a separation vector (periodic axes only).
    #[inline]
    pub fn min_image(&self, mut d: [f64; 3]) -> [f64; 3] {
        for a in 0..3 {
            if self.periodic[a] {
                let l = self.n[a] as f64 * self.spacing_m;
                if d[a].abs() < 0.25 * l {
                    // d/l rounds to ±0 and d − l·(±0) is d + 0 (−0 becomes +0): the same
                    // value without the division and the rounding.
                    d[a] += 0.0;
                } else {
                    d[a] -= l * (d[a] / l).round();
                }
            }
        }
        d
    }

    /// Control-volume volume Δ³, m³.
    pub fn cell_volume_m3(&self) -> f64 {
        self.spacing_m * self.spacing_m * self.spacing_m
    }
}

/// Point-inside query of a non-spherical particle shape in its body frame.
///
/// Implemented by the DEM adapter on top of its parry3d shapes; the coupler needs nothing else
/// from the shape.
pub trait InsideQuery: Sync {
    /// Whether the body-frame point `p_m` lies inside the shape.
    fn contains_local(&self, p_m: [f64; 3]) -> bool;
    /// Radius of a sphere about the body origin that contains the shape, m.
    fn bounding_radius_m(&self) -> f64;
}

/// A particle's geometry for occupancy.
#[derive(Clone, Copy)]
pub enum Body<'a> {
    /// A sphere of this radius, m (integrated accurately).
    Sphere {
        /// Radius, m.
        radius_m: f64,
    },
    /// Any other shape, sampled with point queries; `orientation` is the unit quaternion
    /// `[x, y, z, w]` (the schema's order) taking body-frame vectors to the world frame.
    General {
        /// The shape's inside test.
        shape: &'a dyn InsideQuery,
        /// Body-to-world rotation `[x, y, z, w]`.
        orientation: [f64; 4],
    },
}

/// Parameters of the occupancy computation.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyParams {
    /// Sample points per axis per cell for general (non-sphere) shapes; `n³` point queries per
    /// candidate cell. Default 4.
    pub samples_per_axis: usize,
}

impl Default for OccupancyParams {
    fn default() -> Self {
        Self { samples_per_axis: 4 }
    }
}

/// Sparse fractions at one location: entry `e` says particle `particle[e]` covers the fraction
/// `fraction[e]` of control volume `cell[e]` (linear index at that location).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SparseFractions {
    /// Particle index (position in the kinematics arrays).
    pub particle: Vec<u32>,
    /// Linear cell index at the location (see [`GridSpec::linear`]).
    pub cell: Vec<u32>,
    /// Covered fraction of the control volume, 0 < φ ≤ 1.
    pub fraction: Vec<f64>,
}

impl SparseFractions {
    /// Number of entries.
    pub fn len(&self) -> usize {
        self.fraction.len()
    }

    /// Whether there are no entries.
    pub fn is_empty(&self) -> bool {
        self.fraction.is_empty()
    }

    fn clear(&mut self) {
        self.particle.clear();
        self.cell.clear();
        self.fraction.clear();
    }

    fn push(&mut self, p: u32, c: u32, f: f64) {
        self.particle.push(p);
        self.cell.push(c);
        self.fraction.push(f);
    }
}

/// Occupancy of all particles at the four locations (indexed by [`Location::index`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Occupancy {
    /// Centre, x-face, y-face, z-face fractions.
    pub at: [SparseFractions; 4],
}

impl Occupancy {
    /// The fractions at `loc`.
    pub fn get(&self, loc: Location) -> &SparseFractions {
        &self.at[loc.index()]
    }

    /// Σ over entries of particle `p` at `loc` of φ·Δ³, m³ (the particle volume seen there).
    pub fn volume_m3(&self, grid: &GridSpec, loc: Location, p: u32) -> f64 {
        let s = self.get(loc);
        let v: f64 =
            s.particle.iter().zip(&s.fraction).filter(|(q, _)| **q == p).map(|(_, f)| f).sum();
        v * grid.cell_volume_m3()
    }
}

/// Checks a particle set before occupancy: finite positions, positive radii smaller than half
/// the period on periodic axes (a particle must not overlap its own periodic image).
pub fn validate_bodies(
    grid: &GridSpec,
    centres_m: &[[f64; 3]],
    bodies: &[Body],
) -> Result<(), CouplerError> {
    if centres_m.len() != bodies.len() {
        return Err(CouplerError::InvalidInput {
            what: "occupancy particles".into(),
            detail: format!(
                "{} centres but {} bodies; give one body per particle",
                centres_m.len(),
                bodies.len()
            ),
        });
    }
    let l = grid.length_m();
    for (p, (c, b)) in centres_m.iter().zip(bodies).enumerate() {
        let r = bounding_radius(b);
        if !(r.is_finite() && r > 0.0) || c.iter().any(|x| !x.is_finite()) {
            return Err(CouplerError::InvalidInput {
                what: format!("particle {p}"),
                detail: format!("centre {c:?} / radius {r} must be finite with radius > 0"),
            });
        }
        for a in 0..3 {
            if grid.periodic[a] && 2.0 * r >= l[a] {
                return Err(CouplerError::InvalidInput {
                    what: format!("particle {p}"),
                    detail: format!(
                        "diameter {} m is not smaller than the periodic length {} m of axis {a}; enlarge the domain",
                        2.0 * r,
                        l[a]
                    ),
                });
            }
        }
    }
    Ok(())
}

fn bounding_radius(b: &Body) -> f64 {
    match b {
        Body::Sphere { radius_m } => *radius_m,
        Body::General { shape, .. } => shape.bounding_radius_m(),
    }
}

/// Reusable buffers of [`compute_with`]: per-chunk entry lists and the per-particle tables of
/// the closed-form sphere integration. Keep one per caller and pass it every step; after the
/// first call nothing allocates unless the particles touch more cells than before.
#[derive(Debug, Clone, Default)]
pub struct OccupancyScratch {
    chunks: Vec<ChunkScratch>,
}

/// One parallel work item: a contiguous run of particles, their entries and table space.
#[derive(Debug, Clone, Default)]
struct ChunkScratch {
    out: [SparseFractions; 4],
    tab: SphereTables,
}

/// Chunks per rayon thread: enough that unequal particle sizes balance across threads.
const CHUNKS_PER_THREAD: usize = 8;

/// Computes the occupancy of all particles at the four locations into `out`. A convenience
/// for one-off use (tests, verification): it builds a fresh [`OccupancyScratch`] each call;
/// time-stepping code calls [`compute_with`] with a kept scratch instead. Call
/// [`validate_bodies`] once beforehand on untrusted input.
pub fn compute(
    grid: &GridSpec,
    params: &OccupancyParams,
    centres_m: &[[f64; 3]],
    bodies: &[Body],
    out: &mut Occupancy,
) {
    compute_with(
        grid,
        params,
        centres_m.len().min(bodies.len()),
        |p| (centres_m[p], bodies[p]),
        &mut OccupancyScratch::default(),
        out,
    );
}

/// Computes the occupancy of particles `0..n` (centre and body of `p` given by `particle(p)`)
/// at the four locations into `out`, in parallel over particles (rayon). `out` holds, per
/// location, the entries in particle order and within a particle sorted by cell; it is
/// bitwise the same for any thread count (each particle's entries are computed by the same
/// arithmetic whichever thread runs it, and the chunks are joined in particle order).
/// Buffers in `scratch` and `out` are cleared and reused, so after the first call nothing
/// allocates unless the particles touch more cells than before.
pub fn compute_with<'a, F>(
    grid: &GridSpec,
    params: &OccupancyParams,
    n: usize,
    particle: F,
    scratch: &mut OccupancyScratch,
    out: &mut Occupancy,
) where
    F: Fn(usize) -> ([f64; 3], Body<'a>) + Sync,
{
    let chunks = n.min(rayon::current_num_threads() * CHUNKS_PER_THREAD).max(1);
    let per_chunk = n.div_ceil(chunks).max(1);
    if scratch.chunks.len() < chunks {
        scratch.chunks.resize_with(chunks, ChunkScratch::default);
    }
    scratch.chunks[..chunks].par_iter_mut().enumerate().for_each(|(ci, ch)| {
        for s in &mut ch.out {
            s.clear();
        }
        for p in ci * per_chunk..((ci + 1) * per_chunk).min(n) {
            let (c, b) = particle(p);
            for loc in LOCATIONS {
                let s = &mut ch.out[loc.index()];
                match b {
                    Body::Sphere { radius_m } => {
                        sphere_at(grid, loc, p as u32, c, radius_m, &mut ch.tab, s)
                    }
                    Body::General { shape, orientation } => {
                        general_at(grid, params, loc, p as u32, c, shape, orientation, s)
                    }
                }
            }
        }
    });
    for (l, s) in out.at.iter_mut().enumerate() {
        s.clear();
        for ch in &scratch.chunks[..chunks] {
            let o = &ch.out[l];
            s.particle.extend_from_slice(&o.particle);
            s.cell.extend_from_slice(&o.cell);
            s.fraction.extend_from_slice(&o.fraction);
        }
    }
}

/// The former implementation, kept as the reference: serial, every cut sphere cell
/// integrated by [`sphere_box_volume`] (Gauss–Legendre over z of the exact disk–rectangle
/// area, accurate to ~3e-6 of a cell). Same entries in the same order as [`compute_with`];
/// tens of times slower (`cargo bench -p coupler --bench occupancy` measures both). For tests
/// and the benchmark only.
pub fn compute_reference<'a>(
    grid: &GridSpec,
    params: &OccupancyParams,
    n: usize,
    particle: impl Fn(usize) -> ([f64; 3], Body<'a>),
    out: &mut Occupancy,
) {
    for loc in LOCATIONS {
        let s = &mut out.at[loc.index()];
        s.clear();
        for p in 0..n {
            let (c, b) = particle(p);
            match b {
                Body::Sphere { radius_m } => {
                    let (lo, hi) = cell_range(grid, loc, c, radius_m);
                    visit_cells(grid, loc, p as u32, c, radius_m, lo, hi, s, |_, bl, bh, far2| {
                        if far2 <= radius_m * radius_m {
                            1.0
                        } else {
                            sphere_box_volume(bl, bh, radius_m) / grid.cell_volume_m3()
                        }
                    });
                }
                Body::General { shape, orientation } => {
                    general_at(grid, params, loc, p as u32, c, shape, orientation, s)
                }
            }
        }
    }
}

/// Range `lo..=hi` of unwrapped indices at `loc` whose control volume
/// `[(i+o-½)Δ, (i+o+½)Δ]` meets `[c-r, c+r]` on each axis.
fn cell_range(grid: &GridSpec, loc: Location, c: [f64; 3], r: f64) -> ([i64; 3], [i64; 3]) {
    let h = grid.spacing_m;
    let o = loc.offset();
    let mut lo = [0i64; 3];
    let mut hi = [0i64; 3];
    for a in 0..3 {
        let x = (c[a] - grid.origin_m[a]) / h - o[a] + 0.5;
        lo[a] = (x - r / h).floor() as i64;
        hi[a] = (x + r / h).floor() as i64;
    }
    (lo, hi)
}

/// Lower bound of the control volume with unwrapped index `u` along `a`, relative to the
/// particle centre `c`, m (unwrapped indices, so this is the minimum image).
#[inline]
fn lower_bound(grid: &GridSpec, o: f64, a: usize, u: i64, c: f64) -> f64 {
    grid.origin_m[a] + (u as f64 + o - 0.5) * grid.spacing_m - c
}

/// Visits the control volumes of `lo..=hi` that meet the ball of radius `r` about `c` in
/// increasing wrapped index (so the particle's entries come out sorted by cell), dropping
/// those outside a wall axis, and pushes `fraction(v, lo_m, hi_m, far2)` when positive, where
/// `v` is the offset from `lo`, `lo_m`/`hi_m` the bounds relative to `c` and `far2` the
/// squared distance of the farthest corner.
#[allow(clippy::too_many_arguments)]
#[inline]
fn visit_cells(
    grid: &GridSpec,
    loc: Location,
    p: u32,
    c: [f64; 3],
    r: f64,
    lo: [i64; 3],
    hi: [i64; 3],
    out: &mut SparseFractions,
    mut fraction: impl FnMut([usize; 3], [f64; 3], [f64; 3], f64) -> f64,
) {
    let h = grid.spacing_m;
    let o = loc.offset();
    let dims = grid.dims(loc);
    let r2 = r * r;
    let order = |a: usize| sorted_range(lo[a], hi[a], dims[a], grid.periodic[a]);
    for k in order(2) {
        let Some(kw) = wrap(k, dims[2], grid.periodic[2]) else { continue };
        for j in order(1) {
            let Some(jw) = wrap(j, dims[1], grid.periodic[1]) else { continue };
            for i in order(0) {
                let Some(iw) = wrap(i, dims[0], grid.periodic[0]) else { continue };
                let u = [i, j, k];
                let bl: [f64; 3] = std::array::from_fn(|a| lower_bound(grid, o[a], a, u[a], c[a]));
                let bh: [f64; 3] = std::array::from_fn(|a| bl[a] + h);
                let mut near2 = 0.0;
                let mut far2 = 0.0;
                for a in 0..3 {
                    let n = if bl[a] > 0.0 {
                        bl[a]
                    } else if bh[a] < 0.0 {
                        -bh[a]
                    } else {
                        0.0
                    };
                    near2 += n * n;
                    let f = bl[a].abs().max(bh[a].abs());
                    far2 += f * f;
                }
                if near2 >= r2 {
                    continue;
                }
                let v = std::array::from_fn(|a| (u[a] - lo[a]) as usize);
                let frac = fraction(v, bl, bh, far2);
                if frac > 0.0 {
                    let lin = iw + dims[0] * (jw + dims[1] * kw);
                    out.push(p, lin as u32, frac.min(1.0));
                }
            }
        }
    }
}

/// Adds the entries of one general (point-sampled) particle at one location to `out`.
#[allow(clippy::too_many_arguments)]
fn general_at(
    grid: &GridSpec,
    params: &OccupancyParams,
    loc: Location,
    p: u32,
    c: [f64; 3],
    shape: &dyn InsideQuery,
    orientation: [f64; 4],
    out: &mut SparseFractions,
) {
    let r = shape.bounding_radius_m();
    let (lo, hi) = cell_range(grid, loc, c, r);
    let h = grid.spacing_m;
    visit_cells(grid, loc, p, c, r, lo, hi, out, |_, bl, _, _| {
        sampled_fraction(shape, orientation, bl, h, params.samples_per_axis)
    });
}

/// Per-particle tables of the closed-form sphere integration (lengths in cells, Δ = 1).
///
/// Along each axis the vertex coordinates `x_v` (control-volume bounds relative to the
/// centre, `v = 0..=m`) and, for the reflection formula, `|x_v|` plus a trailing 0. With
/// `V₊(a, b, c)` the ball volume in the orthant `{x>a, y>b, z>c}` for `a, b, c ≥ 0`:
/// `V₊ = E(a,b) − abc − G(a,c) − G(b,c) − C(c)` (see [`ball_orthant_e`]), so the 2-D tables
/// `E`, `G` and the 1-D `C` give every `V₊` in a few flops (`vplus`, shared by the cells
/// around each vertex), and a cut cell is a signed sum of 8 to 27 of them (see [`sphere_at`]).
#[derive(Debug, Clone, Default)]
struct SphereTables {
    /// Vertex coordinates relative to the centre, cells; `m + 1` per axis.
    x: [Vec<f64>; 3],
    /// `|x|` then 0; `m + 2` per axis.
    abs: [Vec<f64>; 3],
    /// `E(|x|, |y|)`, `(m₀+2)·(m₁+2)`, row-major in x.
    exy: Vec<f64>,
    /// `G(|x|, |z|)`, `(m₀+2)·(m₂+2)`.
    gxz: Vec<f64>,
    /// `G(|y|, |z|)`, `(m₁+2)·(m₂+2)`.
    gyz: Vec<f64>,
    /// `C(|z|)`, `m₂+2`.
    cz: Vec<f64>,
    /// `V₊` over the augmented lattice, `(m₀+2)(m₁+2)(m₂+2)`, x slowest.
    vplus: Vec<f64>,
}

/// Below this fraction a cut cell is integrated by the quadrature [`sphere_box_volume`]
/// instead of the signed sum of orthant volumes (terms of up to (r/Δ)³ cell volumes), whose
/// absolute round-off, measured 5e-14 (r/Δ = 4.5) to 3e-13 (r/Δ = 8) of a cell, would be a
/// large part of a value this small. The quadrature keeps such slivers accurate relatively
/// (~1e-4) and positive, so the set of entries is the same as the reference's; the switch
/// changes φ by less than 1e-12.
const CORNER_SUM_MIN_FRACTION: f64 = 1e-9;

/// Adds the entries of one sphere at one location to `out`: cells whose far corner is inside
/// are exactly 1; cut cells get the exact sphere–box volume from closed-form orthant volumes.
fn sphere_at(
    grid: &GridSpec,
    loc: Location,
    p: u32,
    c: [f64; 3],
    r: f64,
    t: &mut SphereTables,
    out: &mut SparseFractions,
) {
    let h = grid.spacing_m;
    let o = loc.offset();
    let (lo, hi) = cell_range(grid, loc, c, r);
    let rn = r / h;
    let rn2 = rn * rn;
    let m: [usize; 3] = std::array::from_fn(|a| (hi[a] - lo[a] + 1) as usize);
    let na: [usize; 3] = std::array::from_fn(|a| m[a] + 2);
    for a in 0..3 {
        t.x[a].clear();
        t.abs[a].clear();
        for v in 0..=m[a] {
            let x = lower_bound(grid, o[a], a, lo[a] + v as i64, c[a]) / h;
            t.x[a].push(x);
            t.abs[a].push(x.abs());
        }
        t.abs[a].push(0.0);
    }
    let [ax, ay, az] = &t.abs;
    fill_2d(&mut t.exy, ax, ay, rn, ball_orthant_e);
    fill_2d(&mut t.gxz, ax, az, rn, ball_orthant_g);
    fill_2d(&mut t.gyz, ay, az, rn, ball_orthant_g);
    t.cz.clear();
    t.cz.extend(az.iter().map(|&z| {
        if z < rn { std::f64::consts::FRAC_PI_4 * z * (rn2 - z * z / 3.0) } else { 0.0 }
    }));
    t.vplus.clear();
    for (ix, &a) in ax.iter().enumerate() {
        for (iy, &b) in ay.iter().enumerate() {
            let e = t.exy[ix * na[1] + iy];
            let ab2 = a * a + b * b;
            for (iz, &cc) in az.iter().enumerate() {
                let v = if ab2 + cc * cc < rn2 {
                    e - a * b * cc - t.gxz[ix * na[2] + iz] - t.gyz[iy * na[2] + iz] - t.cz[iz]
                } else {
                    0.0
                };
                t.vplus.push(v);
            }
        }
    }
    // A cut cell is Σ over the product of per-axis terms of w·V₊: along an axis the interval
    // [x₀, x₁] is [x>x₀] − [x>x₁] for x₀ ≥ 0, its mirror [x>|x₁|] − [x>|x₀|] for x₁ ≤ 0, and
    // (whole axis = 2·[x>0]) − [x>|x₀|] − [x>x₁] when it straddles 0, so only V₊ of orthants
    // on the far side of the cell appear (small values, little cancellation).
    let terms = |a: usize, v: usize| -> ([(usize, f64); 3], usize) {
        let (x0, x1) = (t.x[a][v], t.x[a][v + 1]);
        if x0 >= 0.0 {
            ([(v, 1.0), (v + 1, -1.0), (0, 0.0)], 2)
        } else if x1 <= 0.0 {
            ([(v + 1, 1.0), (v, -1.0), (0, 0.0)], 2)
        } else {
            ([(m[a] + 1, 2.0), (v, -1.0), (v + 1, -1.0)], 3)
        }
    };
    let vplus = &t.vplus;
    let r2 = r * r;
    visit_cells(grid, loc, p, c, r, lo, hi, out, |v, bl, bh, far2| {
        if far2 <= r2 {
            return 1.0;
        }
        let ((tx, nx), (ty, ny), (tz, nz)) = (terms(0, v[0]), terms(1, v[1]), terms(2, v[2]));
        let mut f = 0.0;
        for &(ix, wx) in &tx[..nx] {
            for &(iy, wy) in &ty[..ny] {
                let row = (ix * na[1] + iy) * na[2];
                let mut sz = 0.0;
                for &(iz, wz) in &tz[..nz] {
                    sz += wz * vplus[row + iz];
                }
                f += wx * wy * sz;
            }
        }
        if f < CORNER_SUM_MIN_FRACTION { sphere_box_volume(bl, bh, r) / (h * h * h) } else { f }
    });
}

/// Fills `out[i·len(b) + j] = f(a_i, b_j, r)` where `a_i² + b_j² < r²`, else 0.
fn fill_2d(out: &mut Vec<f64>, a: &[f64], b: &[f64], r: f64, f: fn(f64, f64, f64) -> f64) {
    out.clear();
    let r2 = r * r;
    for &x in a {
        for &y in b {
            out.push(if x * x + y * y < r2 { f(x, y, r) } else { 0.0 });
        }
    }
}

/// `E(a, b)`, for `a, b ≥ 0` with `a² + b² < r²`: the antiderivative F(z) of the quadrant
/// area `Q(z) = |{x>a, y>b, x²+y² < r²−z²}|` evaluated at the top `z₁ = √(r²−a²−b²)` where Q
/// vanishes, so that `V₊(a,b,c) = ∫_c^{z₁} Q dz = E(a,b) − (abc + G(a,c) + G(b,c) + C(c))`
/// with `C(c) = (π/4)(r²c − c³/3)` and F(c) split into its a-, b- and shared parts.
///
/// Derivation: `Q = ½ρ²(π/2 − asin(a/ρ) − asin(b/ρ)) − ½(a√(ρ²−a²) + b√(ρ²−b²)) + ab` with
/// `ρ² = r² − z²`; the asin terms integrate by parts to atan forms
/// (∫dz/((r²−z²)√(R²−z²)) = atan(az/(r√(R²−z²)))/(ar), R² = r²−a²). Checked against direct
/// numerical integration at 30 digits (mpmath) and by the tests below. The two atan terms
/// of the top, atan(az₁/(rb)) + atan(bz₁/(ra)), are one, atan2(rz₁, ab) (their product
/// z₁²/r² is below 1), which also gives the octant πr³/6 at a = b = 0.
fn ball_orthant_e(a: f64, b: f64, r: f64) -> f64 {
    let r2 = r * r;
    let z1 = (r2 - a * a - b * b).max(0.0).sqrt();
    a * b * z1 / 3.0
        - a * ((r2 - a * a) / 6.0 + r2 / 3.0) * z1.atan2(b)
        - b * ((r2 - b * b) / 6.0 + r2 / 3.0) * z1.atan2(a)
        + r2 * r / 3.0 * (r * z1).atan2(a * b)
}

/// `G(t, c)`, for `t, c ≥ 0` with `t² + c² < r²`: the part of F(c) (see [`ball_orthant_e`])
/// that depends on one lateral bound t, `−(t/2)∫√(R²−z²)dz − ½∫(r²−z²)asin(t/ρ)dz` at `z = c`,
/// with `s = √(r²−t²−c²)`, `R² = r²−t²`.
fn ball_orthant_g(t: f64, c: f64, r: f64) -> f64 {
    let r2 = r * r;
    let s = (r2 - t * t - c * c).max(0.0).sqrt();
    let v = c * (r2 - c * c / 3.0);
    -(t * c * s) / 3.0 - t * (3.0 * r2 - t * t) / 6.0 * c.atan2(s) - 0.5 * v * t.atan2(s)
        + r2 * r / 3.0 * (t * c).atan2(r * s)
}

/// The unwrapped indices `lo..=hi` in increasing order of their wrapped index (on a periodic
/// axis the range `lo..=hi` is shorter than the period, so it wraps at most once).
fn sorted_range(lo: i64, hi: i64, n: usize, periodic: bool) -> impl Iterator<Item = i64> {
    let n = n as i64;
    // First unwrapped index whose wrapped value is 0 (if the range wraps).
    let split = if periodic { lo + (n - lo.rem_euclid(n)) % n } else { lo };
    let (a, b) = if periodic && split > lo && split <= hi {
        (split..=hi, lo..=split - 1)
    } else {
        (lo..=hi, hi + 1..=hi)
    };
    a.chain(b)
}

#[inline]
fn wrap(i: i64, n: usize, periodic: bool) -> Option<usize> {
    if periodic {
        Some(i.rem_euclid(n as i64) as usize)
    } else if i >= 0 && (i as usize) < n {
        Some(i as usize)
    } else {
        None
    }
}

/// Fraction of the cube `[lo, lo+h]³` (relative to the body origin) inside a general shape.
fn sampled_fraction(shape: &dyn InsideQuery, q: [f64; 4], lo: [f64; 3], h: f64, n: usize) -> f64 {
    let n = n.max(1);
    let s = h / n as f64;
    let mut inside = 0usize;
    for c in 0..n {
        for b in 0..n {
            for a in 0..n {
                let p = [
                    lo[0] + (a as f64 + 0.5) * s,
                    lo[1] + (b as f64 + 0.5) * s,
                    lo[2] + (c as f64 + 0.5) * s,
                ];
                if shape.contains_local(rotate_inverse(q, p)) {
                    inside += 1;
                }
            }
        }
    }
    inside as f64 / (n * n * n) as f64
}

/// Rotates `v` by the inverse of the unit quaternion `q = [x, y, z, w]`.
#[inline]
fn rotate_inverse(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let (w, x, y, z) = (q[3], -q[0], -q[1], -q[2]);
    // t = 2 q_vec × v ; v' = v + w t + q_vec × t
    let t = [2.0 * (y * v[2] - z * v[1]), 2.0 * (z * v[0] - x * v[2]), 2.0 * (x * v[1] - y * v[0])];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// 8-point Gauss–Legendre nodes and weights on [-1, 1].
const GL_X: [f64; 8] = [
    -0.960_289_856_497_536_3,
    -0.796_666_477_413_626_7,
    -0.525_532_409_916_329,
    -0.183_434_642_495_649_8,
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_3,
];
const GL_W: [f64; 8] = [
    0.101_228_536_290_376_3,
    0.222_381_034_453_374_5,
    0.313_706_645_877_887_3,
    0.362_683_783_378_362,
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_5,
    0.101_228_536_290_376_3,
];

/// Volume of the intersection of the sphere of radius `r` at the origin with the box
/// `[lo, hi]`, m³: ∫ A(z) dz with A the exact disk–rectangle area, integrated by 8-point
/// Gauss–Legendre on the sub-intervals between the z where the disk radius √(r²−z²) equals the
/// distance to a rectangle edge line or corner (A is analytic in between). A behaves like
/// (z − z₀)^{3/2} at those tangency points, which limits the rule to ~3e-6 of the box volume
/// for boxes of size r/2 (measured against a graded, converged version in the tests); the
/// occupancy uses it only for slivers, where its absolute error is at most ~1e-12 of a cell.
pub fn sphere_box_volume(lo: [f64; 3], hi: [f64; 3], r: f64) -> f64 {
    let za = lo[2].max(-r);
    let zb = hi[2].min(r);
    if za >= zb {
        return 0.0;
    }
    let r2 = r * r;
    let mut bp = [0.0f64; 20];
    let mut nb = 0;
    bp[nb] = za;
    nb += 1;
    bp[nb] = zb;
    nb += 1;
    let add = |d2: f64, bp: &mut [f64; 20], nb: &mut usize| {
        if d2 < r2 {
            let z = (r2 - d2).sqrt();
            for zz in [z, -z] {
                if zz > za && zz < zb {
                    bp[*nb] = zz;
                    *nb += 1;
                }
            }
        }
    };
    for x in [lo[0], hi[0]] {
        add(x * x, &mut bp, &mut nb);
        for y in [lo[1], hi[1]] {
            add(x * x + y * y, &mut bp, &mut nb);
        }
    }
    for y in [lo[1], hi[1]] {
        add(y * y, &mut bp, &mut nb);
    }
    let pts = &mut bp[..nb];
    pts.sort_by(f64::total_cmp);
    let mut vol = 0.0;
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b <= a {
            continue;
        }
        let m = 0.5 * (a + b);
        let hw = 0.5 * (b - a);
        let mut s = 0.0;
        for q in 0..8 {
            let z = m + hw * GL_X[q];
            let rz2 = (r2 - z * z).max(0.0);
            s += GL_W[q] * disk_rect_area(rz2.sqrt(), lo[0], hi[0], lo[1], hi[1]);
        }
        vol += hw * s;
    }
    vol
}

/// Area of the disk of radius `r` at the origin intersected with `[x0,x1]×[y0,y1]`.
pub fn disk_rect_area(r: f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    if r <= 0.0 {
        return 0.0;
    }
    (quadrant(r, x1, y1) - quadrant(r, x0, y1) - quadrant(r, x1, y0) + quadrant(r, x0, y0)).max(0.0)
}

/// Area of the disk of radius `r` at the origin with X ≤ x and Y ≤ y.
fn quadrant(r: f64, x: f64, y: f64) -> f64 {
    let xc = x.clamp(-r, r);
    if xc <= -r {
        return 0.0;
    }
    let yc = y.clamp(-r, r);
    // H(X) = ∫ √(r²−X²) dX
    let hh = |xx: f64| {
        let t = (xx / r).clamp(-1.0, 1.0);
        0.5 * (xx * (r * r - xx * xx).max(0.0).sqrt() + r * r * t.asin())
    };
    let s = (r * r - yc * yc).max(0.0).sqrt();
    let mut area = 0.0;
    // |X| ≥ s: the chord is within Y ≤ y entirely (y ≥ 0) or not at all (y < 0).
    if yc >= 0.0 {
        area += 2.0 * (hh(xc.min(-s)) - hh(-r));
        if xc > s {
            area += 2.0 * (hh(xc) - hh(s));
        }
    }
    // |X| < s: from −h(X) up to y.
    if xc > -s {
        let xe = xc.min(s);
        area += yc * (xe + s) + hh(xe) - hh(-s);
    }
    area
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, h: f64, periodic: bool) -> GridSpec {
        GridSpec { n: [n; 3], spacing_m: h, origin_m: [0.0; 3], periodic: [periodic; 3] }
    }

    #[test]
    fn disk_rect_area_matches_known_values() {
        let pi = std::f64::consts::PI;
        // Whole disk inside.
        assert!((disk_rect_area(1.0, -2.0, 2.0, -2.0, 2.0) - pi).abs() < 1e-14);
        // Half, quarter.
        assert!((disk_rect_area(1.0, 0.0, 2.0, -2.0, 2.0) - pi / 2.0).abs() < 1e-14);
        assert!((disk_rect_area(1.0, 0.0, 2.0, 0.0, 2.0) - pi / 4.0).abs() < 1e-14);
        // Square inscribed: fully inside the disk.
        let a = 0.5f64.sqrt();
        assert!((disk_rect_area(1.0, -a, a, -a, a) - 2.0).abs() < 1e-14);
        // Disk not reaching the rectangle.
        assert_eq!(disk_rect_area(1.0, 1.5, 2.0, -1.0, 1.0), 0.0);
    }

    #[test]
    fn sphere_box_volume_exact_cases() {
        let pi = std::f64::consts::PI;
        let v = 4.0 / 3.0 * pi;
        assert!((sphere_box_volume([-2.0; 3], [2.0; 3], 1.0) - v).abs() < 1e-12);
        assert!((sphere_box_volume([0.0; 3], [2.0; 3], 1.0) - v / 8.0).abs() < 1e-12);
        // Spherical cap of height 0.5: π h² (3r − h)/3.
        let cap = pi * 0.25 * (3.0 - 0.5) / 3.0;
        assert!((sphere_box_volume([-2.0, -2.0, 0.5], [2.0, 2.0, 2.0], 1.0) - cap).abs() < 1e-10);
    }

    #[test]
    fn volume_is_conserved_at_all_locations() {
        for (d_over_h, tol) in [(4.0, 1e-6), (8.0, 1e-6), (16.0, 1e-6)] {
            let h = 1.0 / d_over_h;
            let g = grid(40, h, true);
            let c = [[1.234_567, 2.345_678, 1.987_654]];
            let b = [Body::Sphere { radius_m: 0.5 }];
            let mut occ = Occupancy::default();
            compute(&g, &OccupancyParams::default(), &c, &b, &mut occ);
            let v = 4.0 / 3.0 * std::f64::consts::PI * 0.125;
            for loc in LOCATIONS {
                let e = (occ.volume_m3(&g, loc, 0) - v) / v;
                assert!(e.abs() < tol, "D/Δ {d_over_h} {loc:?}: relative error {e:e}");
            }
        }
    }

    #[test]
    fn periodic_wrap_keeps_volume_and_sums_overlaps_clamped() {
        let g = grid(10, 0.1, true);
        let c = [[0.02, 0.97, 0.5]];
        let b = [Body::Sphere { radius_m: 0.2 }];
        let mut occ = Occupancy::default();
        compute(&g, &OccupancyParams::default(), &c, &b, &mut occ);
        let v = 4.0 / 3.0 * std::f64::consts::PI * 0.008;
        let e = (occ.volume_m3(&g, Location::Centre, 0) - v).abs() / v;
        assert!(e < 1e-6, "relative volume error {e:e}");
        for loc in LOCATIONS {
            let s = occ.get(loc);
            assert!(s.cell.iter().all(|&c| (c as usize) < g.len(loc)));
            assert!(s.cell.windows(2).all(|w| w[0] < w[1]), "{loc:?} entries not sorted by cell");
        }
    }

    #[test]
    fn wall_axis_drops_outside_volume() {
        let g = GridSpec { n: [10; 3], spacing_m: 0.1, origin_m: [0.0; 3], periodic: [false; 3] };
        // Sphere centred on the wall x = 0: half inside.
        let c = [[0.0, 0.5, 0.5]];
        let b = [Body::Sphere { radius_m: 0.2 }];
        let mut occ = Occupancy::default();
        compute(&g, &OccupancyParams::default(), &c, &b, &mut occ);
        let v = 0.5 * 4.0 / 3.0 * std::f64::consts::PI * 0.008;
        assert!((occ.volume_m3(&g, Location::Centre, 0) - v).abs() / v < 1e-9);
    }

    struct Cube(f64);
    impl InsideQuery for Cube {
        fn contains_local(&self, p: [f64; 3]) -> bool {
            p.iter().all(|x| x.abs() <= self.0)
        }
        fn bounding_radius_m(&self) -> f64 {
            self.0 * 3f64.sqrt()
        }
    }

    #[test]
    fn general_shape_sampling_recovers_a_rotated_cube() {
        let g = grid(32, 1.0 / 16.0, true);
        let cube = Cube(0.3);
        let a = 0.4f64;
        let q = [0.0, 0.0, (a / 2.0).sin(), (a / 2.0).cos()];
        let c = [[1.0, 1.0, 1.0]];
        let b = [Body::General { shape: &cube, orientation: q }];
        let mut occ = Occupancy::default();
        compute(&g, &OccupancyParams { samples_per_axis: 6 }, &c, &b, &mut occ);
        let v = 0.6f64.powi(3);
        let e = (occ.volume_m3(&g, Location::Centre, 0) - v) / v;
        assert!(e.abs() < 0.01, "relative error {e}");
    }

    #[test]
    fn fraction_changes_smoothly_with_position() {
        // Track one cut cell as the sphere moves in Δ/64 steps. A cell fraction is Lipschitz
        // in the position with constant 1/Δ (the sphere sweeps at most one face area Δ² per unit
        // displacement), so no step may change φ by more than 1/64: a sampling jump would.
        let g = grid(20, 0.1, true);
        let b = [Body::Sphere { radius_m: 0.4 }];
        let mut occ = Occupancy::default();
        let cell = g.linear(Location::Centre, [14, 10, 10]);
        let mut vals = Vec::new();
        for s in 0..129 {
            let c = [[1.0 + 0.1 * s as f64 / 64.0, 1.05, 1.03]];
            compute(&g, &OccupancyParams::default(), &c, &b, &mut occ);
            let f = occ.get(Location::Centre);
            let v = f
                .cell
                .iter()
                .zip(&f.fraction)
                .find(|(c, _)| **c as usize == cell)
                .map_or(0.0, |(_, f)| *f);
            vals.push(v);
        }
        assert!(vals[0] == 0.0 && vals[128] > 0.5, "the sphere must sweep into the cell");
        let max_d1 = vals.windows(2).map(|w| (w[1] - w[0]).abs()).fold(0.0, f64::max);
        assert!(max_d1 <= 1.0 / 64.0 + 1e-12, "max step {max_d1}");
        // And against brute-force sampling (100³ points) at a few positions.
        for s in [37usize, 64, 101] {
            let c = [1.0 + 0.1 * s as f64 / 64.0, 1.05, 1.03];
            let lo = [1.4 - c[0], 1.0 - c[1], 1.0 - c[2]];
            let n = 100;
            let mut inside = 0;
            for a in 0..n {
                for bb in 0..n {
                    for cc in 0..n {
                        let p = [
                            lo[0] + (a as f64 + 0.5) * 0.001,
                            lo[1] + (bb as f64 + 0.5) * 0.001,
                            lo[2] + (cc as f64 + 0.5) * 0.001,
                        ];
                        if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= 0.16 {
                            inside += 1;
                        }
                    }
                }
            }
            let reference = inside as f64 / 1e6;
            assert!(
                (vals[s] - reference).abs() < 2e-3,
                "s {s}: {} vs sampled {reference}",
                vals[s]
            );
        }
    }

    /// Deterministic uniform numbers in [0, 1) (a 64-bit LCG; no dependency needed).
    fn lcg(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The reference quadrature of [`sphere_box_volume`] converged: every interval between
    /// breakpoints is split into pieces halving towards both ends (30 levels), which resolves
    /// the (z − z₀)^{3/2} behaviour of A(z) at the tangency points that limits the plain
    /// 8-point rule to ~1e-6 of a cell.
    fn sphere_box_volume_converged(lo: [f64; 3], hi: [f64; 3], r: f64) -> f64 {
        let za = lo[2].max(-r);
        let zb = hi[2].min(r);
        if za >= zb {
            return 0.0;
        }
        let r2 = r * r;
        let mut bp = vec![za, zb];
        let mut add = |d2: f64| {
            if d2 < r2 {
                let z = (r2 - d2).sqrt();
                bp.extend([z, -z].into_iter().filter(|&zz| zz > za && zz < zb));
            }
        };
        for x in [lo[0], hi[0]] {
            add(x * x);
            for y in [lo[1], hi[1]] {
                add(x * x + y * y);
            }
        }
        for y in [lo[1], hi[1]] {
            add(y * y);
        }
        bp.sort_by(f64::total_cmp);
        let f = |z: f64| disk_rect_area((r2 - z * z).max(0.0).sqrt(), lo[0], hi[0], lo[1], hi[1]);
        let gl = |a: f64, b: f64| {
            let (m, hw) = (0.5 * (a + b), 0.5 * (b - a));
            hw * (0..8).map(|q| GL_W[q] * f(m + hw * GL_X[q])).sum::<f64>()
        };
        let mut vol = 0.0;
        for w in bp.windows(2) {
            let (a, b) = (w[0], w[1]);
            let mid = 0.5 * (a + b);
            let (mut x, mut y) = (mid, mid);
            for _ in 0..30 {
                let (xn, yn) = (a + 0.5 * (x - a), b - 0.5 * (b - y));
                vol += gl(xn, x) + gl(y, yn);
                (x, y) = (xn, yn);
            }
            vol += gl(a, x) + gl(y, b);
        }
        vol
    }

    /// Every cut cell of spheres at random sub-cell positions, r/Δ from 0.3 to 8, at the
    /// four locations: the closed form agrees with the converged quadrature to 2e-12 of the
    /// cell volume (measured worst 3e-13 at r/Δ = 8, 4e-15 at 2: the round-off of the signed
    /// sum grows like (r/Δ)³; the test prints the worst per radius), and fully covered cells
    /// are exactly 1. For φ ≥ 1 % that is 2e-10 relative.
    #[test]
    fn closed_form_matches_converged_quadrature() {
        let mut seed = 11u64;
        let g = grid(40, 1.0, true);
        let mut checked = 0;
        for (rn, positions) in
            [(0.3, 20), (0.8, 20), (2.0, 6), (3.3, 2), (4.5, 1), (6.5, 1), (8.0, 1)]
        {
            let mut worst = 0.0f64;
            for _ in 0..positions {
                let c = [[20.0 + lcg(&mut seed), 20.0 + lcg(&mut seed), 20.0 + lcg(&mut seed)]];
                let mut occ = Occupancy::default();
                compute(
                    &g,
                    &OccupancyParams::default(),
                    &c,
                    &[Body::Sphere { radius_m: rn }],
                    &mut occ,
                );
                for loc in LOCATIONS {
                    let f = occ.get(loc);
                    let off = loc.offset();
                    for (&cell, &phi) in f.cell.iter().zip(&f.fraction) {
                        let idx = g.unlinear(loc, cell as usize);
                        let lo: [f64; 3] =
                            std::array::from_fn(|a| idx[a] as f64 + off[a] - 0.5 - c[0][a]);
                        let hi = lo.map(|x| x + 1.0);
                        let far2: f64 = (0..3).map(|a| lo[a].abs().max(hi[a].abs()).powi(2)).sum();
                        if far2 <= rn * rn {
                            assert_eq!(phi, 1.0);
                            continue;
                        }
                        let reference = sphere_box_volume_converged(lo, hi, rn);
                        assert!(
                            (phi - reference).abs() <= 2e-12,
                            "r/Δ {rn} {loc:?} box {lo:?}: {phi} vs converged {reference}"
                        );
                        worst = worst.max((phi - reference).abs());
                        checked += 1;
                    }
                }
            }
            println!("r/Δ {rn}: worst |φ − φ_converged| {worst:.1e}");
        }
        assert!(checked > 3000, "only {checked} cut cells checked");
    }

    /// A random mixture (three sizes, spheres crossing the periodic boundaries and the walls):
    /// the fast routine gives the reference's entries in the reference's order, fully covered
    /// cells bitwise equal, and fractions within the reference's own quadrature error (worst
    /// 2.6e-6 of a cell against the converged quadrature, measured at r/Δ = 2).
    #[test]
    fn fast_routine_reproduces_the_reference_entries() {
        for periodic in [true, false] {
            let g = GridSpec {
                n: [24, 20, 16],
                spacing_m: 0.1,
                origin_m: [-0.3, 0.2, 0.0],
                periodic: [periodic, false, periodic],
            };
            let mut seed = 5u64;
            let l = g.length_m();
            let (centres, bodies): (Vec<[f64; 3]>, Vec<Body>) = (0..40)
                .map(|k| {
                    let r = [0.2, 0.4, 0.6][k % 3] + 0.01 * lcg(&mut seed);
                    let c = std::array::from_fn(|a| g.origin_m[a] + l[a] * lcg(&mut seed));
                    (c, Body::Sphere { radius_m: r })
                })
                .unzip();
            let mut fast = Occupancy::default();
            let mut old = Occupancy::default();
            let params = OccupancyParams::default();
            compute(&g, &params, &centres, &bodies, &mut fast);
            compute_reference(&g, &params, 40, |p| (centres[p], bodies[p]), &mut old);
            for loc in LOCATIONS {
                let (f, o) = (fast.get(loc), old.get(loc));
                assert_eq!(f.particle, o.particle, "{loc:?}");
                assert_eq!(f.cell, o.cell, "{loc:?}");
                for (a, b) in f.fraction.iter().zip(&o.fraction) {
                    assert!(if *b == 1.0 { *a == 1.0 } else { (a - b).abs() < 5e-6 }, "{a} vs {b}");
                }
            }
        }
    }

    /// Σφ telescopes to the sum of orthant volumes at the bounding corners, so the closed
    /// form conserves the sphere volume to round-off (the quadrature only to ~1e-7).
    #[test]
    fn closed_form_conserves_volume_to_round_off() {
        for d_over_h in [4.0, 8.0, 16.0] {
            let h = 1.0 / d_over_h;
            let g = grid(40, h, true);
            let c = [[1.234_567, 2.345_678, 1.987_654]];
            let mut occ = Occupancy::default();
            compute(
                &g,
                &OccupancyParams::default(),
                &c,
                &[Body::Sphere { radius_m: 0.5 }],
                &mut occ,
            );
            let v = 4.0 / 3.0 * std::f64::consts::PI * 0.125;
            for loc in LOCATIONS {
                let e = (occ.volume_m3(&g, loc, 0) - v) / v;
                assert!(e.abs() < 1e-12, "D/Δ {d_over_h} {loc:?}: relative error {e:e}");
            }
        }
    }

    /// The output is bitwise the same for 1, 2 and 3 rayon threads, with spheres and a
    /// sampled shape, and a reused scratch (also after the particle count changes) gives the
    /// same as a fresh one.
    #[test]
    fn output_is_bitwise_identical_for_any_thread_count() {
        let g = GridSpec {
            n: [30, 24, 20],
            spacing_m: 0.1,
            origin_m: [0.0; 3],
            periodic: [true, false, true],
        };
        let cube = Cube(0.25);
        let mut seed = 9u64;
        let n = 57;
        let items: Vec<([f64; 3], f64, [f64; 4])> = (0..n)
            .map(|_| {
                let c = [3.0 * lcg(&mut seed), 2.4 * lcg(&mut seed), 2.0 * lcg(&mut seed)];
                let a = lcg(&mut seed);
                (c, 0.15 + 0.4 * lcg(&mut seed), [0.0, (a / 2.0).sin(), 0.0, (a / 2.0).cos()])
            })
            .collect();
        let particle = |p: usize| {
            let (c, r, q) = items[p];
            if p % 7 == 3 {
                (c, Body::General { shape: &cube as &dyn InsideQuery, orientation: q })
            } else {
                (c, Body::Sphere { radius_m: r })
            }
        };
        let params = OccupancyParams::default();
        let run = |threads: usize, scratch: &mut OccupancyScratch, count: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a rayon pool of 1 to 3 threads can be built");
            let mut out = Occupancy::default();
            pool.install(|| compute_with(&g, &params, count, particle, scratch, &mut out));
            out
        };
        let mut scratch = OccupancyScratch::default();
        let one = run(1, &mut scratch, n);
        assert!(one.at.iter().all(|s| !s.is_empty()));
        for threads in [2, 3] {
            let out = run(threads, &mut scratch, n);
            for (a, b) in one.at.iter().zip(&out.at) {
                assert_eq!(a.particle, b.particle);
                assert_eq!(a.cell, b.cell);
                assert!(
                    a.fraction.iter().zip(&b.fraction).all(|(x, y)| x.to_bits() == y.to_bits())
                );
            }
        }
        let fewer = run(2, &mut scratch, 20);
        let fresh = run(2, &mut OccupancyScratch::default(), 20);
        assert_eq!(fewer, fresh);
        assert!(fewer.at[0].particle.iter().all(|&p| p < 20));
        let mut ref_out = Occupancy::default();
        compute_reference(&g, &params, n, particle, &mut ref_out);
        for (a, b) in one.at.iter().zip(&ref_out.at) {
            assert_eq!(a.particle, b.particle);
            assert_eq!(a.cell, b.cell);
        }
    }
}

//! Occupancy: the fraction of each fluid control volume (cell centres and the three staggered
//! face locations) covered by each particle, stored sparsely as (particle, cell, fraction).
//!
//! Spheres are integrated accurately: a cell whose control volume lies inside the sphere is 1,
//! one outside is skipped, and a cut cell gets the sphere–box intersection volume from an exact
//! disk–rectangle area A(z) integrated over z by Gauss–Legendre quadrature on the sub-intervals
//! between the tangency points of A (where A is smooth). The fraction is therefore a smooth
//! function of the particle position (no sampling noise as the particle crosses cells).
//! General shapes are sampled with point-inside queries (`samples_per_axis`³ points per cell).
//! Periodic axes wrap; on wall axes control volumes outside the domain are dropped. Only the
//! cells inside a particle's bounding box are visited.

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
                d[a] -= l * (d[a] / l).round();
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

/// Computes the occupancy of all particles at the four locations into `out` (buffers are
/// cleared and reused, so after the first call nothing allocates unless the particles touch
/// more cells than before). Call [`validate_bodies`] once beforehand on untrusted input.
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
        out,
    );
}

/// As [`compute`], with particle `p`'s centre and body given by `particle(p)` for
/// `p in 0..n` (lets a backend describe its particles without building arrays each step).
pub fn compute_with<'a>(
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
            particle_at(grid, params, loc, p as u32, c, &b, s);
        }
    }
}

/// Adds the entries of one particle at one location to `out`.
fn particle_at(
    grid: &GridSpec,
    params: &OccupancyParams,
    loc: Location,
    p: u32,
    c: [f64; 3],
    body: &Body,
    out: &mut SparseFractions,
) {
    let h = grid.spacing_m;
    let r = bounding_radius(body);
    let o = loc.offset();
    let dims = grid.dims(loc);
    // Range of unwrapped indices whose control volume [(i+o-½)Δ, (i+o+½)Δ] meets [c-r, c+r].
    let mut lo = [0i64; 3];
    let mut hi = [0i64; 3];
    for a in 0..3 {
        let x = (c[a] - grid.origin_m[a]) / h - o[a] + 0.5;
        lo[a] = (x - r / h).floor() as i64;
        hi[a] = (x + r / h).floor() as i64;
    }
    let r2 = r * r;
    // Visit cells in increasing wrapped index, so each particle's entries are sorted by cell.
    let order = |a: usize| sorted_range(lo[a], hi[a], dims[a], grid.periodic[a]);
    for k in order(2) {
        let Some(kw) = wrap(k, dims[2], grid.periodic[2]) else { continue };
        for j in order(1) {
            let Some(jw) = wrap(j, dims[1], grid.periodic[1]) else { continue };
            for i in order(0) {
                let Some(iw) = wrap(i, dims[0], grid.periodic[0]) else { continue };
                let u = [i, j, k];
                // Control-volume bounds relative to the particle centre (unwrapped indices, so
                // this is the minimum image).
                let bl: [f64; 3] = std::array::from_fn(|a| {
                    grid.origin_m[a] + (u[a] as f64 + o[a] - 0.5) * h - c[a]
                });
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
                let frac = match body {
                    Body::Sphere { radius_m } => {
                        if far2 <= r2 {
                            1.0
                        } else {
                            sphere_box_volume(bl, bh, *radius_m) / (h * h * h)
                        }
                    }
                    Body::General { shape, orientation } => {
                        sampled_fraction(*shape, *orientation, bl, h, params.samples_per_axis)
                    }
                };
                if frac > 0.0 {
                    let lin = iw + dims[0] * (jw + dims[1] * kw);
                    out.push(p, lin as u32, frac.min(1.0));
                }
            }
        }
    }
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
/// `[lo, hi]`, m³: ∫ A(z) dz with A the exact disk–rectangle area, integrated by Gauss–Legendre
/// on the sub-intervals between the z where the disk radius √(r²−z²) equals the distance to a
/// rectangle edge line or corner (A is analytic in between).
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
}

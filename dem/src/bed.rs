//! Bed generation: seeded random non-overlapping insertion of size classes, dry settling under
//! gravity, bed statistics, and a CSV file format for settled beds.
//!
//! File format (`save`/`load`): UTF-8 text; lines starting with `#` are comments; the first
//! non-comment line is the header below; then one particle per line, SI units, numbers written
//! with Rust's shortest round-trip formatting (bit-exact on reload):
//! `id,class,radius_m,density_kg_m3,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,wx_rad_s,wy_rad_s,wz_rad_s,qw,qx,qy,qz`.
//! Only balls are stored (convex particles need their shape table).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::DemError;
use crate::contact::ContactLaw;
use crate::error::check_param;
use crate::particles::{Particles, Quat, Vec3};
use crate::solver::{Dem, DemParams, check_no_overlap};
use crate::world::{Gravity, World};

/// The CSV header of a bed file.
pub const HEADER: &str = "id,class,radius_m,density_kg_m3,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,wx_rad_s,wy_rad_s,wz_rad_s,qw,qx,qy,qz";

/// One size class of a bed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizeClass {
    /// Sphere diameter, m.
    pub diameter_m: f64,
    /// Number of particles.
    pub count: usize,
    /// Particle density, kg/m³.
    pub density_kg_m3: f64,
}

/// What to insert and where.
#[derive(Debug, Clone, PartialEq)]
pub struct BedSpec {
    /// Size classes; particle ids are assigned class by class in this order from 0, and
    /// `Particles::class` is the index here.
    pub classes: Vec<SizeClass>,
    /// Lower corner of the insertion region (particles lie fully inside), m.
    pub region_min_m: Vec3,
    /// Upper corner of the insertion region, m.
    pub region_max_m: Vec3,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
    /// Random attempts per particle before giving up. Default 20 000.
    pub max_attempts: usize,
}

impl Default for BedSpec {
    /// The seed paper's mixture (770/103/27 spheres of 5/10/15 mm, density 1318 kg/m³) in a
    /// 0.1 m × 0.3 m × 0.1 m region (y vertical), seed 1.
    fn default() -> Self {
        Self {
            classes: vec![
                SizeClass { diameter_m: 0.005, count: 770, density_kg_m3: 1318.0 },
                SizeClass { diameter_m: 0.010, count: 103, density_kg_m3: 1318.0 },
                SizeClass { diameter_m: 0.015, count: 27, density_kg_m3: 1318.0 },
            ],
            region_min_m: Vector3::new(0.0, 0.0, 0.0),
            region_max_m: Vector3::new(0.1, 0.3, 0.1),
            seed: 1,
            max_attempts: 20_000,
        }
    }
}

/// Cells of the insertion grid per axis: cells at least `d_max` wide (so an overlap is always
/// with a particle of the 27 cells around), as fine as that allows (at most 4096 per axis),
/// merged by [`crate::neighbor::capped_cells`] so a few grains in a big world get a coarse grid
/// rather than one that does not fit in memory.
fn insertion_cells(ext: &Vec3, d_max: f64, particles: usize) -> [usize; 3] {
    let n = std::array::from_fn(|a| {
        let f = (ext[a] / d_max).floor();
        if f >= 4096.0 {
            4096
        } else if f >= 1.0 {
            f as usize
        } else {
            1
        }
    });
    crate::neighbor::capped_cells(n, particles)
}

/// Places the spheres of `spec` at random without overlap (largest class first), at rest.
/// Overlaps across periodic boundaries of `world` are checked with the minimum image.
pub fn insert_random(spec: &BedSpec, world: &World) -> Result<Particles, DemError> {
    for (k, c) in spec.classes.iter().enumerate() {
        check_param(
            c.diameter_m > 0.0 && c.diameter_m.is_finite(),
            &format!("classes[{k}].diameter_m"),
            c.diameter_m,
            "> 0",
            "a sphere needs a size",
        )?;
        check_param(
            c.density_kg_m3 > 0.0 && c.density_kg_m3.is_finite(),
            &format!("classes[{k}].density_kg_m3"),
            c.density_kg_m3,
            "> 0",
            "a particle needs mass",
        )?;
    }
    for a in 0..3 {
        check_param(
            spec.region_max_m[a] > spec.region_min_m[a],
            &format!("region_max_m[{a}] - region_min_m[{a}]"),
            spec.region_max_m[a] - spec.region_min_m[a],
            "> 0",
            "the region must have a volume",
        )?;
        check_param(
            spec.region_min_m[a] >= world.min_m[a] && spec.region_max_m[a] <= world.max_m[a],
            &format!("region [{}, {}] on axis {a}", spec.region_min_m[a], spec.region_max_m[a]),
            spec.region_min_m[a],
            &format!("inside the world [{}, {}]", world.min_m[a], world.max_m[a]),
            "particles must start inside the domain",
        )?;
    }
    let d_max = spec.classes.iter().map(|c| c.diameter_m).fold(0.0, f64::max);
    let ext = world.extent_m();
    let total: usize = spec.classes.iter().map(|c| c.count).sum();
    let n_cell = insertion_cells(&ext, d_max, total);
    let total_cells = n_cell[0] * n_cell[1] * n_cell[2];
    let cell_of = |x: &Vec3| -> [usize; 3] {
        let mut c = [0; 3];
        for a in 0..3 {
            let f = ((x[a] - world.min_m[a]) / ext[a] * n_cell[a] as f64).floor();
            c[a] = if f <= 0.0 { 0 } else { (f as usize).min(n_cell[a] - 1) };
        }
        c
    };
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); total_cells];
    let mut order: Vec<usize> = (0..spec.classes.len()).collect();
    order.sort_by(|&a, &b| {
        spec.classes[b].diameter_m.total_cmp(&spec.classes[a].diameter_m).then(a.cmp(&b))
    });
    let mut first_id = vec![0u64; spec.classes.len()];
    let mut acc = 0u64;
    for (k, c) in spec.classes.iter().enumerate() {
        first_id[k] = acc;
        acc += c.count as u64;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut p = Particles::new();
    let mut placed_pos: Vec<Vec3> = Vec::new();
    let mut placed_r: Vec<f64> = Vec::new();
    let mut index = 0usize;
    for &k in &order {
        let c = spec.classes[k];
        let r = 0.5 * c.diameter_m;
        let lo = spec.region_min_m + Vec3::repeat(r);
        let hi = spec.region_max_m - Vec3::repeat(r);
        if (0..3).any(|a| hi[a] < lo[a]) && c.count > 0 {
            return Err(DemError::PackingImpossible {
                index,
                class: k,
                diameter_m: c.diameter_m,
                attempts: 0,
                placed: index,
            });
        }
        for m in 0..c.count {
            let mut ok = false;
            for _ in 0..spec.max_attempts.max(1) {
                let x = Vector3::new(
                    lo.x + (hi.x - lo.x) * rng.random::<f64>(),
                    lo.y + (hi.y - lo.y) * rng.random::<f64>(),
                    lo.z + (hi.z - lo.z) * rng.random::<f64>(),
                );
                let cc = cell_of(&x);
                let mut free = true;
                'search: for dz in -1i64..=1 {
                    for dy in -1i64..=1 {
                        for dx in -1i64..=1 {
                            let mut idx = [0usize; 3];
                            let dd = [dx, dy, dz];
                            let mut skip = false;
                            for a in 0..3 {
                                let v = cc[a] as i64 + dd[a];
                                let nn = n_cell[a] as i64;
                                if v < 0 || v >= nn {
                                    if world.periodic[a] {
                                        idx[a] = v.rem_euclid(nn) as usize;
                                    } else {
                                        skip = true;
                                    }
                                } else {
                                    idx[a] = v as usize;
                                }
                            }
                            if skip {
                                continue;
                            }
                            let cell = idx[0] + n_cell[0] * (idx[1] + n_cell[1] * idx[2]);
                            for &j in &grid[cell] {
                                let d = world.min_image(placed_pos[j as usize] - x, &ext);
                                let s = r + placed_r[j as usize];
                                if d.norm_squared() < s * s {
                                    free = false;
                                    break 'search;
                                }
                            }
                        }
                    }
                }
                if free {
                    let cell = cc[0] + n_cell[0] * (cc[1] + n_cell[1] * cc[2]);
                    grid[cell].push(placed_pos.len() as u32);
                    placed_pos.push(x);
                    placed_r.push(r);
                    p.push_ball(first_id[k] + m as u64, k as u16, x, r, c.density_kg_m3)?;
                    ok = true;
                    break;
                }
            }
            if !ok {
                return Err(DemError::PackingImpossible {
                    index,
                    class: k,
                    diameter_m: c.diameter_m,
                    attempts: spec.max_attempts,
                    placed: index,
                });
            }
            index += 1;
        }
    }
    // Store in id order.
    let mut by_id: Vec<usize> = (0..p.len()).collect();
    by_id.sort_by_key(|&i| p.id[i]);
    let mut q = Particles::new();
    for &i in &by_id {
        q.push_ball(
            p.id[i],
            p.class[i],
            p.position_m[i],
            p.radius_m[i],
            spec.classes[p.class[i] as usize].density_kg_m3,
        )?;
    }
    Ok(q)
}

/// Dry-settling parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleParams {
    /// Settled when the kinetic energy per unit mass falls below this, J/kg (= m²/s²).
    /// Default 1e-6 (an rms speed of about 1.4 mm/s).
    pub ke_threshold_j_per_kg: f64,
    /// Give up (error) after this much simulated time, s. Default 10.
    pub max_time_s: f64,
    /// Interval between kinetic-energy checks and progress reports, s. Default 0.01.
    pub check_every_s: f64,
    /// Sub-step, s; `None` = the crate's stable sub-step for the law. Default `None`.
    pub dt_s: Option<f64>,
    /// Solver parameters (skin, Courant factor). Default `DemParams::default()`.
    pub dem: DemParams,
}

impl Default for SettleParams {
    fn default() -> Self {
        Self {
            ke_threshold_j_per_kg: 1e-6,
            max_time_s: 10.0,
            check_every_s: 0.01,
            dt_s: None,
            dem: DemParams::default(),
        }
    }
}

/// Progress of a settling run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleProgress {
    /// Simulated time, s.
    pub time_s: f64,
    /// Sub-steps so far.
    pub steps: u64,
    /// Kinetic energy per unit mass, J/kg.
    pub ke_j_per_kg: f64,
    /// Particle–particle contacts.
    pub contacts: usize,
}

/// Result of a settling run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleReport {
    /// Simulated time, s.
    pub time_s: f64,
    /// Sub-steps taken.
    pub steps: u64,
    /// Sub-step used, s.
    pub dt_s: f64,
    /// Final kinetic energy per unit mass, J/kg.
    pub ke_j_per_kg: f64,
    /// Final particle–particle contacts.
    pub contacts: usize,
    /// Largest overlap / smaller radius at the end.
    pub max_overlap_ratio: f64,
}

/// Settles `p` under the gravity of `world` (which must be on) until the kinetic energy per
/// unit mass is below the threshold, after at least the free-fall time of the highest particle
/// to the lowest. Particle slots are sorted spatially (ids unchanged).
pub fn settle(
    p: &mut Particles,
    world: &World,
    law: &ContactLaw,
    params: &SettleParams,
    progress: &mut dyn FnMut(SettleProgress),
) -> Result<SettleReport, DemError> {
    let g = match world.gravity {
        Gravity::On { acceleration_m_s2 } if acceleration_m_s2.norm() > 0.0 => acceleration_m_s2,
        _ => {
            return Err(DemError::InvalidParameter {
                field: "world.gravity".into(),
                value: format!("{:?}", world.gravity),
                allowed: "Gravity::On with a non-zero acceleration".into(),
                reason: "dry settling needs gravity (a coupled run gets it from the fluid instead)"
                    .into(),
            });
        }
    };
    check_param(
        params.ke_threshold_j_per_kg > 0.0,
        "settle.ke_threshold_j_per_kg",
        params.ke_threshold_j_per_kg,
        "> 0",
        "a threshold of zero is never reached",
    )?;
    check_param(
        params.check_every_s > 0.0,
        "settle.check_every_s",
        params.check_every_s,
        "> 0",
        "time must advance between checks",
    )?;
    let mut dem = Dem::new(world.clone(), *law, params.dem)?;
    let dt = match params.dt_s {
        Some(d) => {
            check_param(d > 0.0 && d.is_finite(), "settle.dt_s", d, "> 0", "time must advance")?;
            d
        }
        None => dem.stable_step(p).dt_s,
    };
    let gh = g.normalize();
    let heights: Vec<f64> = p.position_m.iter().map(|x| -x.dot(&gh)).collect();
    let span = heights.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - heights.iter().copied().fold(f64::INFINITY, f64::min);
    let t_fall = (2.0 * span.max(0.0) / g.norm()).sqrt();
    let r_max = p.radius_m.iter().copied().fold(0.0, f64::max);
    p.sort_spatially(&world.min_m, 2.0 * r_max);
    let n_chunk = ((params.check_every_s / dt).round() as usize).max(1);
    let mass = p.total_mass_kg().max(f64::MIN_POSITIVE);
    let mut t = 0.0;
    let mut steps = 0u64;
    let mut since_sort = 0.0;
    loop {
        let rep = dem.advance(p, &[], &[], dt * n_chunk as f64, n_chunk)?;
        t += dt * n_chunk as f64;
        since_sort += dt * n_chunk as f64;
        steps += n_chunk as u64;
        let ke = p.kinetic_energy_j() / mass;
        progress(SettleProgress { time_s: t, steps, ke_j_per_kg: ke, contacts: rep.contacts });
        if t >= t_fall && ke < params.ke_threshold_j_per_kg {
            return Ok(SettleReport {
                time_s: t,
                steps,
                dt_s: dt,
                ke_j_per_kg: ke,
                contacts: rep.contacts,
                max_overlap_ratio: rep.max_overlap_ratio,
            });
        }
        if t >= params.max_time_s {
            return Err(DemError::NotSettled {
                time_s: t,
                ke_j_per_kg: ke,
                threshold_j_per_kg: params.ke_threshold_j_per_kg,
            });
        }
        if since_sort > 0.1 {
            p.sort_spatially(&world.min_m, 2.0 * r_max);
            since_sort = 0.0;
        }
    }
}

/// Geometric statistics of a bed of balls.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BedStats {
    /// Mean height of particle centres along −g (the up direction given), m.
    pub mean_height_m: f64,
    /// Largest top (centre + radius) along up, m.
    pub top_m: f64,
    /// Mean number of particle–particle contacts (overlap > 0) per particle.
    pub mean_coordination: f64,
    /// Number of particle–particle contacts.
    pub contacts: usize,
}

/// Bed statistics from positions alone (same code for our beds and a peer's), with `up` the
/// vertical unit vector. Contacts are pairs with centre distance below the radius sum.
pub fn stats(p: &Particles, world: &World, up: &Vec3) -> Result<BedStats, DemError> {
    let n = p.len().max(1) as f64;
    let mean_height_m = p.position_m.iter().map(|x| x.dot(up)).sum::<f64>() / n;
    let top_m = (0..p.len())
        .map(|i| p.position_m[i].dot(up) + p.radius_m[i])
        .fold(f64::NEG_INFINITY, f64::max);
    let mut tmp = p.clone();
    let mut cells = crate::neighbor::CellList::default();
    cells.rebuild(&mut tmp, world, 1e-9)?;
    let ext = world.extent_m();
    let mut contacts = 0;
    for &[a, b] in &tmp.contacts.pairs {
        let (a, b) = (a as usize, b as usize);
        let d = world.min_image(tmp.position_m[b] - tmp.position_m[a], &ext).norm();
        if d < tmp.radius_m[a] + tmp.radius_m[b] {
            contacts += 1;
        }
    }
    Ok(BedStats { mean_height_m, top_m, mean_coordination: 2.0 * contacts as f64 / n, contacts })
}

/// Writes balls to a bed file (format in the module docs).
pub fn save(p: &Particles, path: &Path) -> Result<(), DemError> {
    let err = |reason: String| DemError::BedFile { path: path.display().to_string(), reason };
    let mut s = String::new();
    s.push_str(
        "# dem bed v1: one sphere per line, SI units, orientation quaternion (w, x, y, z)\n",
    );
    s.push_str(HEADER);
    s.push('\n');
    for i in 0..p.len() {
        if !p.shape[i].is_ball() {
            return Err(err(format!(
                "particle {} is not a ball; bed files store balls only",
                p.id[i]
            )));
        }
        let vol = 4.0 / 3.0 * std::f64::consts::PI * p.radius_m[i].powi(3);
        let (x, v, w) = (p.position_m[i], p.velocity_m_s[i], p.omega_rad_s[i]);
        let q = p.orientation[i].quaternion();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.id[i],
            p.class[i],
            p.radius_m[i],
            p.mass_kg[i] / vol,
            x.x,
            x.y,
            x.z,
            v.x,
            v.y,
            v.z,
            w.x,
            w.y,
            w.z,
            q.w,
            q.i,
            q.j,
            q.k
        );
    }
    std::fs::write(path, s).map_err(|e| err(format!("cannot write: {e}")))
}

/// Reads a bed file written by [`save`].
pub fn load(path: &Path) -> Result<Particles, DemError> {
    let err = |reason: String| DemError::BedFile { path: path.display().to_string(), reason };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let mut p = Particles::new();
    let mut header_seen = false;
    let mut seen = std::collections::HashSet::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !header_seen {
            if line != HEADER {
                return Err(err(format!(
                    "line {}: expected the header '{HEADER}', found '{line}'",
                    ln + 1
                )));
            }
            header_seen = true;
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 17 {
            return Err(err(format!(
                "line {}: expected 17 comma-separated fields, found {}",
                ln + 1,
                f.len()
            )));
        }
        let num = |k: usize| -> Result<f64, DemError> {
            f[k].trim()
                .parse::<f64>()
                .map_err(|e| err(format!("line {}: field {} ('{}'): {e}", ln + 1, k + 1, f[k])))
        };
        let id: u64 =
            f[0].trim().parse().map_err(|e| err(format!("line {}: id '{}': {e}", ln + 1, f[0])))?;
        let class: u16 = f[1]
            .trim()
            .parse()
            .map_err(|e| err(format!("line {}: class '{}': {e}", ln + 1, f[1])))?;
        if !seen.insert(id) {
            return Err(err(format!("line {}: duplicate particle id {id}", ln + 1)));
        }
        let k = p
            .push_ball(id, class, Vector3::new(num(4)?, num(5)?, num(6)?), num(2)?, num(3)?)
            .map_err(|e| err(format!("line {}: {e}", ln + 1)))?;
        p.velocity_m_s[k] = Vector3::new(num(7)?, num(8)?, num(9)?);
        p.omega_rad_s[k] = Vector3::new(num(10)?, num(11)?, num(12)?);
        let q = nalgebra::Quaternion::new(num(13)?, num(14)?, num(15)?, num(16)?);
        if q.norm().is_nan() || q.norm() <= 0.0 {
            return Err(err(format!("line {}: zero orientation quaternion", ln + 1)));
        }
        p.orientation[k] = Quat::from_quaternion(q);
        for (what, v) in [
            ("position", p.position_m[k]),
            ("velocity", p.velocity_m_s[k]),
            ("angular velocity", p.omega_rad_s[k]),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(err(format!("line {}: particle {id} has a non-finite {what}", ln + 1)));
            }
        }
    }
    if !header_seen {
        return Err(err(format!("no header line '{HEADER}' found")));
    }
    Ok(p)
}

/// Loads a bed and checks that it fits `world` without overlaps deeper than `max_overlap_m`
/// (settled beds carry small contact overlaps). Names the offending particles.
pub fn load_checked(path: &Path, world: &World, max_overlap_m: f64) -> Result<Particles, DemError> {
    let p = load(path)?;
    if p.is_empty() {
        return Err(DemError::BedFile {
            path: path.display().to_string(),
            reason: "it holds no particles (only the header); give a bed with at least one \
                     particle, or drop the file from the scene for a run without particles"
                .into(),
        });
    }
    crate::neighbor::check_domain(&p, world)?;
    let _ = check_no_overlap; // the strict check is for insertion
    let mut tmp = p.clone();
    let mut cells = crate::neighbor::CellList::default();
    cells.rebuild(&mut tmp, world, 1e-9)?;
    let ext = world.extent_m();
    for &[a, b] in &tmp.contacts.pairs {
        let (a, b) = (a as usize, b as usize);
        let d = world.min_image(tmp.position_m[b] - tmp.position_m[a], &ext).norm();
        let ov = tmp.radius_m[a] + tmp.radius_m[b] - d;
        if ov > max_overlap_m {
            return Err(DemError::Overlap {
                id_a: tmp.id[a],
                id_b: tmp.id[b],
                overlap_m: ov,
                context: format!("loading {}", path.display()),
            });
        }
    }
    Ok(p)
}

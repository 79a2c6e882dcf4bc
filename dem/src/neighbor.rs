//! Broad phase: a deterministic cell list building a Verlet pair list with a skin, rebuilt on
//! displacement, with the tangential contact history carried across rebuilds.

use rayon::prelude::*;

use crate::DemError;
use crate::particles::{Particles, Vec3};
use crate::world::World;

/// Forces of one pair: force on the second particle (the first gets −f) and the two torques.
#[derive(Debug, Clone, Copy, Default)]
pub struct PairForce {
    /// Force on particle `b`, N (particle `a` receives −f).
    pub f: Vec3,
    /// Torque on particle `a`, N m.
    pub ta: Vec3,
    /// Torque on particle `b`, N m.
    pub tb: Vec3,
}

/// Neighbour list, contact history and last contact forces of a particle set.
///
/// Pairs (a, b) with a < b are sorted by (a, b); `xi` holds the tangential spring
/// displacement of each pair (of b relative to a), `wall_xi` one per (particle, wall).
#[derive(Debug, Clone, Default)]
pub struct ContactState {
    pub(crate) built: bool,
    pub(crate) n: usize,
    pub(crate) n_walls: usize,
    pub(crate) skin_m: f64,
    pub(crate) pairs: Vec<[u32; 2]>,
    pub(crate) first_off: Vec<u32>,
    pub(crate) xi: Vec<Vec3>,
    pub(crate) second_off: Vec<u32>,
    pub(crate) second_pairs: Vec<u32>,
    pub(crate) wall_xi: Vec<Vec3>,
    pub(crate) ref_pos: Vec<Vec3>,
    pub(crate) force: Vec<Vec3>,
    pub(crate) torque: Vec<Vec3>,
    pub(crate) forces_valid: bool,
    pub(crate) pair_out: Vec<PairForce>,
    /// Packed position, radius, dashpot velocity and spin per particle (written by the drift,
    /// read by the pair loop and the walls). The dashpot velocity is the half-step velocity
    /// plus half a kick with the previous acceleration (a prediction of the full-step
    /// velocity), m/s; the spin likewise, rad/s.
    pub(crate) kin: Vec<crate::forces::Kin>,
    /// The records the fused step on several threads writes while the other segments still
    /// read `kin` (swapped with it after the step; `solver::Dem::fused_step`).
    pub(crate) kin_next: Vec<crate::forces::Kin>,
    /// Pair force (0..3) and torque (3..6) sums per particle of the one-thread force pass.
    pub(crate) acc: Vec<[f64; 6]>,
    /// Whether every entry of `acc` is zero (the gather clears what it reads).
    pub(crate) acc_zero: bool,
    // Double buffers for the history merge (kept to avoid allocation).
    pub(crate) pairs_old: Vec<[u32; 2]>,
    pub(crate) first_off_old: Vec<u32>,
    pub(crate) xi_old: Vec<Vec3>,
    /// Per-particle kick factors of the current advance: [1/m, h/I] (`solver::fill_kick`).
    pub(crate) kick: Vec<[f64; 2]>,
    /// Scratch of the segmented pair sums on several threads.
    pub(crate) segments: crate::segments::SegmentScratch,
    /// Whether every particle was a ball at the last rebuild (fast path).
    pub(crate) all_balls: bool,
    /// Number of neighbour-list rebuilds so far.
    pub rebuilds: u64,
}

/// The persistent contact state of a particle set ([`ContactState::history`]): what a
/// checkpoint must keep so a restarted run continues bitwise.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactHistory {
    /// Verlet pairs (a, b), a < b, sorted.
    pub pairs: Vec<[u32; 2]>,
    /// Tangential spring of each pair (of b relative to a), m.
    pub xi: Vec<Vec3>,
    /// Tangential spring of each (particle, wall), particle-major, m.
    pub wall_xi: Vec<Vec3>,
    /// Number of walls the springs are for.
    pub n_walls: usize,
    /// Verlet skin the list was built with, m.
    pub skin_m: f64,
    /// Positions at the last rebuild (the displacement trigger), m.
    pub ref_pos: Vec<Vec3>,
    /// Last contact force per particle, N.
    pub force: Vec<Vec3>,
    /// Last contact torque per particle, N·m.
    pub torque: Vec<Vec3>,
    /// Rebuilds so far.
    pub rebuilds: u64,
}

impl ContactState {
    /// Forgets the neighbour list (history is kept for pairs that survive the next rebuild,
    /// unless the particle count changed).
    pub fn invalidate(&mut self) {
        self.built = false;
        self.forces_valid = false;
    }

    /// Number of pairs in the Verlet list.
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// Last contact force on each particle (particle–particle plus walls), N.
    pub fn force_n(&self) -> &[Vec3] {
        &self.force
    }

    /// Last contact torque on each particle, N m.
    pub fn torque_n_m(&self) -> &[Vec3] {
        &self.torque
    }

    /// Derives the incidence lists and sizes the per-particle buffers from `pairs` (sorted,
    /// with `first_off` and `xi` filled) and marks the list built. `cursor` is scratch.
    /// `same_n`: the particle set is the one the wall springs were kept for.
    fn index_pairs(
        &mut self,
        n: usize,
        all_balls: bool,
        nw: usize,
        skin_m: f64,
        same_n: bool,
        cursor: &mut Vec<u32>,
    ) {
        // Incidence of each particle as the second member, in pair order.
        self.second_off.clear();
        self.second_off.resize(n + 1, 0);
        for pr in &self.pairs {
            self.second_off[pr[1] as usize + 1] += 1;
        }
        for i in 0..n {
            self.second_off[i + 1] += self.second_off[i];
        }
        self.second_pairs.resize(self.pairs.len(), 0);
        cursor.clear();
        cursor.extend_from_slice(&self.second_off[..n]);
        for (k, pr) in self.pairs.iter().enumerate() {
            let b = pr[1] as usize;
            self.second_pairs[cursor[b] as usize] = k as u32;
            cursor[b] += 1;
        }
        if self.wall_xi.len() != n * nw || !same_n || self.n_walls != nw {
            self.wall_xi.clear();
            self.wall_xi.resize(n * nw, Vec3::zeros());
        }
        self.pair_out.resize(self.pairs.len(), PairForce::default());
        self.segments.invalidate();
        self.force.resize(n, Vec3::zeros());
        self.torque.resize(n, Vec3::zeros());
        self.kin.resize(n, crate::forces::Kin::default());
        self.kin_next.resize(n, crate::forces::Kin::default());
        self.acc.resize(n, [0.0; 6]);
        self.acc_zero = false;
        self.all_balls = all_balls;
        self.n = n;
        self.n_walls = nw;
        self.skin_m = skin_m;
        self.built = true;
    }

    /// The persistent part of the contact state, for a checkpoint: the pair list with its
    /// tangential springs, the wall springs, the rebuild reference positions and the last
    /// forces (velocity Verlet starts the next sub-step from them). `None` before the first
    /// force evaluation (nothing to keep: a restore then starts like a fresh run).
    pub fn history(&self) -> Option<ContactHistory> {
        if !(self.built && self.forces_valid) {
            return None;
        }
        Some(ContactHistory {
            pairs: self.pairs.clone(),
            xi: self.xi.clone(),
            wall_xi: self.wall_xi.clone(),
            n_walls: self.n_walls,
            skin_m: self.skin_m,
            ref_pos: self.ref_pos.clone(),
            force: self.force.clone(),
            torque: self.torque.clone(),
            rebuilds: self.rebuilds,
        })
    }

    /// Restores what [`ContactState::history`] saved, for the particles `p` (same particles,
    /// same order, same walls; called through [`Particles::restore_contacts`]), so the next
    /// [`crate::Dem::advance`] continues bitwise as the saved run would have. Checks every length and that the pairs are sorted, distinct and in
    /// range.
    pub(crate) fn restore(&mut self, p: &Particles, h: ContactHistory) -> Result<(), DemError> {
        let n = p.len();
        let bad = |what: &str, detail: String| DemError::Restart { what: what.into(), detail };
        if h.xi.len() != h.pairs.len() {
            return Err(bad(
                "contact history xi",
                format!("{} springs for {} pairs", h.xi.len(), h.pairs.len()),
            ));
        }
        for (what, len) in
            [("ref_pos", h.ref_pos.len()), ("force", h.force.len()), ("torque", h.torque.len())]
        {
            if len != n {
                return Err(bad(
                    &format!("contact history {what}"),
                    format!("{len} entries for {n} particles"),
                ));
            }
        }
        if h.wall_xi.len() != n * h.n_walls {
            return Err(bad(
                "contact history wall_xi",
                format!("{} entries for {n} particles × {} walls", h.wall_xi.len(), h.n_walls),
            ));
        }
        if !(h.skin_m.is_finite() && h.skin_m > 0.0) {
            return Err(bad(
                "contact history skin_m",
                format!("{} m; must be finite and > 0", h.skin_m),
            ));
        }
        for (k, pr) in h.pairs.iter().enumerate() {
            let sorted = k == 0 || h.pairs[k - 1] < *pr;
            if !(pr[0] < pr[1] && (pr[1] as usize) < n && sorted) {
                return Err(bad(
                    "contact history pairs",
                    format!("pair {k} = {pr:?} is not a < b < {n} in strictly increasing order"),
                ));
            }
        }
        self.first_off.clear();
        self.first_off.resize(n + 1, 0);
        for pr in &h.pairs {
            self.first_off[pr[0] as usize + 1] += 1;
        }
        for i in 0..n {
            self.first_off[i + 1] += self.first_off[i];
        }
        self.pairs = h.pairs;
        self.xi = h.xi;
        self.wall_xi = h.wall_xi;
        self.ref_pos = h.ref_pos;
        self.force = h.force;
        self.torque = h.torque;
        self.rebuilds = h.rebuilds;
        let mut cursor = Vec::new();
        // The wall springs are this particle set's: index_pairs keeps them when n and the
        // wall count agree.
        self.n = n;
        self.n_walls = h.n_walls;
        let all_balls = p.shape.iter().all(|s| s.is_ball());
        self.index_pairs(n, all_balls, h.n_walls, h.skin_m, true, &mut cursor);
        self.forces_valid = true;
        Ok(())
    }

    /// Reorders with `order[new] = old`, `new_of_old[old] = new`.
    pub(crate) fn permute(&mut self, order: &[usize], new_of_old: &[u32]) {
        if self.n != order.len() || self.first_off.len() != order.len() + 1 {
            self.pairs.clear();
            self.xi.clear();
            self.first_off.clear();
            self.wall_xi.clear();
            self.built = false;
            self.forces_valid = false;
            return;
        }
        let mut list: Vec<([u32; 2], Vec3)> = self
            .pairs
            .iter()
            .zip(&self.xi)
            .map(|(&[a, b], &x)| {
                let (na, nb) = (new_of_old[a as usize], new_of_old[b as usize]);
                if na < nb { ([na, nb], x) } else { ([nb, na], -x) }
            })
            .collect();
        list.sort_by_key(|(p, _)| *p);
        self.pairs = list.iter().map(|(p, _)| *p).collect();
        self.xi = list.iter().map(|(_, x)| *x).collect();
        let n = order.len();
        self.first_off = vec![0; n + 1];
        for p in &self.pairs {
            self.first_off[p[0] as usize + 1] += 1;
        }
        for i in 0..n {
            self.first_off[i + 1] += self.first_off[i];
        }
        let nw = self.n_walls;
        if self.wall_xi.len() == n * nw {
            let old = std::mem::take(&mut self.wall_xi);
            self.wall_xi =
                order.iter().flat_map(|&o| old[o * nw..(o + 1) * nw].iter().copied()).collect();
        }
        let perm = |v: &mut Vec<Vec3>| {
            if v.len() == n {
                let o: Vec<Vec3> = order.iter().map(|&i| v[i]).collect();
                *v = o;
            }
        };
        perm(&mut self.force);
        perm(&mut self.torque);
        perm(&mut self.ref_pos);
        // The pair list is sorted but was built for the old positions' ordering: rebuild on
        // the next step, merging the history from the permuted list.
        self.built = false;
        self.forces_valid = false;
    }
}

/// Scratch of the cell list (owned by the solver, reused between rebuilds).
#[derive(Debug, Clone, Default)]
pub struct CellList {
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    cell_fill: Vec<u32>,
    cell_of: Vec<u32>,
    nbr: Vec<u32>,
    nbr_count: Vec<u32>,
    stride: usize,
}

/// Per-axis cell layout.
#[derive(Debug, Clone, Copy)]
struct Grid {
    n: [usize; 3],
    inv_h: [f64; 3],
}

impl CellList {
    /// Rebuilds the Verlet list of `p` with skin `skin_m`, merging the old history.
    pub fn rebuild(
        &mut self,
        p: &mut Particles,
        world: &World,
        skin_m: f64,
    ) -> Result<(), DemError> {
        let n = p.len();
        let nw = world.walls.len();
        let ext = world.extent_m();
        check_domain(p, world)?;
        let r_max = p.radius_m.iter().copied().fold(0.0, f64::max);
        let h_min = 2.0 * r_max + skin_m;
        let mut grid = Grid { n: [1; 3], inv_h: [0.0; 3] };
        for a in 0..3 {
            // Minimum image is exact for every contact when half the box exceeds the largest
            // contact distance 2 r_max (pairs farther apart are never in contact).
            if world.periodic[a] && ext[a] <= 4.0 * r_max {
                return Err(DemError::InvalidParameter {
                    field: format!("world extent along periodic axis {a}"),
                    value: format!("{}", ext[a]),
                    allowed: format!("> {} m (twice the largest particle diameter)", 4.0 * r_max),
                    reason: "the minimum-image convention needs the box to be more than twice the largest contact distance".into(),
                });
            }
            let na = ((ext[a] / h_min).floor() as usize).clamp(1, 1 << 20);
            grid.n[a] = na;
            grid.inv_h[a] = na as f64 / ext[a];
        }
        grid.n = capped_cells(grid.n, n);
        for a in 0..3 {
            grid.inv_h[a] = grid.n[a] as f64 / ext[a];
        }
        let ncell = grid.n[0] * grid.n[1] * grid.n[2];
        // Counting sort of particles into cells (serial, deterministic).
        self.cell_of.resize(n, 0);
        for i in 0..n {
            self.cell_of[i] = cell_index(&grid, &(p.position_m[i] - world.min_m)) as u32;
        }
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        for &c in &self.cell_of {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.cell_items.resize(n, 0);
        self.cell_fill.clear();
        self.cell_fill.extend_from_slice(&self.cell_start[..ncell]);
        for i in 0..n {
            let c = self.cell_of[i] as usize;
            self.cell_items[self.cell_fill[c] as usize] = i as u32;
            self.cell_fill[c] += 1;
        }
        // Neighbour candidates with j > i, into a fixed-stride buffer (grown on overflow).
        if self.stride == 0 {
            self.stride = 32;
        }
        loop {
            let stride = self.stride;
            self.nbr.resize(n * stride, 0);
            self.nbr_count.resize(n, 0);
            let cs = &self.cell_start;
            let ci = &self.cell_items;
            let cof = &self.cell_of;
            let pos = &p.position_m;
            let rad = &p.radius_m;
            let overflow = self
                .nbr
                .par_chunks_mut(stride)
                .zip(self.nbr_count.par_iter_mut())
                .enumerate()
                .map(|(i, (out, cnt))| {
                    let mut k = 0usize;
                    let mut need = 0usize;
                    let c = cof[i] as usize;
                    let cx = c % grid.n[0];
                    let cy = (c / grid.n[0]) % grid.n[1];
                    let cz = c / (grid.n[0] * grid.n[1]);
                    let xi = pos[i];
                    let ri = rad[i];
                    for oz in offsets(grid.n[2], world.periodic[2], cz) {
                        for oy in offsets(grid.n[1], world.periodic[1], cy) {
                            for ox in offsets(grid.n[0], world.periodic[0], cx) {
                                let cc = ox + grid.n[0] * (oy + grid.n[1] * oz);
                                for &j in &ci[cs[cc] as usize..cs[cc + 1] as usize] {
                                    if j as usize <= i {
                                        continue;
                                    }
                                    let d = world.min_image(pos[j as usize] - xi, &ext);
                                    let cut = ri + rad[j as usize] + skin_m;
                                    if d.norm_squared() < cut * cut {
                                        if k < out.len() {
                                            out[k] = j;
                                        }
                                        k += 1;
                                        need = need.max(k);
                                    }
                                }
                            }
                        }
                    }
                    let kk = k.min(out.len());
                    out[..kk].sort_unstable();
                    *cnt = k as u32;
                    need
                })
                .max()
                .unwrap_or(0);
            if overflow <= stride {
                break;
            }
            self.stride = overflow.next_power_of_two();
        }
        // Swap the current list into the old buffers and compact the new one.
        let all_balls = p.shape.iter().all(|s| s.is_ball());
        let cs = &mut p.contacts;
        let same_n = cs.n == n && cs.first_off.len() == n + 1;
        std::mem::swap(&mut cs.pairs, &mut cs.pairs_old);
        std::mem::swap(&mut cs.first_off, &mut cs.first_off_old);
        std::mem::swap(&mut cs.xi, &mut cs.xi_old);
        cs.pairs.clear();
        cs.first_off.clear();
        cs.first_off.push(0);
        cs.xi.clear();
        for i in 0..n {
            let cnt = self.nbr_count[i] as usize;
            let new = &self.nbr[i * self.stride..i * self.stride + cnt];
            // Merge history with the old (sorted) list of i.
            let old: &[[u32; 2]] = if same_n {
                &cs.pairs_old[cs.first_off_old[i] as usize..cs.first_off_old[i + 1] as usize]
            } else {
                &[]
            };
            let old_base = if same_n { cs.first_off_old[i] as usize } else { 0 };
            let mut o = 0usize;
            for &j in new {
                while o < old.len() && old[o][1] < j {
                    o += 1;
                }
                let x = if o < old.len() && old[o][1] == j {
                    cs.xi_old[old_base + o]
                } else {
                    Vec3::zeros()
                };
                cs.pairs.push([i as u32, j]);
                cs.xi.push(x);
            }
            cs.first_off.push(cs.pairs.len() as u32);
        }
        cs.ref_pos.clear();
        cs.ref_pos.extend_from_slice(&p.position_m);
        cs.index_pairs(n, all_balls, nw, skin_m, same_n, &mut self.cell_of);
        cs.rebuilds += 1;
        Ok(())
    }
}

#[inline]
fn cell_index(g: &Grid, rel: &Vec3) -> usize {
    let mut c = [0usize; 3];
    for a in 0..3 {
        let f = (rel[a] * g.inv_h[a]).floor();
        c[a] = if f <= 0.0 { 0 } else { (f as usize).min(g.n[a] - 1) };
    }
    c[0] + g.n[0] * (c[1] + g.n[1] * c[2])
}

/// Neighbouring cell coordinates along one axis, without duplicates.
#[inline]
fn offsets(n: usize, periodic: bool, c: usize) -> impl Iterator<Item = usize> {
    let mut v = [usize::MAX; 3];
    let mut k = 0;
    if n == 1 {
        v[0] = 0;
    } else if n == 2 {
        v[0] = 0;
        v[1] = 1;
    } else {
        if c > 0 {
            v[k] = c - 1;
            k += 1;
        } else if periodic {
            v[k] = n - 1;
            k += 1;
        }
        v[k] = c;
        k += 1;
        if c + 1 < n {
            v[k] = c + 1;
        } else if periodic {
            v[k] = 0;
        }
    }
    v.into_iter().filter(|&x| x != usize::MAX)
}

/// A cell grid of `n` cells per axis merged to at most about eight cells per particle (and at
/// least 64 cells' worth of cap): cells no smaller than the contact range are all correctness
/// needs, and coarser cells stay correct, but beyond that they only cost memory (a few tiny
/// grains in a large box would otherwise ask for gigabytes). Halves the axis with the most
/// cells first (the first of equals). Shared by the cell list and the insertion grid.
pub(crate) fn capped_cells(mut n: [usize; 3], particles: usize) -> [usize; 3] {
    let cap = 8 * particles.max(8);
    while n.iter().product::<usize>() > cap {
        let a = (0..3).fold(0, |b, a| if n[a] > n[b] { a } else { b });
        n[a] = n[a].div_ceil(2);
    }
    n
}

/// Fails with the first particle outside the domain along a non-periodic axis, or non-finite.
pub(crate) fn check_domain(p: &Particles, world: &World) -> Result<(), DemError> {
    for i in 0..p.len() {
        let x = p.position_m[i];
        for a in 0..3 {
            let out = !x[a].is_finite()
                || (!world.periodic[a] && (x[a] < world.min_m[a] || x[a] > world.max_m[a]));
            if out {
                // A plane wall on the bound it crossed, facing into the domain.
                let bound = if x[a] < world.min_m[a] { world.min_m[a] } else { world.max_m[a] };
                let walled = x[a].is_finite()
                    && world
                        .walls
                        .iter()
                        .any(|w| w.normal[a].abs() > 0.999 && (w.point_m[a] - bound).abs() <= 1e-9);
                let fix = if walled {
                    format!(
                        "it went through the wall at {} = {bound} m, so its contacts are too \
                         soft for its speed (an overlap reached its radius): raise the normal \
                         stiffness, or start the particles slower or closer to the wall",
                        ["x", "y", "z"][a]
                    )
                } else {
                    "enlarge the domain, add a wall, or make the axis periodic".to_string()
                };
                return Err(DemError::OutsideDomain {
                    id: p.id[i],
                    x_m: x.x,
                    y_m: x.y,
                    z_m: x.z,
                    axis: a,
                    min_m: world.min_m[a],
                    max_m: world.max_m[a],
                    fix,
                });
            }
        }
    }
    Ok(())
}

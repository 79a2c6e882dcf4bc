//! The DEM solver: velocity-Verlet sub-steps (LIGGGHTS `nve/sphere` order) with the external
//! load held fixed, contacts from the Verlet list, deterministic for any rayon thread count.

use rayon::prelude::*;

use crate::DemError;
use crate::contact::{ContactLaw, StableStep};
use crate::error::check_param;
use crate::forces::{self, Body};
use crate::neighbor::{CellList, PairForce, check_domain};
use crate::particles::{Particles, Quat, Vec3};
use crate::world::World;
use crate::{lanes, segments};

/// Particles per parallel work item (fixed, so results never depend on the thread count).
const CHUNK: usize = 512;

/// Maps `$body` over the fixed chunks of the zipped slices (`slice => chunk length`) and
/// reduces the chunk results with `$op` from `$id`: as a plain loop on one rayon thread or when
/// there is only one chunk (no job injection per call: from a thread outside the pool each
/// injection is a round trip through a sleeping worker, tens of µs, several times per
/// sub-step), otherwise as a rayon parallel iterator. `$op` must be associative and
/// commutative (max, and), so both give the same result.
macro_rules! over_chunks {
    ($body:expr, $id:expr, $op:expr; $first:expr => $n0:expr $(, $rest:expr => $n:expr)* $(,)?) => {
        if rayon::current_num_threads() == 1 || $first.len() <= $n0 {
            $first
                .chunks_mut($n0)
                $(.zip($rest.chunks_mut($n)))*
                .enumerate()
                .map($body)
                .fold($id, $op)
        } else {
            $first
                .par_chunks_mut($n0)
                $(.zip($rest.par_chunks_mut($n)))*
                .enumerate()
                .map($body)
                .reduce(|| $id, $op)
        }
    };
}

/// Largest of two squared displacements, NaN if either is NaN.
#[inline]
fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) }
}

/// A chunk of one per-particle array.
type S<'a> = &'a mut [Vec3];
/// A chunk of the orientations.
type Q<'a> = &'a mut [Quat];
/// A chunk of the packed pair-loop records.
type K<'a> = &'a mut [forces::Kin];
/// One chunk of the contact-free step: (chunk index, x, v, ω, q).
type FreeChunk<'a> = (usize, (((S<'a>, S<'a>), S<'a>), Q<'a>));
/// One chunk of the kick–drift pass: (chunk index, x, v, ω, q, kin) nested as `zip` nests
/// them.
type KdChunk<'a> = (usize, ((((S<'a>, S<'a>), S<'a>), Q<'a>), K<'a>));
/// A chunk of the per-particle pair-force accumulators.
type A<'a> = &'a mut [[f64; 6]];
/// One chunk of the gather pass: (chunk index, force, torque, wall history, v, ω, x, q, kin,
/// accumulator)
/// nested as `zip` nests them.
#[rustfmt::skip]
type GatherChunk<'a> = (
    usize,
    ((((((((S<'a>, S<'a>), S<'a>), S<'a>), S<'a>), S<'a>), Q<'a>), K<'a>), A<'a>),
);

/// Solver parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemParams {
    /// Verlet skin, m; `None` = 0.1 × the smallest particle diameter. Default `None`.
    pub skin_m: Option<f64>,
    /// Sub-step safety factor C: Δt_dem = min(t_c, t_t)/C. Default 30.
    pub courant: f64,
    /// Second-order dashpot quadrature: dashpots see the predicted full-step velocity
    /// v(n+½) + ½Δt a(n) instead of the half-step velocity v(n+½) that LIGGGHTS `nve/sphere`
    /// uses, and the jump of a linear dashpot at δ = 0 is weighted by the fraction of the step
    /// spent in contact. Both remove O(Δt) errors of the restitution; the continuous model is
    /// unchanged. `false` reproduces LIGGGHTS' first-order treatment. Default true.
    pub second_order_damping: bool,
    /// Apply the Coulomb limit to the tangential spring only and add the tangential dashpot
    /// while sticking (LIGGGHTS `tangential history`), instead of limiting spring + dashpot
    /// together (Cundall–Strack as in LAMMPS `gran/hooke/history`, the default `false`). The
    /// LIGGGHTS form lets the dashpot alone exceed μ|F_n| in the first step of a sliding
    /// contact. Default false.
    pub coulomb_spring_only: bool,
    /// Resolve particle–particle and particle–wall contacts. `false`: no neighbour search and
    /// no contact forces at all (particles move under gravity and the external load only, and
    /// pass through each other and the walls); the stable sub-step is then unbounded, so one
    /// sub-step covers a whole `advance`. Default true.
    pub contacts: bool,
    /// Integrate rotation. `false`: torques are ignored and each angular velocity keeps its
    /// initial value (normally zero). Default true.
    pub rotation: bool,
}

impl Default for DemParams {
    fn default() -> Self {
        Self {
            skin_m: None,
            courant: 30.0,
            second_order_damping: true,
            coulomb_spring_only: false,
            contacts: true,
            rotation: true,
        }
    }
}

/// What one `advance` call did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AdvanceReport {
    /// Sub-steps taken.
    pub sub_steps: usize,
    /// Sub-step size, s.
    pub dt_sub_s: f64,
    /// Neighbour-list rebuilds during the call.
    pub rebuilds: u64,
    /// Particle–particle contacts (overlap > 0) at the end.
    pub contacts: usize,
    /// Largest overlap over the sum of radii... divided by the smaller radius, at the end.
    pub max_overlap_ratio: f64,
}

/// The DEM solver: world, laws, parameters and scratch. The state is in [`Particles`].
#[derive(Debug, Clone)]
pub struct Dem {
    world: World,
    law: ContactLaw,
    wall_law: ContactLaw,
    params: DemParams,
    cells: CellList,
}

impl Dem {
    /// A solver for `world` with particle–particle law `law` (walls use `world.wall_law` or
    /// `law`).
    pub fn new(world: World, law: ContactLaw, params: DemParams) -> Result<Self, DemError> {
        law.validate("law")?;
        let wall_law = world.wall_law.unwrap_or(law);
        wall_law.validate("world.wall_law")?;
        check_param(
            params.courant >= 1.0 && params.courant.is_finite(),
            "params.courant",
            params.courant,
            ">= 1",
            "the sub-step must resolve the contact time",
        )?;
        if let Some(s) = params.skin_m {
            check_param(
                s > 0.0 && s.is_finite(),
                "params.skin_m",
                s,
                "> 0",
                "a Verlet list needs a positive skin",
            )?;
        }
        Ok(Self { world, law, wall_law, params, cells: CellList::default() })
    }

    /// The domain.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The particle–particle law.
    pub fn law(&self) -> &ContactLaw {
        &self.law
    }

    /// The stable sub-step of the stiffest law for this particle set (lightest particle).
    pub fn stable_step(&self, p: &Particles) -> StableStep {
        if !self.params.contacts {
            let inf = f64::INFINITY;
            return StableStep { contact_time_s: inf, tangential_time_s: inf, dt_s: inf };
        }
        let mut m_min = f64::INFINITY;
        let mut r_min = f64::INFINITY;
        let mut i_min = f64::INFINITY;
        for k in 0..p.len() {
            m_min = m_min.min(p.mass_kg[k]);
            r_min = r_min.min(p.radius_m[k]);
            i_min = i_min.min(p.inertia_kg_m2[k].min());
        }
        let a = self.law.stable_step(m_min, r_min, i_min, self.params.courant);
        // A wall contact has m* = m (twice the pair value): its contact time is longer, but
        // its law may be stiffer.
        let b =
            self.wall_law.stable_step(2.0 * m_min, 2.0 * r_min, 2.0 * i_min, self.params.courant);
        if b.dt_s < a.dt_s { b } else { a }
    }

    /// Sub-steps needed to cover `dt_total_s` at the stable sub-step: ceil(Δt / Δt_dem).
    pub fn sub_steps_for(&self, p: &Particles, dt_total_s: f64) -> usize {
        let dt = self.stable_step(p).dt_s;
        ((dt_total_s / dt).ceil() as usize).max(1)
    }

    fn skin(&self, p: &Particles) -> f64 {
        self.params
            .skin_m
            .unwrap_or_else(|| 0.2 * p.radius_m.iter().copied().fold(f64::INFINITY, f64::min))
    }

    /// Advances by `dt_total_s` in `n_sub` equal sub-steps with the external force and torque
    /// per particle held fixed (empty slices = none). Gravity is whatever `world.gravity` says.
    pub fn advance(
        &mut self,
        p: &mut Particles,
        ext_force_n: &[Vec3],
        ext_torque_n_m: &[Vec3],
        dt_total_s: f64,
        n_sub: usize,
    ) -> Result<AdvanceReport, DemError> {
        let n = p.len();
        for (what, s) in
            [("ext_force_n", ext_force_n.len()), ("ext_torque_n_m", ext_torque_n_m.len())]
        {
            if s != 0 && s != n {
                return Err(DemError::LengthMismatch { what, got: s, expected: n });
            }
        }
        check_param(
            dt_total_s > 0.0 && dt_total_s.is_finite(),
            "dt_total_s",
            dt_total_s,
            "> 0",
            "time must advance",
        )?;
        check_param(n_sub >= 1, "n_sub", n_sub as f64, ">= 1", "at least one sub-step")?;
        let dt = dt_total_s / n_sub as f64;
        let rebuilds0 = p.contacts.rebuilds;
        if n == 0 {
            return Ok(AdvanceReport { sub_steps: n_sub, dt_sub_s: dt, ..Default::default() });
        }
        if !self.params.contacts {
            for s in 0..n_sub {
                self.free_step(p, ext_force_n, ext_torque_n_m, dt, s)?;
            }
            return Ok(AdvanceReport { sub_steps: n_sub, dt_sub_s: dt, ..Default::default() });
        }
        let skin = self.skin(p);
        if !p.contacts.built || p.contacts.n != n || p.contacts.skin_m != skin {
            self.cells.rebuild(p, &self.world, skin)?;
            p.contacts.forces_valid = false;
        }
        if !p.contacts.forces_valid {
            fill_kin(p);
            let summed = self.contact_forces(p, 0.0, true);
            self.gather(p, &[], &[], 0.0, 0.0, summed, None);
            p.contacts.forces_valid = true;
        }
        fill_kick(p, 0.5 * dt);
        let mut moved2 = self.kick_drift(p, ext_force_n, ext_torque_n_m, dt);
        for s in 0..n_sub {
            let last = s + 1 == n_sub;
            moved2 = self.sub_step(p, ext_force_n, ext_torque_n_m, dt, skin, s, last, moved2)?;
        }
        let (contacts, max_overlap_ratio) = contact_stats(p);
        Ok(AdvanceReport {
            sub_steps: n_sub,
            dt_sub_s: dt,
            rebuilds: p.contacts.rebuilds - rebuilds0,
            contacts,
            max_overlap_ratio,
        })
    }

    /// One velocity-Verlet sub-step: (rebuild), contact forces, gather–kick, and unless it is
    /// the `last` of the call the next sub-step's kick–drift in the same pass. `moved2` is
    /// the largest squared displacement since the last rebuild after this step's drift (NaN
    /// if the state is non-finite); returns the next step's.
    fn sub_step(
        &mut self,
        p: &mut Particles,
        ext_f: &[Vec3],
        ext_t: &[Vec3],
        dt: f64,
        skin: f64,
        s: usize,
        last: bool,
        moved2: f64,
    ) -> Result<f64, DemError> {
        if !moved2.is_finite() {
            return Err(first_non_finite(p, s));
        }
        if moved2 > 0.25 * skin * skin {
            self.cells.rebuild(p, &self.world, skin)?;
        }
        let next = if last { None } else { Some(dt) };
        if let Some(law) = self.fused_law(p) {
            return Ok(self.fused_step(p, &law, (ext_f, ext_t), dt, last, next));
        }
        let summed = self.contact_forces(p, dt, last);
        Ok(self.gather(p, ext_f, ext_t, dt, 0.5 * dt, summed, next))
    }

    /// A velocity-Verlet sub-step without contacts: the load is constant over the step, so
    /// half kick, drift, half kick is one full kick and an exact drift.
    fn free_step(
        &self,
        p: &mut Particles,
        ext_f: &[Vec3],
        ext_t: &[Vec3],
        dt: f64,
        s: usize,
    ) -> Result<(), DemError> {
        let g = self.world.gravity.vector();
        let ext = self.world.extent_m();
        let world = &self.world;
        let rotation = self.params.rotation;
        let (mass, inertia, shape) = (&p.mass_kg, &p.inertia_kg_m2, &p.shape);
        let ok = over_chunks!(
            |(c, (((xs, vs), ws), qs)): FreeChunk| {
                let mut ok = true;
                for k in 0..xs.len() {
                    let i = c * CHUNK + k;
                    let f = if ext_f.is_empty() { Vec3::zeros() } else { ext_f[i] };
                    let a = f * (1.0 / mass[i]) + g;
                    xs[k] += (vs[k] + a * (0.5 * dt)) * dt;
                    vs[k] += a * dt;
                    if rotation {
                        let t = if ext_t.is_empty() { Vec3::zeros() } else { ext_t[i] };
                        let ball = shape[i].is_ball();
                        let (h, h_i) = (0.5 * dt, 0.5 * dt / inertia[i].x);
                        ws[k] = kick_omega(&ws[k], &t, &inertia[i], &qs[k], ball, h, h_i);
                        qs[k] = rotate(&qs[k], &ws[k], dt);
                        ws[k] = kick_omega(&ws[k], &t, &inertia[i], &qs[k], ball, h, h_i);
                    } else {
                        qs[k] = rotate(&qs[k], &ws[k], dt);
                    }
                    world.wrap(&mut xs[k], &ext);
                    ok &=
                        xs[k].iter().chain(vs[k].iter()).chain(ws[k].iter()).all(|v| v.is_finite());
                }
                ok
            },
            true,
            |a, b| a && b;
            p.position_m => CHUNK,
            p.velocity_m_s => CHUNK,
            p.omega_rad_s => CHUNK,
            p.orientation => CHUNK,
        );
        if ok { Ok(()) } else { Err(first_non_finite(p, s)) }
    }

    /// Half kick with the current forces, then drift; returns the largest squared displacement
    /// since the last rebuild (NaN if any state is non-finite).
    fn kick_drift(&self, p: &mut Particles, ext_f: &[Vec3], ext_t: &[Vec3], dt: f64) -> f64 {
        let g = self.world.gravity.vector();
        let ext = self.world.extent_m();
        let world = &self.world;
        let h = 0.5 * dt;
        let predict = self.params.second_order_damping;
        let rotation = self.params.rotation;
        let cs = &mut p.contacts;
        let (fc, tc, refp, kick) = (&cs.force, &cs.torque, &cs.ref_pos, &cs.kick);
        let (inertia, shape, rad) = (&p.inertia_kg_m2, &p.shape, &p.radius_m);
        over_chunks!(
            |(c, ((((xs, vs), ws), qs), kins)): KdChunk| {
                let mut worst = 0.0f64;
                for k in 0..xs.len() {
                    let i = c * CHUNK + k;
                    let mut f = fc[i];
                    let mut t = tc[i];
                    if !ext_f.is_empty() {
                        f += ext_f[i];
                    }
                    if !ext_t.is_empty() {
                        t += ext_t[i];
                    }
                    let [inv_m, h_i] = kick[i];
                    let dv = (f * inv_m + g) * h;
                    let d2 = open_and_drift(
                        (world, &ext),
                        (&mut xs[k], &mut vs[k], &mut ws[k], &mut qs[k], &mut kins[k]),
                        (dv, &t, &inertia[i], h_i, shape[i].is_ball(), rad[i], &refp[i]),
                        (h, dt, rotation, predict),
                    );
                    worst = worst.max(d2);
                    if d2.is_nan() {
                        worst = f64::NAN;
                        break;
                    }
                }
                worst
            },
            0.0,
            max_nan;
            p.position_m => CHUNK,
            p.velocity_m_s => CHUNK,
            p.omega_rad_s => CHUNK,
            p.orientation => CHUNK,
            cs.kin => CHUNK,
        )
    }

    /// Pair forces over the Verlet list. On one rayon thread, and for balls under the linear
    /// law on any number (`segments.rs`), the forces are summed into the per-particle
    /// accumulator straight away, in pair order (returns `true`); otherwise they go to the
    /// pair buffer, one work item per fixed chunk of pairs, for [`Dem::gather`] to sum per
    /// particle in the same order (returns `false`). The orders are the same, so the sums are
    /// bitwise identical for any thread count. The pair buffer is also filled when
    /// `store_pairs` (the last sub-step of an `advance`, for [`contact_stats`]).
    fn contact_forces(&self, p: &mut Particles, dt_hist: f64, store_pairs: bool) -> bool {
        let ext = self.world.extent_m();
        let world = &self.world;
        let law = &self.law;
        let band = forces::Numerics {
            dt_band: if self.params.second_order_damping { dt_hist } else { 0.0 },
            spring_only: self.params.coulomb_spring_only,
        };
        let balls = p.contacts.all_balls;
        let cs = &mut p.contacts;
        let (pos, ori, rad, mass, shape, shapes) =
            (&p.position_m, &p.orientation, &p.radius_m, &p.mass_kg, &p.shape, &p.shapes);
        let linear = if balls { forces::Linear::of(law) } else { None };
        let mut half = [f64::INFINITY; 3];
        for a in 0..3 {
            if world.periodic[a] {
                half[a] = 0.5 * ext[a];
            }
        }
        let len = [ext.x, ext.y, ext.z];
        let kin = &cs.kin;
        // Dashpot velocity and spin of particle i (as written by the drift).
        let vel = |i: usize| Vec3::new(kin[i].v[0], kin[i].v[1], kin[i].v[2]);
        let om = |i: usize| Vec3::new(kin[i].w[0], kin[i].w[1], kin[i].w[2]);
        let pair = |a: usize, b: usize, xi: &mut Vec3| -> PairForce {
            if let Some(l) = &linear {
                return forces::ball_pair_kin(l, &kin[a], &kin[b], &half, &len, xi, dt_hist, band);
            }
            let d = world.min_image(pos[b] - pos[a], &ext);
            if balls {
                return forces::ball_pair(
                    law,
                    d,
                    &vel(a),
                    &vel(b),
                    &om(a),
                    &om(b),
                    rad[a],
                    rad[b],
                    mass[a],
                    mass[b],
                    xi,
                    dt_hist,
                    band,
                );
            }
            let body = |i: usize| Body {
                x: pos[i],
                v: vel(i),
                w: om(i),
                q: ori[i],
                r: rad[i],
                m: mass[i],
                shape: if shape[i].is_ball() {
                    None
                } else {
                    shapes.get(shape[i]).map(|s| &*s.geometry)
                },
            };
            let (ba, bb) = (body(a), body(b));
            if ba.shape.is_none() && bb.shape.is_none() {
                forces::ball_ball(law, d, &ba, &bb, xi, dt_hist, band)
            } else {
                forces::convex_pair(law, d, &ba, &bb, xi, dt_hist, band)
            }
        };
        // Summed straight away: one thread or one chunk of pairs (the plain loop, see
        // `over_chunks`), or balls under the linear law on any number (`segments.rs`).
        let threads = rayon::current_num_threads();
        let one_loop = threads == 1 || cs.pairs.len() <= CHUNK;
        if one_loop || linear.is_some() {
            if !cs.acc_zero {
                cs.acc.fill([0.0; 6]);
            }
            let store = if store_pairs { Some(&mut cs.pair_out[..]) } else { None };
            let (pairs, acc, xi) = (&cs.pairs, &mut cs.acc[..], &mut cs.xi[..]);
            match (&linear, one_loop) {
                (Some(l), true) => {
                    let kn = lanes::Kernel { law: l, kin, half, len, dt_hist, num: band };
                    let mut sink = lanes::Sink { acc: Some(acc), store, base: 0, end: u32::MAX };
                    lanes::linear_pairs(&kn, pairs, xi, &mut sink);
                }
                (Some(l), false) => {
                    let inp = segments::Inputs {
                        kernel: lanes::Kernel { law: l, kin, half, len, dt_hist, num: band },
                        pairs,
                        first_off: &cs.first_off,
                    };
                    let how = (threads, (), &segments::NoClose);
                    segments::sum_pairs_then(inp, xi, acc, store, &mut cs.segments, how);
                }
                (None, _) => {
                    let mut sink = lanes::Sink { acc: Some(acc), store, base: 0, end: u32::MAX };
                    for (k, (&pr, x)) in pairs.iter().zip(xi.iter_mut()).enumerate() {
                        sink.put_touching(pr, k, &pair(pr[0] as usize, pr[1] as usize, x));
                    }
                }
            }
            cs.acc_zero = false;
            return true;
        }
        cs.pairs
            .par_chunks(CHUNK)
            .zip(cs.xi.par_chunks_mut(CHUNK))
            .zip(cs.pair_out.par_chunks_mut(CHUNK))
            .for_each(|((prs, xis), outs)| {
                for k in 0..prs.len() {
                    let [a, b] = prs[k];
                    outs[k] = pair(a as usize, b as usize, &mut xis[k]);
                }
            });
        false
    }

    /// What the closing pass reads besides each particle's own state: this solver's world,
    /// laws and options, and `arrays` (see [`Closing`]).
    fn closing<'a>(
        &'a self,
        (ext_f, ext_t): (&'a [Vec3], &'a [Vec3]),
        (dt_hist, h, drift): (f64, f64, Option<f64>),
        arrays: ClosingArrays<'a>,
    ) -> Closing<'a> {
        Closing {
            g: self.world.gravity.vector(),
            ext: self.world.extent_m(),
            world: &self.world,
            wall_law: &self.wall_law,
            rotation: self.params.rotation,
            predict: self.params.second_order_damping,
            band: forces::Numerics {
                dt_band: if self.params.second_order_damping { dt_hist } else { 0.0 },
                spring_only: self.params.coulomb_spring_only,
            },
            dt_hist,
            h,
            drift,
            ext_f,
            ext_t,
            arrays,
        }
    }

    /// Sizes the wall springs for the current particles and walls (before a closing pass).
    fn size_wall_springs(&self, p: &mut Particles) {
        let len = p.position_m.len() * self.world.walls.len().max(1);
        if p.contacts.wall_xi.len() != len {
            p.contacts.wall_xi.resize(len, Vec3::zeros());
        }
    }

    /// Sums the pair forces per particle (fixed order), adds the walls, stores the contact
    /// force and torque, and applies the closing half kick with step `h`. With `drift =
    /// Some(dt)` it then goes on with the next sub-step's opening half kick and drift of the
    /// same particle (one pass over the particles instead of two; per particle the same
    /// operations as [`Dem::kick_drift`]) and returns the largest squared displacement since
    /// the last rebuild (NaN if any state is non-finite); otherwise returns 0.
    #[allow(clippy::too_many_arguments)]
    fn gather(
        &self,
        p: &mut Particles,
        ext_f: &[Vec3],
        ext_t: &[Vec3],
        dt_hist: f64,
        h: f64,
        summed: bool,
        drift: Option<f64>,
    ) -> f64 {
        self.size_wall_springs(p);
        let nws = self.world.walls.len().max(1);
        let cs = &mut p.contacts;
        let arrays = ClosingArrays {
            gathered: (!summed).then_some(Gathered {
                first_off: &cs.first_off,
                second_off: &cs.second_off,
                second_pairs: &cs.second_pairs,
                pair_out: &cs.pair_out,
            }),
            refp: &cs.ref_pos,
            kick: &cs.kick,
            rad: &p.radius_m,
            mass: &p.mass_kg,
            inertia: &p.inertia_kg_m2,
            shape: &p.shape,
            shapes: &p.shapes,
        };
        let ctx = self.closing((ext_f, ext_t), (dt_hist, h, drift), arrays);
        let worst = over_chunks!(
            |(c, ((((((((f, t), wx), v), w), x), q), kin), acc)): GatherChunk| {
                let own = Owned { f, t, wx, v, w, x, q, kin, nws };
                ctx.run(c * CHUNK, acc, own, None)
            },
            0.0,
            max_nan;
            cs.force => CHUNK,
            cs.torque => CHUNK,
            cs.wall_xi => CHUNK * nws,
            p.velocity_m_s => CHUNK,
            p.omega_rad_s => CHUNK,
            p.position_m => CHUNK,
            p.orientation => CHUNK,
            cs.kin => CHUNK,
            cs.acc => CHUNK,
        );
        if summed {
            cs.acc_zero = !worst.is_nan();
        }
        worst
    }

    /// The linear law's constants when a sub-step's force pass and closing pass run fused on
    /// particle segments (`segments::sum_pairs_then`): balls under the linear law, more than
    /// one rayon thread and more than one chunk of pairs.
    fn fused_law(&self, p: &Particles) -> Option<forces::Linear> {
        let many = rayon::current_num_threads() > 1 && p.contacts.pairs.len() > CHUNK;
        if many && p.contacts.all_balls { forces::Linear::of(&self.law) } else { None }
    }

    /// [`Dem::contact_forces`] followed by [`Dem::gather`] in one fork-join: each particle
    /// segment sums its pairs and then closes the step of its own particles, writing their
    /// packed records to the second buffer (the other segments still read the first), which
    /// becomes the current one afterwards. The same operations per particle in the same
    /// order, so bitwise the result of the two passes.
    fn fused_step(
        &self,
        p: &mut Particles,
        law: &forces::Linear,
        (ext_f, ext_t): (&[Vec3], &[Vec3]),
        dt: f64,
        store_pairs: bool,
        drift: Option<f64>,
    ) -> f64 {
        self.size_wall_springs(p);
        let nws = self.world.walls.len().max(1);
        let ext = self.world.extent_m();
        let mut half = [f64::INFINITY; 3];
        for (a, hf) in half.iter_mut().enumerate() {
            if self.world.periodic[a] {
                *hf = 0.5 * ext[a];
            }
        }
        let band = forces::Numerics {
            dt_band: if self.params.second_order_damping { dt } else { 0.0 },
            spring_only: self.params.coulomb_spring_only,
        };
        let n = p.position_m.len();
        let cs = &mut p.contacts;
        if cs.kin_next.len() != n {
            cs.kin_next.resize(n, forces::Kin::default());
        }
        if !cs.acc_zero {
            cs.acc.fill([0.0; 6]);
        }
        let arrays = ClosingArrays {
            gathered: None,
            refp: &cs.ref_pos,
            kick: &cs.kick,
            rad: &p.radius_m,
            mass: &p.mass_kg,
            inertia: &p.inertia_kg_m2,
            shape: &p.shape,
            shapes: &p.shapes,
        };
        let closing = self.closing((ext_f, ext_t), (dt, 0.5 * dt, drift), arrays);
        let kin = &cs.kin;
        let inp = segments::Inputs {
            kernel: lanes::Kernel {
                law,
                kin,
                half,
                len: [ext.x, ext.y, ext.z],
                dt_hist: dt,
                num: band,
            },
            pairs: &cs.pairs,
            first_off: &cs.first_off,
        };
        let own = Owned {
            f: &mut cs.force,
            t: &mut cs.torque,
            wx: &mut cs.wall_xi,
            v: &mut p.velocity_m_s,
            w: &mut p.omega_rad_s,
            x: &mut p.position_m,
            q: &mut p.orientation,
            kin: &mut cs.kin_next,
            nws,
        };
        let store = if store_pairs { Some(&mut cs.pair_out[..]) } else { None };
        let then = Fused { closing, now: kin };
        let threads = rayon::current_num_threads();
        let (xi, acc) = (&mut cs.xi[..], &mut cs.acc[..]);
        let worst =
            segments::sum_pairs_then(inp, xi, acc, store, &mut cs.segments, (threads, own, &then));
        cs.acc_zero = !worst.is_nan();
        // Without a drift the closing pass wrote no records, and `kin` stays current.
        if drift.is_some() {
            std::mem::swap(&mut cs.kin, &mut cs.kin_next);
        }
        worst
    }
}

/// The per-particle arrays the closing pass reads (all particles).
struct ClosingArrays<'a> {
    /// The pair buffer, when the pair forces were not summed per particle.
    gathered: Option<Gathered<'a>>,
    refp: &'a [Vec3],
    kick: &'a [[f64; 2]],
    rad: &'a [f64],
    mass: &'a [f64],
    inertia: &'a [Vec3],
    shape: &'a [crate::shape::ShapeHandle],
    shapes: &'a crate::shape::ShapeTable,
}

/// The pair buffer and its incidence lists (the gathered sums of the chunked force pass).
struct Gathered<'a> {
    first_off: &'a [u32],
    second_off: &'a [u32],
    second_pairs: &'a [u32],
    pair_out: &'a [PairForce],
}

/// The closing pass of a sub-step ([`Dem::gather`]) for a run of particles.
struct Closing<'a> {
    g: Vec3,
    ext: Vec3,
    world: &'a World,
    wall_law: &'a ContactLaw,
    rotation: bool,
    predict: bool,
    band: forces::Numerics,
    dt_hist: f64,
    /// The closing half kick's step (≤ 0: none), s.
    h: f64,
    /// The next sub-step's step, if it opens in the same pass.
    drift: Option<f64>,
    ext_f: &'a [Vec3],
    ext_t: &'a [Vec3],
    arrays: ClosingArrays<'a>,
}

/// The per-particle arrays the closing pass writes, for a run of particles.
struct Owned<'a> {
    f: &'a mut [Vec3],
    t: &'a mut [Vec3],
    /// Wall springs, `nws` per particle.
    wx: &'a mut [Vec3],
    v: &'a mut [Vec3],
    w: &'a mut [Vec3],
    x: &'a mut [Vec3],
    q: &'a mut [Quat],
    /// The packed records the drift writes.
    kin: &'a mut [forces::Kin],
    nws: usize,
}

impl segments::Split for Owned<'_> {
    fn split_at(self, m: usize) -> (Self, Self) {
        let (f0, f1) = self.f.split_at_mut(m);
        let (t0, t1) = self.t.split_at_mut(m);
        let (wx0, wx1) = self.wx.split_at_mut(m * self.nws);
        let (v0, v1) = self.v.split_at_mut(m);
        let (w0, w1) = self.w.split_at_mut(m);
        let (x0, x1) = self.x.split_at_mut(m);
        let (q0, q1) = self.q.split_at_mut(m);
        let (k0, k1) = self.kin.split_at_mut(m);
        let nws = self.nws;
        (
            Owned { f: f0, t: t0, wx: wx0, v: v0, w: w0, x: x0, q: q0, kin: k0, nws },
            Owned { f: f1, t: t1, wx: wx1, v: v1, w: w1, x: x1, q: q1, kin: k1, nws },
        )
    }
}

/// The closing pass of the fused step: reads the current packed records `now` (all
/// particles), writes the segment's next ones.
struct Fused<'a> {
    closing: Closing<'a>,
    now: &'a [forces::Kin],
}

impl<'a> segments::Close<Owned<'a>> for Fused<'a> {
    fn close(&self, m0: usize, acc: &mut [[f64; 6]], own: Owned<'a>) -> f64 {
        let now = &self.now[m0..m0 + own.f.len()];
        self.closing.run(m0, acc, own, Some(now))
    }
}

impl Closing<'_> {
    /// Closes the sub-step of particles `m0..m0 + own.f.len()`: their pair sums from `acc`
    /// (read and cleared) or the pair buffer, the walls, the closing half kick and, with a
    /// drift, the next opening kick and drift. The dashpot velocities are read from `now`, or
    /// from `own.kin` before it is overwritten. Returns the largest squared displacement since
    /// the last rebuild (0 without a drift, NaN if any state is non-finite; it stops there).
    #[inline(always)]
    fn run(&self, m0: usize, acc: &mut [[f64; 6]], own: Owned, now: Option<&[forces::Kin]>) -> f64 {
        let Owned { f: fs, t: ts, wx: wxs, v: vs, w: ws, x: xs, q: qs, kin: kins, nws } = own;
        let a = &self.arrays;
        let (world, ext, walls) = (self.world, &self.ext, &self.world.walls);
        let nw = walls.len();
        let (h, dt_hist, band) = (self.h, self.dt_hist, self.band);
        let mut worst = 0.0f64;
        for k in 0..fs.len() {
            let i = m0 + k;
            // Pair order: pairs (j, i) with j < i come before pairs (i, j) in the list.
            let (mut f, mut t) = match &a.gathered {
                None => {
                    // Read and clear for the next one-thread force pass.
                    let s = std::mem::replace(&mut acc[k], [0.0; 6]);
                    (Vec3::new(s[0], s[1], s[2]), Vec3::new(s[3], s[4], s[5]))
                }
                Some(gd) => {
                    let (mut f, mut t) = (Vec3::zeros(), Vec3::zeros());
                    let (s0, s1) = (gd.second_off[i] as usize, gd.second_off[i + 1] as usize);
                    for &q in &gd.second_pairs[s0..s1] {
                        let pf = &gd.pair_out[q as usize];
                        if touches(pf) {
                            f += pf.f;
                            t += pf.tb;
                        }
                    }
                    let (f0, f1) = (gd.first_off[i] as usize, gd.first_off[i + 1] as usize);
                    for pf in &gd.pair_out[f0..f1] {
                        if touches(pf) {
                            f -= pf.f;
                            t += pf.ta;
                        }
                    }
                    (f, t)
                }
            };
            let ball = a.shape[i].is_ball();
            // This step's dashpot velocities (written by the last drift).
            let kn = match now {
                Some(now) => now[k],
                None => kins[k],
            };
            let vpk = Vec3::new(kn.v[0], kn.v[1], kn.v[2]);
            let wpk = Vec3::new(kn.w[0], kn.w[1], kn.w[2]);
            if nw > 0 && ball {
                for (w, wall) in walls.iter().enumerate() {
                    let (fw, tw) = forces::ball_wall(
                        self.wall_law,
                        &wall.point_m,
                        &wall.normal,
                        &xs[k],
                        &vpk,
                        &wpk,
                        a.rad[i],
                        a.mass[i],
                        &mut wxs[k * nws + w],
                        dt_hist,
                        band,
                    );
                    f += fw;
                    t += tw;
                }
            } else if nw > 0 {
                let conv = if ball { None } else { a.shapes.get(a.shape[i]) };
                let body = Body {
                    x: xs[k],
                    v: vpk,
                    w: wpk,
                    q: qs[k],
                    r: a.rad[i],
                    m: a.mass[i],
                    shape: None,
                };
                for (w, wall) in walls.iter().enumerate() {
                    let (fw, tw) = forces::wall(
                        self.wall_law,
                        &wall.point_m,
                        &wall.normal,
                        &body,
                        conv.map(|s| &s.vertices_m[..]),
                        &mut wxs[k * nws + w],
                        dt_hist,
                        band,
                    );
                    f += fw;
                    t += tw;
                }
            }
            if self.drift.is_none() {
                // The contact load as the next advance starts from it (only the last
                // sub-step's is ever read).
                fs[k] = f;
                ts[k] = t;
            }
            if h <= 0.0 {
                continue;
            }
            let mut ft = f;
            let mut tt = t;
            if !self.ext_f.is_empty() {
                ft += self.ext_f[i];
            }
            if !self.ext_t.is_empty() {
                tt += self.ext_t[i];
            }
            let [inv_m, h_i] = a.kick[i];
            let dv = (ft * inv_m + self.g) * h;
            vs[k] += dv;
            if self.rotation {
                ws[k] = kick_omega(&ws[k], &tt, &a.inertia[i], &qs[k], ball, h, h_i);
            }
            let Some(dt) = self.drift else { continue };
            // The next sub-step's opening half kick (the same load) and drift.
            let d2 = open_and_drift(
                (world, ext),
                (&mut xs[k], &mut vs[k], &mut ws[k], &mut qs[k], &mut kins[k]),
                (dv, &tt, &a.inertia[i], h_i, ball, a.rad[i], &a.refp[i]),
                (h, dt, self.rotation, self.predict),
            );
            worst = worst.max(d2);
            if d2.is_nan() {
                worst = f64::NAN;
                break;
            }
        }
        worst
    }
}

/// Whether a pair force takes part in the sums: a zero force (no contact) is skipped by both
/// the one-thread and the gathered sums (its torques are zero too), so they stay identical.
#[inline(always)]
pub(crate) fn touches(pf: &PairForce) -> bool {
    pf.f.x != 0.0 || pf.f.y != 0.0 || pf.f.z != 0.0
}

/// Whether `d2` and every component of `v` and `w` are finite, without branches: x·0 is ±0
/// for finite x and NaN for ±∞ or NaN, so the sum is zero exactly when all are finite.
#[inline(always)]
fn all_finite(d2: f64, v: &Vec3, w: &Vec3) -> bool {
    let z = d2 * 0.0 + v.x * 0.0 + v.y * 0.0 + v.z * 0.0 + w.x * 0.0 + w.y * 0.0 + w.z * 0.0;
    z == 0.0
}

/// One particle's opening half kick of a sub-step (Δv = `dv`, torque `t` over `h`) and its
/// drift by `dt`; writes the packed record the next force pass reads (the dashpot velocities
/// predicted half a step ahead with second-order damping). Returns the squared displacement
/// since the last rebuild, NaN if any state is not finite.
#[inline(always)]
fn open_and_drift(
    (world, ext): (&World, &Vec3),
    (x, v, w, q, kin): (&mut Vec3, &mut Vec3, &mut Vec3, &mut Quat, &mut forces::Kin),
    (dv, t, inertia, h_i, ball, r, refp): (Vec3, &Vec3, &Vec3, f64, bool, f64, &Vec3),
    (h, dt, rotation, predict): (f64, f64, bool, bool),
) -> f64 {
    *v += dv;
    let w_new = if rotation { kick_omega(w, t, inertia, q, ball, h, h_i) } else { *w };
    let dw = w_new - *w;
    *w = w_new;
    let (vp, wp) = if predict { (*v + dv, w_new + dw) } else { (*v, w_new) };
    *x += *v * dt;
    *q = rotate(q, w, dt);
    world.wrap(x, ext);
    *kin = kin_of(x, r, &vp, &wp);
    let d2 = world.min_image(*x - *refp, ext).norm_squared();
    if all_finite(d2, v, w) { d2 } else { f64::NAN }
}

/// The packed pair-loop record of one particle.
#[inline(always)]
fn kin_of(x: &Vec3, r: f64, v: &Vec3, w: &Vec3) -> forces::Kin {
    forces::Kin { x: [x.x, x.y, x.z], r, v: [v.x, v.y, v.z], w: [w.x, w.y, w.z] }
}

/// Fills the per-particle kick factors of this advance: 1/m and, for balls, h/I with the half
/// step `h` (the same values the kicks would divide out each sub-step, so the same bits;
/// divisions stay out of the sub-step loop).
fn fill_kick(p: &mut Particles, h: f64) {
    let kick = &mut p.contacts.kick;
    kick.clear();
    kick.extend(p.mass_kg.iter().zip(&p.inertia_kg_m2).map(|(m, i)| [1.0 / m, h / i.x]));
}

/// Fills the packed pair-loop records from the current state before a first force pass (the
/// dashpots then see the current velocities).
fn fill_kin(p: &mut Particles) {
    let cs = &mut p.contacts;
    cs.kin.clear();
    for i in 0..p.position_m.len() {
        cs.kin.push(kin_of(&p.position_m[i], p.radius_m[i], &p.velocity_m_s[i], &p.omega_rad_s[i]));
    }
}

/// Angular half kick over `h`: isotropic for balls (`h_i` = h / I), else Euler's equations in
/// the body frame.
#[inline(always)]
fn kick_omega(w: &Vec3, t: &Vec3, inertia: &Vec3, q: &Quat, ball: bool, h: f64, h_i: f64) -> Vec3 {
    if ball {
        w + t * h_i
    } else {
        let wb = q.inverse_transform_vector(w);
        let tb = q.inverse_transform_vector(t);
        let lw = inertia.component_mul(&wb);
        let dwb = (tb - wb.cross(&lw)).component_div(inertia);
        w + q.transform_vector(&dwb) * h
    }
}

/// Orientation update q ← normalise(q + dt/2 (0, ω) q).
///
/// |r|² = |q|² (1 + (|ω| dt/2)²) is within 1e-6 of 1 for any sub-step a contact allows, and
/// then one Newton step for 1/|r| from 1, s = 1 − e/2 with e = |r|² − 1, replaces the square
/// root and the division: its relative error is 3e²/8 (below 4e-13), it only scales r (the
/// rotation is the same), and the next step corrects the norm, so it does not drift (it stays
/// within 3e²/4 of 1). Larger steps take the exact 1/|r|.
#[inline(always)]
fn rotate(q: &Quat, w: &Vec3, dt: f64) -> Quat {
    let wq = nalgebra::Quaternion::new(0.0, w.x, w.y, w.z);
    let qq = q.quaternion();
    let r = qq + wq * qq * (0.5 * dt);
    let e = r.norm_squared() - 1.0;
    let s = if e.abs() < 1e-6 { 1.0 - 0.5 * e } else { 1.0 / r.norm() };
    Quat::new_unchecked(r * s)
}

fn first_non_finite(p: &Particles, s: usize) -> DemError {
    for i in 0..p.len() {
        for (field, v) in [
            ("position", p.position_m[i]),
            ("velocity", p.velocity_m_s[i]),
            ("angular velocity", p.omega_rad_s[i]),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                return DemError::NonFinite { id: p.id[i], field, sub_step: s };
            }
        }
    }
    DemError::NonFinite { id: u64::MAX, field: "displacement", sub_step: s }
}

/// Number of particle–particle contacts with positive overlap (from the last force pass) and
/// the largest overlap divided by the smaller radius.
pub fn contact_stats(p: &Particles) -> (usize, f64) {
    let cs = &p.contacts;
    let mut n = 0;
    let mut worst = 0.0f64;
    for (k, pf) in cs.pair_out.iter().enumerate() {
        if pf.f != Vec3::zeros() || pf.ta != Vec3::zeros() {
            n += 1;
            let [a, b] = cs.pairs[k];
            let (a, b) = (a as usize, b as usize);
            // Overlap from the bounding radii (exact for balls).
            let d = (p.position_m[b] - p.position_m[a]).norm();
            let ov = p.radius_m[a] + p.radius_m[b] - d;
            if ov > 0.0 && ov < p.radius_m[a] + p.radius_m[b] {
                worst = worst.max(ov / p.radius_m[a].min(p.radius_m[b]));
            }
        }
    }
    (n, worst)
}

/// Checks that no two balls overlap (for insertion and loading); names the first pair found.
pub fn check_no_overlap(p: &Particles, world: &World, context: &str) -> Result<(), DemError> {
    check_domain(p, world)?;
    let mut tmp = p.clone();
    let mut cells = CellList::default();
    let skin = 1e-12;
    cells.rebuild(&mut tmp, world, skin)?;
    let ext = world.extent_m();
    for &[a, b] in &tmp.contacts.pairs {
        let (a, b) = (a as usize, b as usize);
        let d = world.min_image(tmp.position_m[b] - tmp.position_m[a], &ext).norm();
        let ov = tmp.radius_m[a] + tmp.radius_m[b] - d;
        if ov > 0.0 {
            return Err(DemError::Overlap {
                id_a: tmp.id[a],
                id_b: tmp.id[b],
                overlap_m: ov,
                context: context.to_string(),
            });
        }
    }
    Ok(())
}

impl Dem {
    /// Elastic energy stored in the contacts, J: ½k_nδ² per overlapping pair and wall plus
    /// ½k_t|ξ|² of the tangential springs (Hooke laws; Hertz normal springs store
    /// (2/5)k_n(δ)δ²). Balls only (convex pairs are skipped). A deterministic serial sum.
    pub fn elastic_energy_j(&self, p: &Particles) -> f64 {
        let ext = self.world.extent_m();
        let cs = &p.contacts;
        let mut e = 0.0;
        let spring = |law: &ContactLaw, delta: f64, r_eff: f64, xi: &Vec3| -> f64 {
            let c = law.coeffs(delta, 1.0, r_eff);
            let en = match law.normal {
                crate::contact::NormalModel::Hooke { .. } => 0.5 * c.k_n * delta * delta,
                crate::contact::NormalModel::Hertz { .. } => 0.4 * c.k_n * delta * delta,
            };
            en + 0.5 * c.k_t * xi.norm_squared()
        };
        for (k, &[a, b]) in cs.pairs.iter().enumerate() {
            let (a, b) = (a as usize, b as usize);
            if !(p.shape[a].is_ball() && p.shape[b].is_ball()) {
                continue;
            }
            let d = self.world.min_image(p.position_m[b] - p.position_m[a], &ext).norm();
            let delta = p.radius_m[a] + p.radius_m[b] - d;
            if delta > 0.0 {
                let r_eff = p.radius_m[a] * p.radius_m[b] / (p.radius_m[a] + p.radius_m[b]);
                e += spring(&self.law, delta, r_eff, &cs.xi[k]);
            }
        }
        let nw = self.world.walls.len();
        for i in 0..p.len() {
            if !p.shape[i].is_ball() {
                continue;
            }
            for (w, wall) in self.world.walls.iter().enumerate() {
                let delta = p.radius_m[i] - (p.position_m[i] - wall.point_m).dot(&wall.normal);
                if delta > 0.0 {
                    let xi = cs.wall_xi.get(i * nw.max(1) + w).copied().unwrap_or_else(Vec3::zeros);
                    e += spring(&self.wall_law, delta, p.radius_m[i], &xi);
                }
            }
        }
        e
    }
}

impl Dem {
    /// Deepest penetration over all particle pairs (parry3d contact query for convex shapes)
    /// and walls (deepest vertex), m. Uses the current neighbour list.
    pub fn max_penetration_m(&self, p: &Particles) -> f64 {
        let ext = self.world.extent_m();
        let mut worst = 0.0f64;
        for &[a, b] in &p.contacts.pairs {
            let (a, b) = (a as usize, b as usize);
            let d = self.world.min_image(p.position_m[b] - p.position_m[a], &ext);
            if p.shape[a].is_ball() && p.shape[b].is_ball() {
                worst = worst.max(p.radius_m[a] + p.radius_m[b] - d.norm());
                continue;
            }
            let ball_a = parry3d_f64::shape::Ball::new(p.radius_m[a]);
            let ball_b = parry3d_f64::shape::Ball::new(p.radius_m[b]);
            let ga: &dyn parry3d_f64::shape::Shape = match p.shapes.get(p.shape[a]) {
                Some(s) if !p.shape[a].is_ball() => &*s.geometry,
                _ => &ball_a,
            };
            let gb: &dyn parry3d_f64::shape::Shape = match p.shapes.get(p.shape[b]) {
                Some(s) if !p.shape[b].is_ball() => &*s.geometry,
                _ => &ball_b,
            };
            let pa = crate::convert::pose(&Vec3::zeros(), &p.orientation[a]);
            let pb = crate::convert::pose(&d, &p.orientation[b]);
            if let Ok(Some(c)) = parry3d_f64::query::contact(&pa, ga, &pb, gb, 0.0) {
                worst = worst.max(-c.dist);
            }
        }
        for i in 0..p.len() {
            for wall in &self.world.walls {
                let s = (p.position_m[i] - wall.point_m).dot(&wall.normal);
                let depth = match p.shapes.get(p.shape[i]) {
                    Some(sh) if !p.shape[i].is_ball() => -sh
                        .vertices_m
                        .iter()
                        .map(|v| s + (p.orientation[i] * v).dot(&wall.normal))
                        .fold(f64::INFINITY, f64::min),
                    _ => p.radius_m[i] - s,
                };
                worst = worst.max(depth);
            }
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Newton normalisation of `rotate` keeps |q| within 1e-12 of 1 over a million steps
    /// and ends within 1e-9 of the exactly normalised update (measured: 2.4e-14 and 9.1e-14,
    /// round-off), for a spin and a step (|ω| dt/2 = 5e-4) as large as a contact-limited
    /// sub-step allows.
    #[test]
    fn rotate_keeps_the_quaternion_unit_and_tracks_the_exact_update() {
        let w = Vec3::new(30.0, -20.0, 50.0);
        let dt = 1e-3 / w.norm();
        let (mut q, mut exact) = (Quat::identity(), Quat::identity());
        let mut worst = 0.0f64;
        for _ in 0..1_000_000 {
            q = rotate(&q, &w, dt);
            let wq = nalgebra::Quaternion::new(0.0, w.x, w.y, w.z);
            let r = exact.quaternion() + wq * exact.quaternion() * (0.5 * dt);
            exact = Quat::new_unchecked(r * (1.0 / r.norm()));
            worst = worst.max((q.quaternion().norm() - 1.0).abs());
        }
        assert!(worst < 1e-12, "|q| strays from 1 by {worst:e}");
        let d = (q.quaternion() - exact.quaternion()).norm();
        assert!(d < 1e-9, "the rotation differs from the exact update by {d:e}");
    }
}

//! The DEM solver: velocity-Verlet sub-steps (LIGGGHTS `nve/sphere` order) with the external
//! load held fixed, contacts from the Verlet list, deterministic for any rayon thread count.

use rayon::prelude::*;

use crate::DemError;
use crate::contact::{ContactLaw, StableStep};
use crate::error::check_param;
use crate::forces::{self, Body};
use crate::neighbor::{CellList, check_domain};
use crate::particles::{Particles, Quat, Vec3};
use crate::world::World;

/// Particles per parallel work item (fixed, so results never depend on the thread count).
const CHUNK: usize = 512;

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
            p.contacts.v_pred.clone_from(&p.velocity_m_s);
            p.contacts.w_pred.clone_from(&p.omega_rad_s);
            self.contact_forces(p, 0.0);
            self.gather(p, &[], &[], 0.0, 0.0);
            p.contacts.forces_valid = true;
        }
        for s in 0..n_sub {
            self.sub_step(p, ext_force_n, ext_torque_n_m, dt, skin, s)?;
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

    /// One velocity-Verlet sub-step: kick–drift, (rebuild), contact forces, gather–kick.
    fn sub_step(
        &mut self,
        p: &mut Particles,
        ext_f: &[Vec3],
        ext_t: &[Vec3],
        dt: f64,
        skin: f64,
        s: usize,
    ) -> Result<(), DemError> {
        let moved2 = self.kick_drift(p, ext_f, ext_t, dt);
        if !moved2.is_finite() {
            return Err(first_non_finite(p, s));
        }
        if moved2 > 0.25 * skin * skin {
            self.cells.rebuild(p, &self.world, skin)?;
        }
        self.contact_forces(p, dt);
        self.gather(p, ext_f, ext_t, dt, 0.5 * dt);
        Ok(())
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
        let ok = p
            .position_m
            .par_chunks_mut(CHUNK)
            .zip(p.velocity_m_s.par_chunks_mut(CHUNK))
            .zip(p.omega_rad_s.par_chunks_mut(CHUNK))
            .zip(p.orientation.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (((xs, vs), ws), qs))| {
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
                        ws[k] = kick_omega(&ws[k], &t, &inertia[i], &qs[k], ball, 0.5 * dt);
                        qs[k] = rotate(&qs[k], &ws[k], dt);
                        ws[k] = kick_omega(&ws[k], &t, &inertia[i], &qs[k], ball, 0.5 * dt);
                    } else {
                        qs[k] = rotate(&qs[k], &ws[k], dt);
                    }
                    world.wrap(&mut xs[k], &ext);
                    ok &=
                        xs[k].iter().chain(vs[k].iter()).chain(ws[k].iter()).all(|v| v.is_finite());
                }
                ok
            })
            .reduce(|| true, |a, b| a && b);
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
        let (fc, tc, refp) = (&cs.force, &cs.torque, &cs.ref_pos);
        let (mass, inertia, shape) = (&p.mass_kg, &p.inertia_kg_m2, &p.shape);
        p.position_m
            .par_chunks_mut(CHUNK)
            .zip(p.velocity_m_s.par_chunks_mut(CHUNK))
            .zip(p.omega_rad_s.par_chunks_mut(CHUNK))
            .zip(p.orientation.par_chunks_mut(CHUNK))
            .zip(cs.v_pred.par_chunks_mut(CHUNK))
            .zip(cs.w_pred.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (((((xs, vs), ws), qs), vps), wps))| {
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
                    let dv = (f * (1.0 / mass[i]) + g) * h;
                    vs[k] += dv;
                    let w_new = if rotation {
                        kick_omega(&ws[k], &t, &inertia[i], &qs[k], shape[i].is_ball(), h)
                    } else {
                        ws[k]
                    };
                    let dw = w_new - ws[k];
                    ws[k] = w_new;
                    if predict {
                        vps[k] = vs[k] + dv;
                        wps[k] = w_new + dw;
                    } else {
                        vps[k] = vs[k];
                        wps[k] = w_new;
                    }
                    xs[k] += vs[k] * dt;
                    qs[k] = rotate(&qs[k], &ws[k], dt);
                    world.wrap(&mut xs[k], &ext);
                    let d2 = world.min_image(xs[k] - refp[i], &ext).norm_squared();
                    let ok = d2.is_finite()
                        && vs[k].iter().all(|v| v.is_finite())
                        && ws[k].iter().all(|v| v.is_finite());
                    worst = if ok { worst.max(d2) } else { f64::NAN };
                    if !ok {
                        break;
                    }
                }
                worst
            })
            .reduce(|| 0.0, |a, b| if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) })
    }

    /// Pair forces over the Verlet list (one work item per fixed chunk of pairs).
    fn contact_forces(&self, p: &mut Particles, dt_hist: f64) {
        let ext = self.world.extent_m();
        let world = &self.world;
        let law = &self.law;
        let band = forces::Numerics {
            dt_band: if self.params.second_order_damping { dt_hist } else { 0.0 },
            spring_only: self.params.coulomb_spring_only,
        };
        let balls = p.contacts.all_balls;
        let cs = &mut p.contacts;
        let (pos, vel, om, ori, rad, mass, shape, shapes) = (
            &p.position_m,
            &cs.v_pred,
            &cs.w_pred,
            &p.orientation,
            &p.radius_m,
            &p.mass_kg,
            &p.shape,
            &p.shapes,
        );
        cs.pairs
            .par_chunks(CHUNK)
            .zip(cs.xi.par_chunks_mut(CHUNK))
            .zip(cs.pair_out.par_chunks_mut(CHUNK))
            .for_each(|((prs, xis), outs)| {
                if balls {
                    for k in 0..prs.len() {
                        let [a, b] = prs[k];
                        let (a, b) = (a as usize, b as usize);
                        let d = world.min_image(pos[b] - pos[a], &ext);
                        outs[k] = forces::ball_pair(
                            law,
                            d,
                            &vel[a],
                            &vel[b],
                            &om[a],
                            &om[b],
                            rad[a],
                            rad[b],
                            mass[a],
                            mass[b],
                            &mut xis[k],
                            dt_hist,
                            band,
                        );
                    }
                    return;
                }
                for k in 0..prs.len() {
                    let [a, b] = prs[k];
                    let (a, b) = (a as usize, b as usize);
                    let d = world.min_image(pos[b] - pos[a], &ext);
                    let body = |i: usize| Body {
                        x: pos[i],
                        v: vel[i],
                        w: om[i],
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
                    outs[k] = if ba.shape.is_none() && bb.shape.is_none() {
                        forces::ball_ball(law, d, &ba, &bb, &mut xis[k], dt_hist, band)
                    } else {
                        forces::convex_pair(law, d, &ba, &bb, &mut xis[k], dt_hist, band)
                    };
                }
            });
    }

    /// Sums the pair forces per particle (fixed order), adds the walls, stores the contact
    /// force and torque, and applies the closing half kick with step `h`.
    fn gather(&self, p: &mut Particles, ext_f: &[Vec3], ext_t: &[Vec3], dt_hist: f64, h: f64) {
        let g = self.world.gravity.vector();
        let walls = &self.world.walls;
        let nw = walls.len();
        let nws = nw.max(1);
        let wall_law = &self.wall_law;
        let rotation = self.params.rotation;
        let band = forces::Numerics {
            dt_band: if self.params.second_order_damping { dt_hist } else { 0.0 },
            spring_only: self.params.coulomb_spring_only,
        };
        let cs = &mut p.contacts;
        if cs.wall_xi.len() != p.position_m.len() * nws {
            cs.wall_xi.resize(p.position_m.len() * nws, Vec3::zeros());
        }
        let (first_off, second_off, second_pairs, pair_out) =
            (&cs.first_off, &cs.second_off, &cs.second_pairs, &cs.pair_out);
        let (vps, wps) = (&cs.v_pred, &cs.w_pred);
        let (pos, ori, rad, mass, inertia, shape, shapes) = (
            &p.position_m,
            &p.orientation,
            &p.radius_m,
            &p.mass_kg,
            &p.inertia_kg_m2,
            &p.shape,
            &p.shapes,
        );
        cs.force
            .par_chunks_mut(CHUNK)
            .zip(cs.torque.par_chunks_mut(CHUNK))
            .zip(cs.wall_xi.par_chunks_mut(CHUNK * nws))
            .zip(p.velocity_m_s.par_chunks_mut(CHUNK))
            .zip(p.omega_rad_s.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, ((((fs, ts), wxs), vs), ws))| {
                for k in 0..fs.len() {
                    let i = c * CHUNK + k;
                    let mut f = Vec3::zeros();
                    let mut t = Vec3::zeros();
                    for pf in &pair_out[first_off[i] as usize..first_off[i + 1] as usize] {
                        f -= pf.f;
                        t += pf.ta;
                    }
                    for &q in &second_pairs[second_off[i] as usize..second_off[i + 1] as usize] {
                        let pf = &pair_out[q as usize];
                        f += pf.f;
                        t += pf.tb;
                    }
                    if nw > 0 && shape[i].is_ball() {
                        for (w, wall) in walls.iter().enumerate() {
                            let (fw, tw) = forces::ball_wall(
                                wall_law,
                                &wall.point_m,
                                &wall.normal,
                                &pos[i],
                                &vps[i],
                                &wps[i],
                                rad[i],
                                mass[i],
                                &mut wxs[k * nws + w],
                                dt_hist,
                                band,
                            );
                            f += fw;
                            t += tw;
                        }
                    } else if nw > 0 {
                        let conv = if shape[i].is_ball() { None } else { shapes.get(shape[i]) };
                        let body = Body {
                            x: pos[i],
                            v: vps[i],
                            w: wps[i],
                            q: ori[i],
                            r: rad[i],
                            m: mass[i],
                            shape: None,
                        };
                        for (w, wall) in walls.iter().enumerate() {
                            let (fw, tw) = forces::wall(
                                wall_law,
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
                    fs[k] = f;
                    ts[k] = t;
                    if h > 0.0 {
                        let mut ft = f;
                        let mut tt = t;
                        if !ext_f.is_empty() {
                            ft += ext_f[i];
                        }
                        if !ext_t.is_empty() {
                            tt += ext_t[i];
                        }
                        vs[k] += (ft * (1.0 / mass[i]) + g) * h;
                        if rotation {
                            ws[k] = kick_omega(
                                &ws[k],
                                &tt,
                                &inertia[i],
                                &ori[i],
                                shape[i].is_ball(),
                                h,
                            );
                        }
                    }
                }
            });
    }
}

/// Angular half kick: isotropic (balls) or Euler's equations in the body frame.
#[inline(always)]
fn kick_omega(w: &Vec3, t: &Vec3, inertia: &Vec3, q: &Quat, ball: bool, h: f64) -> Vec3 {
    if ball {
        w + t * (h / inertia.x)
    } else {
        let wb = q.inverse_transform_vector(w);
        let tb = q.inverse_transform_vector(t);
        let lw = inertia.component_mul(&wb);
        let dwb = (tb - wb.cross(&lw)).component_div(inertia);
        w + q.transform_vector(&dwb) * h
    }
}

/// Orientation update q ← normalise(q + dt/2 (0, ω) q).
#[inline(always)]
fn rotate(q: &Quat, w: &Vec3, dt: f64) -> Quat {
    let wq = nalgebra::Quaternion::new(0.0, w.x, w.y, w.z);
    let qq = q.quaternion();
    Quat::new_normalize(qq + wq * qq * (0.5 * dt))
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

//! Contact force kernels: ball–ball fast path, convex pairs through parry3d, plane walls.

use nalgebra::Vector3;
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Shape};

use crate::contact::ContactLaw;
use crate::convert::{from_glam, pose};
use crate::neighbor::PairForce;
use crate::particles::{Quat, Vec3};

/// Numerical options of the kernels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Numerics {
    /// Step for the onset/release quadrature (0 = off).
    pub dt_band: f64,
    /// LIGGGHTS form of the Coulomb limit (spring only).
    pub spring_only: bool,
}

/// One body's kinematic state as seen by a kernel.
#[derive(Clone, Copy)]
pub(crate) struct Body<'a> {
    pub x: Vec3,
    pub v: Vec3,
    pub w: Vec3,
    pub q: Quat,
    pub r: f64,
    pub m: f64,
    pub shape: Option<&'a dyn Shape>,
}

/// Normal + tangential (Cundall–Strack) force on the second body, given the contact normal
/// `n` (from first to second), overlap `delta`, relative velocity of the second body's contact
/// point w.r.t. the first's `vrel`, the tangential history `xi` (updated), and the time step
/// used to integrate the history. Returns (force on second body, |normal force|).
///
/// `dt_band` > 0 switches on the onset/release quadrature of the linear dashpot: the dashpot
/// force jumps at δ = 0, and the kick applies the force sampled at t_n over [t_n − Δt/2,
/// t_n + Δt/2]; scaling it by the fraction φ = clamp(½ + δ/(|v_n|Δt), 0, 1) of that interval
/// spent in contact (linear δ(t)) makes the impulse error second order instead of first.
#[inline(always)]
fn cundall_strack(
    law: &ContactLaw,
    n: Vec3,
    delta: f64,
    vrel: Vec3,
    m_eff: f64,
    r_eff: f64,
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> (Vec3, f64) {
    let c = law.coeffs(delta, m_eff, r_eff);
    let vn = vrel.dot(&n);
    let (phi, delta_eff) = if num.dt_band > 0.0 && law.is_linear() {
        onset_weights(delta, vn, num.dt_band)
    } else {
        (1.0, delta)
    };
    let fn_mag = c.k_n * delta_eff - c.c_n * vn * phi;
    let vt = vrel - n * vn;
    // Rotate the history into the current tangent plane, keeping its length.
    let x_old2 = xi.norm_squared();
    let mut x = *xi - n * xi.dot(&n);
    if x_old2 > 0.0 {
        let x_new2 = x.norm_squared();
        if x_new2 > 0.0 {
            x *= (x_old2 / x_new2).sqrt();
        }
    }
    x += vt * dt_hist;
    let limit = law.friction * fn_mag.abs();
    if num.spring_only {
        // LIGGGHTS form: only the spring is limited; the dashpot acts while sticking.
        let mut ft = -x * c.k_t;
        let fs2 = ft.norm_squared();
        if fs2 > limit * limit {
            let s = limit / fs2.sqrt();
            ft *= s;
            x *= s;
        } else {
            ft -= vt * c.c_t;
        }
        *xi = x;
        return (n * fn_mag + ft, fn_mag.abs());
    }
    let mut ft = -x * c.k_t - vt * c.c_t;
    let ft2 = ft.norm_squared();
    if ft2 > limit * limit {
        // Sliding: the total tangential force (spring + dashpot) is cut back to the Coulomb
        // limit and the spring set consistently (as LAMMPS gran/hooke/history).
        let s = limit / ft2.sqrt();
        ft *= s;
        x = if c.k_t > 0.0 { -(ft + vt * c.c_t) / c.k_t } else { Vec3::zeros() };
    }
    *xi = x;
    (n * fn_mag + ft, fn_mag.abs())
}

/// Rolling-resistance torque on the first body (the second gets the negative).
#[inline(always)]
fn rolling_torque(law: &ContactLaw, wa: &Vec3, wb: &Vec3, r_eff: f64, fn_abs: f64) -> Vec3 {
    if law.rolling_friction <= 0.0 {
        return Vec3::zeros();
    }
    let wr = wa - wb;
    let m = wr.norm();
    if m > 1e-12 { -wr * (law.rolling_friction * r_eff * fn_abs / m) } else { Vec3::zeros() }
}

/// Step-averaged weights of a linear contact whose overlap moves at rate |v_n| across δ = 0
/// during the kick interval [t_n − Δt/2, t_n + Δt/2] (δ linear in t): the fraction φ of the
/// interval in contact (weights the dashpot, which jumps at δ = 0) and the interval mean of
/// max(δ, 0) (replaces δ in the spring, whose slope jumps at δ = 0). Away from the band
/// |δ| < |v_n|Δt/2 they are (1, δ). Both make the impulse of onset and release exact for linear
/// δ(t), so the restitution and energy errors become second order and third order in Δt.
#[inline(always)]
pub(crate) fn onset_weights(delta: f64, vn: f64, dt: f64) -> (f64, f64) {
    let b = 0.5 * vn.abs() * dt;
    if delta >= b {
        (1.0, delta)
    } else if delta <= -b {
        (0.0, 0.0)
    } else {
        let s = delta + b;
        (s / (2.0 * b), s * s / (4.0 * b))
    }
}

/// Force of a pair just outside contact (gap < |v_n|Δt/2), the other half of the onset/release
/// quadrature (see `onset_weights`). `n` from first to second, `vn` normal relative velocity.
#[inline(always)]
fn release_band(
    law: &ContactLaw,
    n: Vec3,
    gap: f64,
    vn: f64,
    m_eff: f64,
    r_eff: f64,
    dt_band: f64,
) -> Option<Vec3> {
    if dt_band <= 0.0 || !law.is_linear() || gap >= 0.5 * vn.abs() * dt_band {
        return None;
    }
    let c = law.coeffs(0.0, m_eff, r_eff);
    let (phi, delta_eff) = onset_weights(-gap, vn, dt_band);
    Some(n * (c.k_n * delta_eff - c.c_n * vn * phi))
}

/// Ball–ball contact; `d` = x_b − x_a (minimum image).
#[inline(always)]
pub(crate) fn ball_ball(
    law: &ContactLaw,
    d: Vec3,
    a: &Body,
    b: &Body,
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> PairForce {
    let rs = a.r + b.r;
    let r2 = d.norm_squared();
    if r2 >= rs * rs {
        *xi = Vec3::zeros();
        if num.dt_band > 0.0 {
            let dist = r2.sqrt();
            let n = d / dist;
            let vn = (b.v - a.v).dot(&n);
            let m_eff = a.m * b.m / (a.m + b.m);
            if let Some(f) = release_band(law, n, dist - rs, vn, m_eff, a.r * b.r / rs, num.dt_band)
            {
                return PairForce { f, ta: Vec3::zeros(), tb: Vec3::zeros() };
            }
        }
        return PairForce::default();
    }
    let dist = r2.sqrt();
    let n = d / dist;
    let delta = rs - dist;
    let la = a.r - 0.5 * delta;
    let lb = b.r - 0.5 * delta;
    let vrel = (b.v - a.v) - (b.w * lb + a.w * la).cross(&n);
    let m_eff = a.m * b.m / (a.m + b.m);
    let r_eff = a.r * b.r / rs;
    let (f, fn_abs) = cundall_strack(law, n, delta, vrel, m_eff, r_eff, xi, dt_hist, num);
    let nf = n.cross(&f);
    let tr = rolling_torque(law, &a.w, &b.w, r_eff, fn_abs);
    PairForce { f, ta: -nf * la + tr, tb: -nf * lb - tr }
}

/// Ball–ball fast path straight from the arrays (no `Body` copies); `d` = x_b − x_a.
#[inline(always)]
pub(crate) fn ball_pair(
    law: &ContactLaw,
    d: Vec3,
    va: &Vec3,
    vb: &Vec3,
    wa: &Vec3,
    wb: &Vec3,
    ra: f64,
    rb: f64,
    ma: f64,
    mb: f64,
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> PairForce {
    let rs = ra + rb;
    let r2 = d.norm_squared();
    if r2 >= rs * rs {
        if num.dt_band > 0.0 && law.is_linear() {
            // Square-root-free rejection of pairs outside the release band gap < |Δv|Δt/2.
            let a = r2 - rs * rs;
            let dv = vb - va;
            let x2 = dv.norm_squared() * num.dt_band * num.dt_band;
            let rest = a - 0.25 * x2;
            if rest <= 0.0 || rest * rest <= rs * rs * x2 {
                let dist = r2.sqrt();
                let n = d / dist;
                let vn = dv.dot(&n);
                if let Some(f) = release_band(
                    law,
                    n,
                    dist - rs,
                    vn,
                    ma * mb / (ma + mb),
                    ra * rb / rs,
                    num.dt_band,
                ) {
                    *xi = Vec3::zeros();
                    return PairForce { f, ta: Vec3::zeros(), tb: Vec3::zeros() };
                }
            }
        }
        *xi = Vec3::zeros();
        return PairForce::default();
    }
    let dist = r2.sqrt();
    let n = d * (1.0 / dist);
    let delta = rs - dist;
    let la = ra - 0.5 * delta;
    let lb = rb - 0.5 * delta;
    let vrel = (vb - va) - (wb * lb + wa * la).cross(&n);
    // Effective mass and radius only where the law uses them (divisions are not free).
    let (m_eff, r_eff) =
        if law.uses_pair_mass() { (ma * mb / (ma + mb), ra * rb / rs) } else { (1.0, 1.0) };
    let (f, fn_abs) = cundall_strack(law, n, delta, vrel, m_eff, r_eff, xi, dt_hist, num);
    let nf = n.cross(&f);
    if law.rolling_friction > 0.0 {
        let tr = rolling_torque(law, wa, wb, ra * rb / rs, fn_abs);
        return PairForce { f, ta: -nf * la + tr, tb: -nf * lb - tr };
    }
    PairForce { f, ta: -nf * la, tb: -nf * lb }
}

/// The linear law with absolute damping and no rolling resistance (the LIGGGHTS peer law),
/// constants read once per force pass: the ball–ball kernel [`ball_pair_kin`] needs no
/// per-pair effective mass or radius and no branches on the law.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Linear {
    pub k_n: f64,
    pub k_t: f64,
    pub c_n: f64,
    pub c_t: f64,
    pub mu: f64,
}

impl Linear {
    /// The constants of `law` if it is Hooke with absolute damping and no rolling resistance.
    pub(crate) fn of(law: &ContactLaw) -> Option<Self> {
        match (law.normal, law.damping) {
            (
                crate::contact::NormalModel::Hooke { k_n_n_m, k_t_n_m },
                crate::contact::Damping::Absolute { c_n_n_s_m, c_t_n_s_m },
            ) if law.rolling_friction <= 0.0 => Some(Self {
                k_n: k_n_n_m,
                k_t: k_t_n_m,
                c_n: c_n_n_s_m,
                c_t: c_t_n_s_m,
                mu: law.friction,
            }),
            _ => None,
        }
    }
}

/// Kinematics of one ball packed for the pair loop (one cache-friendly record per particle):
/// position (m), radius (m), dashpot velocity (m/s) and spin (rad/s).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
pub(crate) struct Kin {
    pub x: [f64; 3],
    pub r: f64,
    pub v: [f64; 3],
    pub w: [f64; 3],
}

/// Minimum image along the periodic axes: `half[a]` = L/2 (infinite on a non-periodic axis).
#[inline(always)]
pub(crate) fn min_image_1(d: f64, half: f64, len: f64) -> f64 {
    if d > half {
        d - len
    } else if d < -half {
        d + len
    } else {
        d
    }
}

/// Ball–ball contact for a [`Linear`] law in plain `f64`, straight from two packed records;
/// `half`/`len` give the minimum image. The same operations in the same order as
/// `World::min_image` + [`ball_pair`] + `cundall_strack` (so the same bits), without the law's
/// branches, the unused effective mass and radius, or nalgebra temporaries.
#[inline(always)]
pub(crate) fn ball_pair_kin(
    l: &Linear,
    a: &Kin,
    b: &Kin,
    half: &[f64; 3],
    len: &[f64; 3],
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> PairForce {
    let dx = min_image_1(b.x[0] - a.x[0], half[0], len[0]);
    let dy = min_image_1(b.x[1] - a.x[1], half[1], len[1]);
    let dz = min_image_1(b.x[2] - a.x[2], half[2], len[2]);
    let rs = a.r + b.r;
    let r2 = dx * dx + dy * dy + dz * dz;
    if r2 >= rs * rs {
        if num.dt_band > 0.0 {
            let (dvx, dvy, dvz) = (b.v[0] - a.v[0], b.v[1] - a.v[1], b.v[2] - a.v[2]);
            let aa = r2 - rs * rs;
            let x2 = (dvx * dvx + dvy * dvy + dvz * dvz) * num.dt_band * num.dt_band;
            let rest = aa - 0.25 * x2;
            if rest <= 0.0 || rest * rest <= rs * rs * x2 {
                let dist = r2.sqrt();
                let (nx, ny, nz) = (dx / dist, dy / dist, dz / dist);
                let vn = dvx * nx + dvy * ny + dvz * nz;
                let gap = dist - rs;
                if gap < 0.5 * vn.abs() * num.dt_band {
                    let (phi, delta_eff) = onset_weights(-gap, vn, num.dt_band);
                    *xi = Vec3::zeros();
                    let s = l.k_n * delta_eff - l.c_n * vn * phi;
                    let f = Vec3::new(nx * s, ny * s, nz * s);
                    return PairForce { f, ta: Vec3::zeros(), tb: Vec3::zeros() };
                }
            }
        }
        *xi = Vec3::zeros();
        return PairForce::default();
    }
    let dist = r2.sqrt();
    let inv = 1.0 / dist;
    let (nx, ny, nz) = (dx * inv, dy * inv, dz * inv);
    let delta = rs - dist;
    let la = a.r - 0.5 * delta;
    let lb = b.r - 0.5 * delta;
    let (ux, uy, uz) =
        (b.w[0] * lb + a.w[0] * la, b.w[1] * lb + a.w[1] * la, b.w[2] * lb + a.w[2] * la);
    let vrx = (b.v[0] - a.v[0]) - (uy * nz - uz * ny);
    let vry = (b.v[1] - a.v[1]) - (uz * nx - ux * nz);
    let vrz = (b.v[2] - a.v[2]) - (ux * ny - uy * nx);
    let vn = vrx * nx + vry * ny + vrz * nz;
    let (phi, delta_eff) =
        if num.dt_band > 0.0 { onset_weights(delta, vn, num.dt_band) } else { (1.0, delta) };
    let fn_mag = l.k_n * delta_eff - l.c_n * vn * phi;
    let (vtx, vty, vtz) = (vrx - nx * vn, vry - ny * vn, vrz - nz * vn);
    let (ox, oy, oz) = (xi.x, xi.y, xi.z);
    let x_old2 = ox * ox + oy * oy + oz * oz;
    let xn = ox * nx + oy * ny + oz * nz;
    let (mut x0, mut x1, mut x2) = (ox - nx * xn, oy - ny * xn, oz - nz * xn);
    if x_old2 > 0.0 {
        let x_new2 = x0 * x0 + x1 * x1 + x2 * x2;
        if x_new2 > 0.0 {
            let s = (x_old2 / x_new2).sqrt();
            x0 *= s;
            x1 *= s;
            x2 *= s;
        }
    }
    x0 += vtx * dt_hist;
    x1 += vty * dt_hist;
    x2 += vtz * dt_hist;
    let limit = l.mu * fn_mag.abs();
    let (ftx, fty, ftz);
    if num.spring_only {
        let (mut sx, mut sy, mut sz) = (-x0 * l.k_t, -x1 * l.k_t, -x2 * l.k_t);
        let fs2 = sx * sx + sy * sy + sz * sz;
        if fs2 > limit * limit {
            let s = limit / fs2.sqrt();
            sx *= s;
            sy *= s;
            sz *= s;
            x0 *= s;
            x1 *= s;
            x2 *= s;
        } else {
            sx -= vtx * l.c_t;
            sy -= vty * l.c_t;
            sz -= vtz * l.c_t;
        }
        (ftx, fty, ftz) = (sx, sy, sz);
    } else {
        let (mut sx, mut sy, mut sz) =
            (-x0 * l.k_t - vtx * l.c_t, -x1 * l.k_t - vty * l.c_t, -x2 * l.k_t - vtz * l.c_t);
        let ft2 = sx * sx + sy * sy + sz * sz;
        if ft2 > limit * limit {
            let s = limit / ft2.sqrt();
            sx *= s;
            sy *= s;
            sz *= s;
            if l.k_t > 0.0 {
                x0 = -(sx + vtx * l.c_t) / l.k_t;
                x1 = -(sy + vty * l.c_t) / l.k_t;
                x2 = -(sz + vtz * l.c_t) / l.k_t;
            } else {
                (x0, x1, x2) = (0.0, 0.0, 0.0);
            }
        }
        (ftx, fty, ftz) = (sx, sy, sz);
    }
    *xi = Vec3::new(x0, x1, x2);
    let (fx, fy, fz) = (nx * fn_mag + ftx, ny * fn_mag + fty, nz * fn_mag + ftz);
    let (cx, cy, cz) = (ny * fz - nz * fy, nz * fx - nx * fz, nx * fy - ny * fx);
    PairForce {
        f: Vec3::new(fx, fy, fz),
        ta: Vec3::new(-cx * la, -cy * la, -cz * la),
        tb: Vec3::new(-cx * lb, -cy * lb, -cz * lb),
    }
}

/// Ball on a plane wall, straight from the arrays; returns (force, torque) on the ball.
#[inline(always)]
pub(crate) fn ball_wall(
    law: &ContactLaw,
    p0: &Vec3,
    nw: &Vec3,
    x: &Vec3,
    v: &Vec3,
    w: &Vec3,
    r: f64,
    m: f64,
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> (Vec3, Vec3) {
    let s = (x - p0).dot(nw);
    if s >= r {
        *xi = Vec3::zeros();
        if num.dt_band > 0.0
            && s - r < 0.5 * v.dot(nw).abs() * num.dt_band
            && let Some(f) = release_band(law, *nw, s - r, v.dot(nw), m, r, num.dt_band)
        {
            return (f, Vec3::zeros());
        }
        return (Vec3::zeros(), Vec3::zeros());
    }
    let delta = r - s;
    let lever = -nw * (r - 0.5 * delta);
    let vrel = v + w.cross(&lever);
    let (f, _) = cundall_strack(law, *nw, delta, vrel, m, r, xi, dt_hist, num);
    (f, lever.cross(&f))
}

/// Contact of two bodies of which at least one is convex (parry3d query); `d` = x_b − x_a.
pub(crate) fn convex_pair(
    law: &ContactLaw,
    d: Vec3,
    a: &Body,
    b: &Body,
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> PairForce {
    let rs = a.r + b.r;
    if d.norm_squared() >= rs * rs {
        *xi = Vec3::zeros();
        return PairForce::default();
    }
    let ball_a = Ball::new(a.r);
    let ball_b = Ball::new(b.r);
    let ga: &dyn Shape = a.shape.unwrap_or(&ball_a);
    let gb: &dyn Shape = b.shape.unwrap_or(&ball_b);
    let pa = pose(&Vector3::zeros(), &a.q);
    let pb = pose(&d, &b.q);
    let c = match query::contact(&pa, ga, &pb, gb, 0.0) {
        Ok(Some(c)) if c.dist < 0.0 => c,
        _ => {
            *xi = Vec3::zeros();
            return PairForce::default();
        }
    };
    let n = from_glam(c.normal1);
    let delta = -c.dist;
    let cp = 0.5 * (from_glam(c.point1) + from_glam(c.point2));
    let ra = cp;
    let rb = cp - d;
    let vrel = (b.v + b.w.cross(&rb)) - (a.v + a.w.cross(&ra));
    let m_eff = a.m * b.m / (a.m + b.m);
    let r_eff = a.r * b.r / rs;
    let (f, fn_abs) = cundall_strack(law, n, delta, vrel, m_eff, r_eff, xi, dt_hist, num);
    let tr = rolling_torque(law, &a.w, &b.w, r_eff, fn_abs);
    PairForce { f, ta: ra.cross(&(-f)) + tr, tb: rb.cross(&f) - tr }
}

/// Force and torque on a body from a plane wall (point `p0`, inward unit normal `nw`).
/// Convex bodies touch at their deepest vertex.
#[inline(always)]
pub(crate) fn wall(
    law: &ContactLaw,
    p0: &Vec3,
    nw: &Vec3,
    a: &Body,
    vertices: Option<&[Vec3]>,
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> (Vec3, Vec3) {
    let s = (a.x - p0).dot(nw);
    if s >= a.r {
        *xi = Vec3::zeros();
        if vertices.is_none()
            && num.dt_band > 0.0
            && let Some(f) = release_band(law, *nw, s - a.r, a.v.dot(nw), a.m, a.r, num.dt_band)
        {
            return (f, Vec3::zeros());
        }
        return (Vec3::zeros(), Vec3::zeros());
    }
    let (delta, lever) = match vertices {
        None => {
            let delta = a.r - s;
            (delta, -nw * (a.r - 0.5 * delta))
        }
        Some(vs) => return convex_wall(law, nw, s, a, vs, xi, dt_hist, num),
    };
    // The wall is the first body (static, infinite mass); the particle is the second, so the
    // normal from wall to particle is +nw.
    let vrel = a.v + a.w.cross(&lever);
    let (f, _) = cundall_strack(law, *nw, delta, vrel, a.m, a.r, xi, dt_hist, num);
    let t = lever.cross(&f);
    (f, t)
}

/// Convex body on a plane: every vertex below the plane is a normal spring–dashpot (so a face
/// resting on the wall is supported at its corners); one tangential Cundall–Strack spring acts at
/// the overlap-weighted centroid of those vertices, limited by μ times their summed normal force.
fn convex_wall(
    law: &ContactLaw,
    nw: &Vec3,
    s: f64,
    a: &Body,
    vs: &[Vec3],
    xi: &mut Vec3,
    dt_hist: f64,
    num: Numerics,
) -> (Vec3, Vec3) {
    let mut f = Vec3::zeros();
    let mut t = Vec3::zeros();
    let mut fn_sum = 0.0;
    let mut centroid = Vec3::zeros();
    let mut wsum = 0.0;
    for v in vs {
        let arm = a.q * v;
        let h = s + arm.dot(nw);
        if h >= 0.0 {
            continue;
        }
        let delta = -h;
        let lever = arm + nw * (0.5 * delta);
        let c = law.coeffs(delta, a.m, a.r);
        let vn = (a.v + a.w.cross(&lever)).dot(nw);
        let fn_mag = c.k_n * delta - c.c_n * vn;
        let fv = nw * fn_mag;
        f += fv;
        t += lever.cross(&fv);
        fn_sum += fn_mag;
        centroid += lever * delta;
        wsum += delta;
    }
    if wsum <= 0.0 {
        *xi = Vec3::zeros();
        return (Vec3::zeros(), Vec3::zeros());
    }
    let lever = centroid / wsum;
    let vrel = a.v + a.w.cross(&lever);
    let vn = vrel.dot(nw);
    let vt = vrel - nw * vn;
    let c = law.coeffs(wsum, a.m, a.r);
    let mut x = *xi - nw * xi.dot(nw);
    x += vt * dt_hist;
    let limit = law.friction * fn_sum.abs();
    let mut ft = -x * c.k_t - vt * c.c_t;
    let ft2 = ft.norm_squared();
    if ft2 > limit * limit {
        let sc = limit / ft2.sqrt();
        ft *= sc;
        x = if c.k_t > 0.0 { -(ft + vt * c.c_t) / c.k_t } else { Vec3::zeros() };
    }
    let _ = num;
    *xi = x;
    (f + ft, t + lever.cross(&ft))
}

//! Discrete MAC operators on the padded layout: divergence, gradient correction, variable-
//! coefficient Laplacian ∇·(β∇p), and deterministic parallel reductions.
//!
//! All operators read ghost values, so the caller fills ghosts first ([`crate::bc`]).
//! Face density is the arithmetic mean of the two neighbouring cells, β = 1/ρ̄_face.

use rayon::prelude::*;

use crate::grid::{Axis, Boundaries, Grid};
use crate::state::FaceField;

/// Deterministic parallel reduction over the padded z-planes `1..=nz`: `f(k_padded)` is computed
/// per plane (sequentially inside the plane), then the plane results are combined in order.
pub fn plane_sum(g: &Grid, partials: &mut [f64], f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let nz = g.n[2];
    partials[..nz].par_iter_mut().enumerate().for_each(|(k, p)| *p = f(k + 1));
    partials[..nz].iter().sum()
}

/// As [`plane_sum`] but combining with `max`.
pub fn plane_max(g: &Grid, partials: &mut [f64], f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let nz = g.n[2];
    partials[..nz].par_iter_mut().enumerate().for_each(|(k, p)| *p = f(k + 1));
    partials[..nz].iter().fold(0.0_f64, |a, &b| a.max(b))
}

/// Writes `factor`·∇·u into the Poisson B layout `[j][k][i]`.
pub fn divergence_into_b(g: &Grid, vel: &FaceField, factor: f64, b: &mut [f64]) {
    let [nx, _, nz] = g.n;
    b.par_chunks_mut(nx * nz)
        .enumerate()
        .for_each(|(j, plane)| divergence_plane(g, vel, factor, j, plane));
}

/// Plane `j` of [`divergence_into_b`] (`plane` = the nx·nz values `[k][i]` of that y index).
pub fn divergence_plane(g: &Grid, vel: &FaceField, factor: f64, j: usize, plane: &mut [f64]) {
    let [nx, _, nz] = g.n;
    let s = g.strides();
    let f = factor / g.dx_m;
    let [u, v, w] = [&vel.c[0], &vel.c[1], &vel.c[2]];
    for k in 0..nz {
        let out = &mut plane[k * nx..][..nx];
        let c = g.index(0, j, k);
        let (u0, u1) = (&u[c..c + nx], &u[c + 1..c + 1 + nx]);
        let (v0, v1) = (&v[c..c + nx], &v[c + s[1]..c + s[1] + nx]);
        let (w0, w1) = (&w[c..c + nx], &w[c + s[2]..c + s[2] + nx]);
        for i in 0..nx {
            out[i] = f * (u1[i] - u0[i] + v1[i] - v0[i] + w1[i] - w0[i]);
        }
    }
}

/// Padded-index ranges (inclusive start, exclusive end) of the unknown faces of component
/// `comp` along each axis.
pub fn face_ranges(g: &Grid, b: &Boundaries, comp: usize) -> [(usize, usize); 3] {
    let mut r = [(1, 0); 3];
    for a in 0..3 {
        r[a] = (1, g.n[a] + 1);
        if a == comp && !b.is_periodic(Axis::ALL[a]) {
            r[a].0 = 2;
        }
    }
    r
}

/// β = 1/ρ̄_face on every face (ρ̄_face the mean of the two cells), all three components.
pub fn face_beta(g: &Grid, rho: &[f64], beta: &mut FaceField) {
    let s = g.strides();
    for c in 0..3 {
        let o = s[c];
        beta.c[c][o..].par_chunks_mut(s[2]).enumerate().for_each(|(n, chunk)| {
            let st = n * s[2];
            let (r0, r1) = (&rho[st + o..st + o + chunk.len()], &rho[st..st + chunk.len()]);
            for i in 0..chunk.len() {
                chunk[i] = 2.0 / (r0[i] + r1[i]);
            }
        });
    }
}

/// How the velocity correction weights the pressure gradient.
#[derive(Clone, Copy)]
pub enum Correction<'a> {
    /// u −= coef·β0·∇p (uniform density).
    Uniform {
        /// 1/ρ.
        beta0: f64,
    },
    /// u −= coef·β_face·∇p (exact variable-density projection).
    Variable {
        /// 1/ρ̄ at the faces.
        beta: &'a FaceField,
    },
    /// Dodd–Ferrante: u −= coef·(β0∇p + (β_face − β0)∇p̂).
    Split {
        /// 1/min ρ̄.
        beta0: f64,
        /// 1/ρ̄ at the faces.
        beta: &'a FaceField,
        /// Extrapolated pressure p̂.
        phat: &'a [f64],
    },
}

/// u_c −= coef·(weighted ∂p/∂x_c) at every unknown face (wall faces stay 0); the three
/// components in one pass over the pressure (per z-plane, per row: u, v, w in turn).
pub fn correct_velocity(
    g: &Grid,
    b: &Boundaries,
    vel: &mut FaceField,
    p: &[f64],
    coef: f64,
    how: Correction<'_>,
) {
    let s = g.strides();
    let k = coef / g.dx_m;
    let ranges = [face_ranges(g, b, 0), face_ranges(g, b, 1), face_ranges(g, b, 2)];
    let [u, v, w] = &mut vel.c;
    u.par_chunks_mut(s[2])
        .zip(v.par_chunks_mut(s[2]).zip(w.par_chunks_mut(s[2])))
        .enumerate()
        .for_each(|(kp, (pu, (pv, pw)))| {
            let pk = kp * s[2];
            let mut planes = [pu, pv, pw];
            for jp in 1..=g.n[1] {
                for (comp, plane) in planes.iter_mut().enumerate() {
                    let r = ranges[comp];
                    if kp < r[2].0 || kp >= r[2].1 || jp < r[1].0 || jp >= r[1].1 {
                        continue;
                    }
                    let off = s[comp];
                    let len = r[0].1 - r[0].0;
                    let lo = jp * s[1] + r[0].0;
                    let c = pk + lo;
                    let out = &mut plane[lo..lo + len];
                    let (pc, pm) = (&p[c..c + len], &p[c - off..c - off + len]);
                    match how {
                        Correction::Uniform { beta0 } => {
                            let kb = k * beta0;
                            for i in 0..len {
                                out[i] -= kb * (pc[i] - pm[i]);
                            }
                        }
                        Correction::Variable { beta } => {
                            let bf = &beta.c[comp][c..c + len];
                            for i in 0..len {
                                out[i] -= k * bf[i] * (pc[i] - pm[i]);
                            }
                        }
                        Correction::Split { beta0, beta, phat } => {
                            let bf = &beta.c[comp][c..c + len];
                            let (hc, hm) = (&phat[c..c + len], &phat[c - off..c - off + len]);
                            for i in 0..len {
                                out[i] -= k
                                    * (beta0 * (pc[i] - pm[i]) + (bf[i] - beta0) * (hc[i] - hm[i]));
                            }
                        }
                    }
                }
            }
        });
}

/// out = ∇·((β − shift)∇p) at cell centres (interior only), β = 1/ρ̄_face from [`face_beta`].
pub fn div_beta_grad(g: &Grid, beta: &FaceField, p: &[f64], shift: f64, out: &mut [f64]) {
    let s = g.strides();
    let [nx, ny, nz] = g.n;
    out.par_chunks_mut(s[2]).enumerate().for_each(|(kp, plane)| {
        if kp < 1 || kp > nz {
            return;
        }
        let pk = kp * s[2];
        for jp in 1..=ny {
            let lo = 1 + jp * s[1];
            let o = &mut plane[lo..lo + nx];
            div_beta_grad_row(g, beta, p, shift, pk + lo, |i, v| o[i] = v);
        }
    });
}

/// ∇·((β − shift)∇p) along the row of `nx` cells starting at padded index `c`, handed to
/// `emit(i, value)` cell by cell.
#[inline(always)]
fn div_beta_grad_row(
    g: &Grid,
    beta: &FaceField,
    p: &[f64],
    shift: f64,
    c: usize,
    mut emit: impl FnMut(usize, f64),
) {
    let s = g.strides();
    let n = g.n[0];
    let inv = 1.0 / (g.dx_m * g.dx_m);
    let [bx, by, bz] = [&beta.c[0][..], &beta.c[1][..], &beta.c[2][..]];
    let row = |a, o| crate::momentum::row(a, c as isize + o, n);
    let (sx, sy, sz) = (s[0] as isize, s[1] as isize, s[2] as isize);
    let (pc, pxp, pxm, pyp, pym, pzp, pzm) =
        (row(p, 0), row(p, sx), row(p, -sx), row(p, sy), row(p, -sy), row(p, sz), row(p, -sz));
    let (bxm, bxp, bym, byp, bzm, bzp) =
        (row(bx, 0), row(bx, sx), row(by, 0), row(by, sy), row(bz, 0), row(bz, sz));
    for i in 0..n {
        let pi = pc[i];
        emit(
            i,
            inv * ((bxp[i] - shift) * (pxp[i] - pi) - (bxm[i] - shift) * (pi - pxm[i])
                + (byp[i] - shift) * (pyp[i] - pi)
                - (bym[i] - shift) * (pi - pym[i])
                + (bzp[i] - shift) * (pzp[i] - pi)
                - (bzm[i] - shift) * (pi - pzm[i])),
        );
    }
}

/// The Dodd–Ferrante right-hand side `div_factor`·∇·u + `add_factor`·∇·((β − β0)∇p̂) at the
/// interior cells of padded `out`, in one pass over contiguous rows (the Poisson solver's
/// B-layout fill then gathers a single array). Same values, in the same operation order, as
/// [`divergence_into_b`] followed by [`add_padded_to_b`] of [`div_beta_grad`]'s output.
pub fn split_rhs_padded(
    g: &Grid,
    vel: &FaceField,
    div_factor: f64,
    beta: &FaceField,
    phat: &[f64],
    beta0: f64,
    add_factor: f64,
    out: &mut [f64],
) {
    let s = g.strides();
    let [nx, ny, nz] = g.n;
    let f = div_factor / g.dx_m;
    let [u, v, w] = [&vel.c[0], &vel.c[1], &vel.c[2]];
    out.par_chunks_mut(s[2]).enumerate().for_each(|(kp, plane)| {
        if kp < 1 || kp > nz {
            return;
        }
        let pk = kp * s[2];
        for jp in 1..=ny {
            let lo = 1 + jp * s[1];
            let c = pk + lo;
            let out = &mut plane[lo..lo + nx];
            let (u0, u1) = (&u[c..c + nx], &u[c + 1..c + 1 + nx]);
            let (v0, v1) = (&v[c..c + nx], &v[c + s[1]..c + s[1] + nx]);
            let (w0, w1) = (&w[c..c + nx], &w[c + s[2]..c + s[2] + nx]);
            for i in 0..nx {
                out[i] = f * (u1[i] - u0[i] + v1[i] - v0[i] + w1[i] - w0[i]);
            }
            div_beta_grad_row(g, beta, phat, beta0, c, |i, d| out[i] += add_factor * d);
        }
    });
}

/// Plane `j` of [`padded_to_b`] with factor 1 (a copy of the interior rows of y index j).
pub fn padded_plane_to_b(g: &Grid, src: &[f64], j: usize, plane: &mut [f64]) {
    let [nx, _, nz] = g.n;
    for k in 0..nz {
        let o = g.index(0, j, k);
        plane[k * nx..][..nx].copy_from_slice(&src[o..o + nx]);
    }
}

/// Copies the B-layout array `b` (times `factor`) into the interior of padded `dst`.
pub fn b_to_padded(g: &Grid, b: &[f64], factor: f64, dst: &mut [f64]) {
    let s = g.strides();
    let [nx, ny, nz] = g.n;
    dst.par_chunks_mut(s[2]).enumerate().for_each(|(kp, plane)| {
        if kp < 1 || kp > nz {
            return;
        }
        let k = kp - 1;
        for j in 0..ny {
            let src = &b[(j * nz + k) * nx..][..nx];
            let o = 1 + (j + 1) * s[1];
            for (d, v) in plane[o..o + nx].iter_mut().zip(src) {
                *d = factor * v;
            }
        }
    });
}

/// Copies the interior of padded `src` (times `factor`) into B layout.
pub fn padded_to_b(g: &Grid, src: &[f64], factor: f64, b: &mut [f64]) {
    let [nx, _, nz] = g.n;
    b.par_chunks_mut(nx * nz).enumerate().for_each(|(j, plane)| {
        for k in 0..nz {
            let o = g.index(0, j, k);
            for (d, v) in plane[k * nx..][..nx].iter_mut().zip(&src[o..o + nx]) {
                *d = factor * v;
            }
        }
    });
}

/// Adds `factor`·(interior of padded `src`) to the B-layout array.
pub fn add_padded_to_b(g: &Grid, src: &[f64], factor: f64, b: &mut [f64]) {
    let [nx, _, nz] = g.n;
    b.par_chunks_mut(nx * nz).enumerate().for_each(|(j, plane)| {
        for k in 0..nz {
            let o = g.index(0, j, k);
            for (d, v) in plane[k * nx..][..nx].iter_mut().zip(&src[o..o + nx]) {
                *d += factor * v;
            }
        }
    });
}

/// Σ a·b over the interior cells, deterministic (per-plane partials summed in order).
pub fn dot_interior(g: &Grid, a: &[f64], b: &[f64], partials: &mut [f64]) -> f64 {
    let s = g.strides();
    let [nx, ny, _] = g.n;
    plane_sum(g, partials, |kp| {
        let mut acc = 0.0;
        for jp in 1..=ny {
            let o = 1 + jp * s[1] + kp * s[2];
            for (x, y) in a[o..o + nx].iter().zip(&b[o..o + nx]) {
                acc += x * y;
            }
        }
        acc
    })
}

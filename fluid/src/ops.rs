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

/// Writes `factor`·∇·u into the Poisson B layout [j][k][i].
pub fn divergence_into_b(g: &Grid, vel: &FaceField, factor: f64, b: &mut [f64]) {
    let [nx, _, nz] = g.n;
    let s = g.strides();
    let f = factor / g.dx_m;
    let [u, v, w] = [&vel.c[0], &vel.c[1], &vel.c[2]];
    b.par_chunks_mut(nx * nz).enumerate().for_each(|(j, plane)| {
        for k in 0..nz {
            let row = &mut plane[k * nx..][..nx];
            let base = g.index(0, j, k);
            for i in 0..nx {
                let c = base + i;
                row[i] = f * (u[c + 1] - u[c] + v[c + s[1]] - v[c] + w[c + s[2]] - w[c]);
            }
        }
    });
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

/// u_c −= coef·β_face·∂p/∂x_c (+ coef·(β_face − β0)·∂p̂/∂x_c when `phat` is given, with β0
/// replacing β_face in the first term: the Dodd–Ferrante correction). With `beta0 = None` the
/// first term uses β_face.
pub fn correct_velocity(
    g: &Grid,
    b: &Boundaries,
    vel: &mut FaceField,
    rho: &[f64],
    p: &[f64],
    coef: f64,
    beta0: Option<f64>,
    phat: Option<&[f64]>,
) {
    let s = g.strides();
    let inv_dx = 1.0 / g.dx_m;
    for comp in 0..3 {
        let r = face_ranges(g, b, comp);
        let off = s[comp];
        vel.c[comp].par_chunks_mut(s[2]).enumerate().for_each(|(kp, plane)| {
            if kp < r[2].0 || kp >= r[2].1 {
                return;
            }
            let pk = kp * s[2];
            for jp in r[1].0..r[1].1 {
                for ip in r[0].0..r[0].1 {
                    let l = ip + jp * s[1];
                    let c = pk + l;
                    let dp = (p[c] - p[c - off]) * inv_dx;
                    let bf = 2.0 / (rho[c] + rho[c - off]);
                    plane[l] -= match (beta0, phat) {
                        (Some(b0), Some(ph)) => {
                            coef * (b0 * dp + (bf - b0) * (ph[c] - ph[c - off]) * inv_dx)
                        }
                        (Some(b0), None) => coef * b0 * dp,
                        _ => coef * bf * dp,
                    };
                }
            }
        });
    }
}

/// out = ∇·((β − shift)∇p) at cell centres (interior only), β = 1/ρ̄_face.
pub fn div_beta_grad(g: &Grid, rho: &[f64], p: &[f64], shift: f64, out: &mut [f64]) {
    let s = g.strides();
    let [nx, ny, nz] = g.n;
    let inv = 1.0 / (g.dx_m * g.dx_m);
    out.par_chunks_mut(s[2]).enumerate().for_each(|(kp, plane)| {
        if kp < 1 || kp > nz {
            return;
        }
        let pk = kp * s[2];
        for jp in 1..=ny {
            for ip in 1..=nx {
                let l = ip + jp * s[1];
                let c = pk + l;
                let mut acc = 0.0;
                for &o in &s {
                    let bp = 2.0 / (rho[c] + rho[c + o]) - shift;
                    let bm = 2.0 / (rho[c] + rho[c - o]) - shift;
                    acc += bp * (p[c + o] - p[c]) - bm * (p[c] - p[c - o]);
                }
                plane[l] = acc * inv;
            }
        }
    });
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

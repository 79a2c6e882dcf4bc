//! Smagorinsky subgrid model: eddy viscosity ν_t = (C_s Δ f_vD)²|S̃| at cell centres and the
//! divergence of the SGS stress 2ν_t S̃_ij at the faces (explicit). Runs only when enabled.
//!
//! |S̃| = √(2 S_ij S_ij): the diagonal rates at the cell centre, the off-diagonal ones on the
//! four cell edges around the centre, their squares averaged. The SGS stress is used in its
//! kinematic form, ∂_j(2ν_t S_ij), i.e. τ/ρ̄ with ρ̄ taken as locally uniform.

use rayon::prelude::*;

use crate::grid::{Axis, Boundaries, BoundaryKind, Grid};
use crate::ops::face_ranges;
use crate::state::FaceField;

/// Friction velocities u_τ of the low and high y walls (0 if that wall is not no-slip), from the
/// plane-averaged wall shear ν·|∂u_t/∂y| (one-sided, ghost = −interior gives 2u_t/Δ).
pub fn friction_velocities(g: &Grid, b: &Boundaries, vel: &FaceField, nu: f64) -> [f64; 2] {
    let mut out = [0.0; 2];
    for (side, j) in [(0, 0), (1, g.n[1] - 1)] {
        let kind = if side == 0 { b.low[1] } else { b.high[1] };
        if kind != BoundaryKind::NoSlip {
            continue;
        }
        let mut acc = 0.0;
        for k in 0..g.n[2] {
            for i in 0..g.n[0] {
                let c = g.index(i, j, k);
                let uc = 0.5 * (vel.c[0][c] + vel.c[0][c + 1]);
                let wc = 0.5 * (vel.c[2][c] + vel.c[2][c + g.strides()[2]]);
                acc += (uc * uc + wc * wc).sqrt() * 2.0 / g.dx_m;
            }
        }
        let tau = nu * acc / (g.n[0] * g.n[2]) as f64;
        out[side] = tau.sqrt();
    }
    out
}

/// Van Driest damping f_vD = 1 − exp(−y⁺/A⁺) near the no-slip walls normal to y.
#[derive(Debug, Clone, Copy)]
pub struct VanDriest {
    /// Friction velocities u_τ of the low and high y walls, m/s ([`friction_velocities`]).
    pub utau_m_s: [f64; 2],
    /// Molecular kinematic viscosity ν, m²/s.
    pub nu_m2_s: f64,
    /// Which y walls (low, high) are no-slip ([`no_slip_y`]).
    pub walls: [bool; 2],
    /// Van Driest constant A⁺ (dimensionless).
    pub a_plus: f64,
}

/// Computes ν_t (m²/s) at every interior cell centre into `nu_t`; velocity ghosts must be
/// filled. `damping`: van Driest damping at the y walls (`None` = off). Returns the maximum ν_t.
pub fn eddy_viscosity(
    g: &Grid,
    vel: &FaceField,
    cs: f64,
    damping: Option<VanDriest>,
    nu_t: &mut [f64],
    partials: &mut [f64],
) -> f64 {
    let s = g.strides();
    let [nx, ny, nz] = g.n;
    let inv = 1.0 / g.dx_m;
    let l2 = (cs * g.dx_m).powi(2);
    nu_t.par_chunks_mut(s[2]).zip(partials[..nz + 2].par_iter_mut()).enumerate().for_each(
        |(kp, (plane, part))| {
            *part = 0.0;
            if kp < 1 || kp > nz {
                return;
            }
            let pk = kp * s[2];
            for jp in 1..=ny {
                let f = match damping {
                    None => 1.0,
                    Some(VanDriest { utau_m_s: utau, nu_m2_s: nu, walls, a_plus }) => {
                        let y_lo = (jp as f64 - 0.5) * g.dx_m;
                        let y_hi = (ny as f64 - jp as f64 + 0.5) * g.dx_m;
                        let mut yplus = f64::INFINITY;
                        if walls[0] && nu > 0.0 {
                            yplus = yplus.min(y_lo * utau[0] / nu);
                        }
                        if walls[1] && nu > 0.0 {
                            yplus = yplus.min(y_hi * utau[1] / nu);
                        }
                        1.0 - (-yplus / a_plus).exp()
                    }
                };
                let c2 = l2 * f * f;
                for ip in 1..=nx {
                    let l = ip + jp * s[1];
                    let c = pk + l;
                    let mut diag = 0.0;
                    for a in 0..3 {
                        let d = (vel.c[a][c + s[a]] - vel.c[a][c]) * inv;
                        diag += d * d;
                    }
                    let mut off = 0.0;
                    for (a, bb) in [(0, 1), (0, 2), (1, 2)] {
                        let (oa, ob) = (s[a], s[bb]);
                        let mut acc = 0.0;
                        // Edges (a, b) around the centre: low/high in a and b.
                        for (ea, eb) in [(0, 0), (oa, 0), (0, ob), (oa, ob)] {
                            let e = c + ea + eb;
                            let sab = 0.5
                                * ((vel.c[a][e] - vel.c[a][e - ob])
                                    + (vel.c[bb][e] - vel.c[bb][e - oa]))
                                * inv;
                            acc += sab * sab;
                        }
                        off += 0.25 * acc;
                    }
                    let smag = (2.0 * diag + 4.0 * off).sqrt();
                    let v = c2 * smag;
                    plane[l] = v;
                    *part = part.max(v);
                }
            }
        },
    );
    partials[..nz + 2].iter().fold(0.0_f64, |a, &b| a.max(b))
}

/// Adds ∂_j[ν_t(∂_j u_c + ∂_c u_j)] to `h` at every unknown face; ghosts of the velocity and of
/// `nu_t` must be filled.
pub fn add_stress_divergence(
    g: &Grid,
    b: &Boundaries,
    vel: &FaceField,
    nu_t: &[f64],
    h: &mut FaceField,
) {
    for comp in 0..3 {
        let s = g.strides();
        let r = face_ranges(g, b, comp);
        let oc = s[comp];
        let inv2 = 1.0 / (g.dx_m * g.dx_m);
        let uc = &vel.c[comp];
        h.c[comp].par_chunks_mut(s[2]).enumerate().for_each(|(kp, hp)| {
            if kp < r[2].0 || kp >= r[2].1 {
                return;
            }
            let pk = kp * s[2];
            for jp in r[1].0..r[1].1 {
                for ip in r[0].0..r[0].1 {
                    let l = ip + jp * s[1];
                    let id = pk + l;
                    let mut acc = 2.0 * nu_t[id] * (uc[id + oc] - uc[id])
                        - 2.0 * nu_t[id - oc] * (uc[id] - uc[id - oc]);
                    for d in 0..3 {
                        if d == comp {
                            continue;
                        }
                        let od = s[d];
                        let ud = &vel.c[d];
                        let ep = id + od;
                        let nu_p = 0.25 * (nu_t[id] + nu_t[id - oc] + nu_t[ep] + nu_t[ep - oc]);
                        let tp = (uc[ep] - uc[id]) + (ud[ep] - ud[ep - oc]);
                        let nu_m =
                            0.25 * (nu_t[id] + nu_t[id - oc] + nu_t[id - od] + nu_t[id - od - oc]);
                        let tm = (uc[id] - uc[id - od]) + (ud[id] - ud[id - oc]);
                        acc += nu_p * tp - nu_m * tm;
                    }
                    hp[l] += acc * inv2;
                }
            }
        });
    }
}

/// Which y walls are no-slip (van Driest applies there).
pub fn no_slip_y(b: &Boundaries) -> [bool; 2] {
    [
        b.low[Axis::Y.index()] == BoundaryKind::NoSlip,
        b.high[Axis::Y.index()] == BoundaryKind::NoSlip,
    ]
}

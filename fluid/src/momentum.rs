//! Momentum right-hand side on the MAC grid: energy-conserving second-order convection
//! (divergence form, Morinishi et al. 1998 "Div-S2": conserves momentum, and kinetic energy
//! when the discrete divergence vanishes), molecular viscosity μ∇²u/ρ̄_f, buoyancy
//! (ρ̄_f − ρ)g/ρ̄_f, oscillatory forcing ρUΩcos(Ωt)/ρ̄_f along x, and the external force F/ρ̄_f.

use rayon::prelude::*;

use crate::grid::{Boundaries, Grid};
use crate::ops::face_ranges;
use crate::state::FaceField;

/// Constant coefficients of the right-hand side at one stage.
#[derive(Clone, Copy)]
pub struct RhsTerms {
    /// Fluid density ρ, kg/m³.
    pub rho: f64,
    /// Dynamic viscosity μ, Pa·s.
    pub mu: f64,
    /// Gravity, m/s².
    pub gravity: [f64; 3],
    /// Oscillatory forcing density ρUΩcos(Ωt) at the stage time, N/m³ (along x).
    pub oscillatory_n_m3: f64,
    /// Kinematic viscosity treated implicitly elsewhere (Crank–Nicolson), m²/s; subtracted
    /// from the explicit molecular term here. 0 for explicit viscosity.
    pub nu_implicit: f64,
}

/// Writes H = −C(u) + viscous + body terms into `h` at every unknown face (other entries are
/// left untouched: zero), and adds `conv_weight`·C(u) into `accel` when the weight is non-zero.
pub fn rhs(
    g: &Grid,
    b: &Boundaries,
    vel: &FaceField,
    rho: &[f64],
    force: &FaceField,
    terms: RhsTerms,
    h: &mut FaceField,
    accel: &mut FaceField,
    conv_weight: f64,
) {
    let [hu, hv, hw] = &mut h.c;
    let [au, av, aw] = &mut accel.c;
    component::<0>(g, b, vel, rho, &force.c[0], terms, hu, au, conv_weight);
    component::<1>(g, b, vel, rho, &force.c[1], terms, hv, av, conv_weight);
    component::<2>(g, b, vel, rho, &force.c[2], terms, hw, aw, conv_weight);
}

fn component<const C: usize>(
    g: &Grid,
    b: &Boundaries,
    vel: &FaceField,
    rho: &[f64],
    force: &[f64],
    t: RhsTerms,
    h: &mut [f64],
    accel: &mut [f64],
    conv_weight: f64,
) {
    let s = g.strides();
    let r = face_ranges(g, b, C);
    let oc = s[C];
    let q = 0.25 / g.dx_m;
    let lap = t.mu / (g.dx_m * g.dx_m);
    let lap_imp = t.nu_implicit / (g.dx_m * g.dx_m);
    let uc = &vel.c[C];
    let osc = if C == 0 { t.oscillatory_n_m3 } else { 0.0 };
    let grav = t.gravity[C];
    let len = r[0].1 - r[0].0;
    let [u0, u1, u2] = [&vel.c[0][..], &vel.c[1][..], &vel.c[2][..]];
    let (o0, o1, o2) = (s[0] as isize, s[1] as isize, s[2] as isize);
    let oci = oc as isize;
    h.par_chunks_mut(s[2]).zip(accel.par_chunks_mut(s[2])).enumerate().for_each(
        |(kp, (hp, ap))| {
            if kp < r[2].0 || kp >= r[2].1 {
                return;
            }
            let pk = kp * s[2];
            for jp in r[1].0..r[1].1 {
                let lo = jp * s[1] + r[0].0;
                let base = (pk + lo) as isize;
                // Row slices of length `len` at flat offset `off` from the row start.
                let sl = |a, off| row(a, base + off, len);
                let (me, rc, rm, f) = (sl(uc, 0), sl(rho, 0), sl(rho, -oci), sl(force, 0));
                let (xp, xm, yp, ym, zp, zm) =
                    (sl(uc, o0), sl(uc, -o0), sl(uc, o1), sl(uc, -o1), sl(uc, o2), sl(uc, -o2));
                // Transport velocities u_d at the four positions of the d-flux stencil.
                let (a0, b0, c0, d0) = (sl(u0, o0), sl(u0, o0 - oci), sl(u0, 0), sl(u0, -oci));
                let (a1, b1, c1, d1) = (sl(u1, o1), sl(u1, o1 - oci), sl(u1, 0), sl(u1, -oci));
                let (a2, b2, c2, d2) = (sl(u2, o2), sl(u2, o2 - oci), sl(u2, 0), sl(u2, -oci));
                // The stencil at face i of the row; a macro so that both loops inline it.
                macro_rules! kernel {
                    ($i:expr) => {{
                        let i = $i;
                        let m = me[i];
                        let conv = q
                            * ((m + xp[i]) * (a0[i] + b0[i]) - (xm[i] + m) * (c0[i] + d0[i])
                                + (m + yp[i]) * (a1[i] + b1[i])
                                - (ym[i] + m) * (c1[i] + d1[i])
                                + (m + zp[i]) * (a2[i] + b2[i])
                                - (zm[i] + m) * (c2[i] + d2[i]));
                        let diff = xp[i] + xm[i] + yp[i] + ym[i] + zp[i] + zm[i] - 6.0 * m;
                        let rf = 0.5 * (rc[i] + rm[i]);
                        let hv = -conv + (lap * diff + (rf - t.rho) * grav + osc + f[i]) / rf
                            - lap_imp * diff;
                        (hv, conv)
                    }};
                }
                let out = &mut hp[lo..lo + len];
                if conv_weight != 0.0 {
                    let acc = &mut ap[lo..lo + len];
                    for i in 0..len {
                        let (hv, conv) = kernel!(i);
                        out[i] = hv;
                        acc[i] += conv_weight * conv;
                    }
                } else {
                    for i in 0..len {
                        out[i] = kernel!(i).0;
                    }
                }
            }
        },
    );
}

/// The `len` entries of `a` from flat index `start`.
#[inline(always)]
pub(crate) fn row(a: &[f64], start: isize, len: usize) -> &[f64] {
    let st = start as usize;
    &a[st..st + len]
}

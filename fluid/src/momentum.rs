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

/// Optional work fused into the right-hand-side pass (each face is finished while its
/// stencil is in cache; the arithmetic is that of the separate passes, in the same order).
pub struct Fused<'a> {
    /// ν_t at cell centres (ghosts filled): adds the SGS stress divergence to H, as
    /// [`crate::sgs::add_stress_divergence`] does.
    pub nu_t: Option<&'a [f64]>,
    /// Explicit predictor: writes u* = u + a·H + b·H_prev (or u + a·H when b = 0) into
    /// `out` at every unknown face; `(a, b, H_prev, out)`.
    pub predictor: Option<(f64, f64, &'a FaceField, &'a mut FaceField)>,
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
    rhs_fused(
        g,
        b,
        vel,
        rho,
        force,
        terms,
        h,
        accel,
        conv_weight,
        Fused { nu_t: None, predictor: None },
    );
}

/// [`rhs`] with the SGS stress and/or the explicit predictor of [`Fused`] in the same pass.
pub fn rhs_fused(
    g: &Grid,
    b: &Boundaries,
    vel: &FaceField,
    rho: &[f64],
    force: &FaceField,
    terms: RhsTerms,
    h: &mut FaceField,
    accel: &mut FaceField,
    conv_weight: f64,
    fused: Fused<'_>,
) {
    let s = g.strides();
    let chunk = s[2];
    let rows = g.padded()[1];
    let nu_t = fused.nu_t;
    let kernel = |c| (face_ranges(g, b, c), &force.c[c]);
    let (r0, f0) = kernel(0);
    let (r1, f1) = kernel(1);
    let (r2, f2) = kernel(2);
    let k0 = Kernel::<0> { g: *g, r: r0, vel, rho, force: f0, t: terms, conv_weight, nu_t };
    let k1 = Kernel::<1> { g: *g, r: r1, vel, rho, force: f1, t: terms, conv_weight, nu_t };
    let k2 = Kernel::<2> { g: *g, r: r2, vel, rho, force: f2, t: terms, conv_weight, nu_t };
    let [h0, h1, h2] = &mut h.c;
    let [a0, a1, a2] = &mut accel.c;
    // One pass over the z-planes; per row the three components in turn, so that the velocity
    // rows they share are read from memory once.
    let planes =
        h0.par_chunks_mut(chunk).zip(h1.par_chunks_mut(chunk)).zip(h2.par_chunks_mut(chunk)).zip(
            a0.par_chunks_mut(chunk).zip(a1.par_chunks_mut(chunk)).zip(a2.par_chunks_mut(chunk)),
        );
    match fused.predictor {
        None => planes.enumerate().for_each(|(kp, (((h0, h1), h2), ((a0, a1), a2)))| {
            for jp in 0..rows {
                k0.plane(kp, jp, h0, a0, None);
                k1.plane(kp, jp, h1, a1, None);
                k2.plane(kp, jp, h2, a2, None);
            }
        }),
        Some((pa, pb, hp, out)) => {
            let [o0, o1, o2] = &mut out.c;
            let outs = o0
                .par_chunks_mut(chunk)
                .zip(o1.par_chunks_mut(chunk))
                .zip(o2.par_chunks_mut(chunk));
            planes.zip(outs).enumerate().for_each(
                |(kp, ((((h0, h1), h2), ((a0, a1), a2)), ((o0, o1), o2)))| {
                    let len = h0.len();
                    let hq = |c: usize| &hp.c[c][kp * chunk..][..len];
                    for jp in 0..rows {
                        k0.plane(kp, jp, h0, a0, Some((pa, pb, hq(0), &mut *o0)));
                        k1.plane(kp, jp, h1, a1, Some((pa, pb, hq(1), &mut *o1)));
                        k2.plane(kp, jp, h2, a2, Some((pa, pb, hq(2), &mut *o2)));
                    }
                },
            );
        }
    }
}

/// Everything one component's pass reads.
struct Kernel<'a, const C: usize> {
    g: Grid,
    r: [(usize, usize); 3],
    vel: &'a FaceField,
    rho: &'a [f64],
    force: &'a [f64],
    t: RhsTerms,
    conv_weight: f64,
    nu_t: Option<&'a [f64]>,
}

impl<const C: usize> Kernel<'_, C> {
    /// Row `jp` of z-plane `kp` (padded indices; nothing outside the unknown faces): `hp`,
    /// `ap`, and the predictor's H_prev and output are that plane's chunks.
    fn plane(
        &self,
        kp: usize,
        jp: usize,
        hp: &mut [f64],
        ap: &mut [f64],
        pred: Option<(f64, f64, &[f64], &mut [f64])>,
    ) {
        let r = self.r;
        if kp < r[2].0 || kp >= r[2].1 || jp < r[1].0 || jp >= r[1].1 {
            return;
        }
        let acc = self.conv_weight != 0.0;
        match (self.nu_t.is_some(), acc, pred) {
            (false, false, None) => self.row::<false, false, 0>(kp, jp, hp, ap, None),
            (false, true, None) => self.row::<false, true, 0>(kp, jp, hp, ap, None),
            (true, false, None) => self.row::<true, false, 0>(kp, jp, hp, ap, None),
            (true, true, None) => self.row::<true, true, 0>(kp, jp, hp, ap, None),
            (sgs, acc, Some(p)) => match (sgs, acc, p.1 == 0.0) {
                (false, false, true) => self.row::<false, false, 1>(kp, jp, hp, ap, Some(p)),
                (false, true, true) => self.row::<false, true, 1>(kp, jp, hp, ap, Some(p)),
                (true, false, true) => self.row::<true, false, 1>(kp, jp, hp, ap, Some(p)),
                (true, true, true) => self.row::<true, true, 1>(kp, jp, hp, ap, Some(p)),
                (false, false, false) => self.row::<false, false, 2>(kp, jp, hp, ap, Some(p)),
                (false, true, false) => self.row::<false, true, 2>(kp, jp, hp, ap, Some(p)),
                (true, false, false) => self.row::<true, false, 2>(kp, jp, hp, ap, Some(p)),
                (true, true, false) => self.row::<true, true, 2>(kp, jp, hp, ap, Some(p)),
            },
        }
    }

    /// One row. `SGS`: add the SGS stress; `ACC`: add the weighted convection to
    /// the acceleration; `PRED`: 0 no predictor, 1 u + a·H, 2 u + (a·H + b·H_prev).
    #[inline(always)]
    fn row<const SGS: bool, const ACC: bool, const PRED: u8>(
        &self,
        kp: usize,
        jp: usize,
        hp: &mut [f64],
        ap: &mut [f64],
        mut pred: Option<(f64, f64, &[f64], &mut [f64])>,
    ) {
        let (g, r, t, vel) = (&self.g, self.r, self.t, self.vel);
        let s = g.strides();
        let oc = s[C];
        let q = 0.25 / g.dx_m;
        let lap = t.mu / (g.dx_m * g.dx_m);
        let lap_imp = t.nu_implicit / (g.dx_m * g.dx_m);
        let inv2 = 1.0 / (g.dx_m * g.dx_m);
        let uc = &vel.c[C];
        let osc = if C == 0 { t.oscillatory_n_m3 } else { 0.0 };
        let grav = t.gravity[C];
        let len = r[0].1 - r[0].0;
        let [u0, u1, u2] = [&vel.c[0][..], &vel.c[1][..], &vel.c[2][..]];
        let (o0, o1, o2) = (s[0] as isize, s[1] as isize, s[2] as isize);
        let oci = oc as isize;
        let (rho, force) = (self.rho, self.force);
        let nu = self.nu_t.unwrap_or(&[]);
        let conv_weight = self.conv_weight;
        let pk = kp * s[2];
        {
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
            // SGS: ν_t at the face's two cells and, per other direction d (ascending), at the
            // two cells across +d and −d; the velocity rows are those of the convection.
            let (pl, mi) = ([xp, yp, zp], [xm, ym, zm]);
            let (ta, tb, tc, td) = ([a0, a1, a2], [b0, b1, b2], [c0, c1, c2], [d0, d1, d2]);
            let (dd0, dd1) = match C {
                0 => (1, 2),
                1 => (0, 2),
                _ => (0, 1),
            };
            let od = [s[dd0] as isize, s[dd1] as isize];
            let nrow = |off| if SGS { sl(nu, off) } else { &[][..] };
            let (nc, nm) = (nrow(0), nrow(-oci));
            let (np0, npm0, nmo0, nmom0) =
                (nrow(od[0]), nrow(od[0] - oci), nrow(-od[0]), nrow(-od[0] - oci));
            let (np1, npm1, nmo1, nmom1) =
                (nrow(od[1]), nrow(od[1] - oci), nrow(-od[1]), nrow(-od[1] - oci));
            let out = &mut hp[lo..lo + len];
            let accr = &mut ap[lo..lo + len];
            let (pa, pb, hq, uo) = if PRED != 0 {
                let (pa, pb, hq, uo) = pred.as_mut().expect("PRED != 0 comes with a predictor");
                (*pa, *pb, &hq[lo..lo + len], &mut uo[lo..lo + len])
            } else {
                (0.0, 0.0, &[][..], &mut [][..])
            };
            for i in 0..len {
                let m = me[i];
                let conv = q
                    * ((m + xp[i]) * (a0[i] + b0[i]) - (xm[i] + m) * (c0[i] + d0[i])
                        + (m + yp[i]) * (a1[i] + b1[i])
                        - (ym[i] + m) * (c1[i] + d1[i])
                        + (m + zp[i]) * (a2[i] + b2[i])
                        - (zm[i] + m) * (c2[i] + d2[i]));
                let diff = xp[i] + xm[i] + yp[i] + ym[i] + zp[i] + zm[i] - 6.0 * m;
                let rf = 0.5 * (rc[i] + rm[i]);
                let mut hv =
                    -conv + (lap * diff + (rf - t.rho) * grav + osc + f[i]) / rf - lap_imp * diff;
                if SGS {
                    let mut a = 2.0 * nc[i] * (pl[C][i] - m) - 2.0 * nm[i] * (m - mi[C][i]);
                    for (e, d) in [(0, dd0), (1, dd1)] {
                        let (np, npm, nmo, nmom) = if e == 0 {
                            (np0, npm0, nmo0, nmom0)
                        } else {
                            (np1, npm1, nmo1, nmom1)
                        };
                        let nu_p = 0.25 * (nc[i] + nm[i] + np[i] + npm[i]);
                        let tp = (pl[d][i] - m) + (ta[d][i] - tb[d][i]);
                        let nu_m = 0.25 * (nc[i] + nm[i] + nmo[i] + nmom[i]);
                        let tm = (m - mi[d][i]) + (tc[d][i] - td[d][i]);
                        a += nu_p * tp - nu_m * tm;
                    }
                    hv += a * inv2;
                }
                out[i] = hv;
                if ACC {
                    accr[i] += conv_weight * conv;
                }
                if PRED == 1 {
                    uo[i] = m + pa * hv;
                } else if PRED == 2 {
                    uo[i] = m + (pa * hv + pb * hq[i]);
                }
            }
        }
    }
}

/// The `len` entries of `a` from flat index `start`.
#[inline(always)]
pub(crate) fn row(a: &[f64], start: isize, len: usize) -> &[f64] {
    let st = start as usize;
    &a[st..st + len]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{bc, sgs};

    fn pseudo(i: usize) -> f64 {
        let x = (i as u64).wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    /// The fused pass (SGS stress and predictor in the right-hand-side pass) gives bitwise the
    /// values of the separate passes: H, then H += SGS stress, then u* = u + a·H + b·H_prev.
    #[test]
    fn fused_pass_equals_separate_passes_bitwise() {
        for bnd in [Boundaries::sheet_flow(), Boundaries::closed_box(), Boundaries::periodic()] {
            let g = Grid::new([9, 7, 6], 0.01, [0.0; 3]).expect("valid grid");
            let n = g.len();
            let mut vel = FaceField::zeros(&g);
            let mut force = FaceField::zeros(&g);
            let mut hp = FaceField::zeros(&g);
            for c in 0..3 {
                vel.c[c] = (0..n).map(|i| pseudo(i + 1000 * c)).collect();
                force.c[c] = (0..n).map(|i| 10.0 * pseudo(i + 5000 + 1000 * c)).collect();
                hp.c[c] = (0..n).map(|i| pseudo(i + 9000 + 1000 * c)).collect();
                bc::fill_velocity(&g, &bnd, c, &mut vel.c[c]);
            }
            let mut rho: Vec<f64> = (0..n).map(|i| 1000.0 + 300.0 * pseudo(i + 77).abs()).collect();
            bc::fill_scalar(&g, &bnd, &mut rho);
            let mut nu: Vec<f64> = (0..n).map(|i| 1e-4 * pseudo(i + 99).abs()).collect();
            bc::fill_scalar(&g, &bnd, &mut nu);
            let t = RhsTerms {
                rho: 1000.0,
                mu: 1e-3,
                gravity: [0.0, -9.81, 0.0],
                oscillatory_n_m3: 3.0,
                nu_implicit: 0.0,
            };
            for (a, b, w) in [(0.1, 0.0, 0.25), (0.2, -0.05, 0.0)] {
                let (mut h1, mut acc1) = (FaceField::zeros(&g), FaceField::zeros(&g));
                rhs(&g, &bnd, &vel, &rho, &force, t, &mut h1, &mut acc1, w);
                sgs::add_stress_divergence(&g, &bnd, &vel, &nu, &mut h1);
                let mut u1 = vel.clone();
                for c in 0..3 {
                    for i in 0..n {
                        if b == 0.0 {
                            u1.c[c][i] += a * h1.c[c][i];
                        } else {
                            u1.c[c][i] += a * h1.c[c][i] + b * hp.c[c][i];
                        }
                    }
                }
                let (mut h2, mut acc2) = (FaceField::zeros(&g), FaceField::zeros(&g));
                let mut u2 = vel.clone();
                let predictor = Some((a, b, &hp, &mut u2));
                let fused = Fused { nu_t: Some(&nu), predictor };
                rhs_fused(&g, &bnd, &vel, &rho, &force, t, &mut h2, &mut acc2, w, fused);
                for c in 0..3 {
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&h1.c[c]), bits(&h2.c[c]), "H component {c}, {bnd:?}");
                    assert_eq!(bits(&acc1.c[c]), bits(&acc2.c[c]), "accel {c}, {bnd:?}");
                    // Unknown faces carry u*; the others keep the input (the solver refills them).
                    let r = crate::ops::face_ranges(&g, &bnd, c);
                    let s = g.strides();
                    for kp in r[2].0..r[2].1 {
                        for jp in r[1].0..r[1].1 {
                            for ip in r[0].0..r[0].1 {
                                let id = ip + jp * s[1] + kp * s[2];
                                assert_eq!(u1.c[c][id].to_bits(), u2.c[c][id].to_bits());
                            }
                        }
                    }
                }
            }
        }
    }
}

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
    let uc = &vel.c[C];
    let osc = if C == 0 { t.oscillatory_n_m3 } else { 0.0 };
    let grav = t.gravity[C];
    h.par_chunks_mut(s[2]).zip(accel.par_chunks_mut(s[2])).enumerate().for_each(
        |(kp, (hp, ap))| {
            if kp < r[2].0 || kp >= r[2].1 {
                return;
            }
            let pk = kp * s[2];
            for jp in r[1].0..r[1].1 {
                let l0 = jp * s[1];
                for ip in r[0].0..r[0].1 {
                    let id = pk + l0 + ip;
                    let me = uc[id];
                    let mut conv = 0.0;
                    let mut diff = -6.0 * me;
                    for d in 0..3 {
                        let od = s[d];
                        let ud = &vel.c[d];
                        let up = uc[id + od];
                        let um = uc[id - od];
                        let fp = (me + up) * (ud[id + od] + ud[id + od - oc]);
                        let fm = (um + me) * (ud[id] + ud[id - oc]);
                        conv += fp - fm;
                        diff += up + um;
                    }
                    conv *= q;
                    let rf = 0.5 * (rho[id] + rho[id - oc]);
                    let inv_rf = 1.0 / rf;
                    hp[l0 + ip] = -conv
                        + inv_rf * (lap * diff + (rf - t.rho) * grav + osc + force[id]);
                    if conv_weight != 0.0 {
                        ap[l0 + ip] += conv_weight * conv;
                    }
                }
            }
        },
    );
}

//! Crank–Nicolson molecular viscosity: per RK stage, (I − c∇²)Δu = Δt(γH + ζH_prev) + 2c∇²u
//! with c = α_sΔtν/2, solved per velocity component by the direct Helmholtz solver with that
//! component's ghost rules (periodic / anti-mirror / mirror / wall-normal Dirichlet).
//!
//! ν is the pure fluid's kinematic viscosity; with a non-uniform ρ̄ the remainder
//! (μ/ρ̄_face − ν)∇²u stays explicit in H (see [`crate::momentum`]). The SGS stress is always
//! explicit.

use rayon::prelude::*;

use crate::grid::{Axis, Boundaries, Grid};
use crate::poisson::PoissonSolver;
use crate::state::FaceField;

/// One Helmholtz solver per velocity component.
pub struct ImplicitViscosity {
    solvers: [PoissonSolver; 3],
}

impl ImplicitViscosity {
    /// Plans the three component solvers.
    pub fn new(g: &Grid, b: &Boundaries) -> Self {
        Self {
            solvers: [
                PoissonSolver::for_velocity(g, b, 0),
                PoissonSolver::for_velocity(g, b, 1),
                PoissonSolver::for_velocity(g, b, 2),
            ],
        }
    }

    /// u += Δu with (I − c∇²)Δu = a·H + b·H_prev + 2c∇²u at every unknown face
    /// (c = α_sΔtν/2 in m², a = γ_sΔt, b = ζ_sΔt). Velocity ghosts must be filled.
    pub fn predictor(
        &mut self,
        g: &Grid,
        bnd: &Boundaries,
        vel: &mut FaceField,
        h: &FaceField,
        h_prev: &FaceField,
        a: f64,
        b: f64,
        c: f64,
    ) {
        let s = g.strides();
        let [nx, _, nz] = g.n;
        let inv2 = 1.0 / (g.dx_m * g.dx_m);
        for comp in 0..3 {
            let wall_normal = !bnd.is_periodic(Axis::ALL[comp]);
            let solver = &mut self.solvers[comp];
            let u = &vel.c[comp];
            let (hc, hp) = (&h.c[comp], &h_prev.c[comp]);
            // (∇² − 1/c)Δu = −rhs/c, written in the solver's B layout [j][k][i].
            let f = -1.0 / c;
            solver.rhs_mut().par_chunks_mut(nx * nz).enumerate().for_each(|(j, plane)| {
                for k in 0..nz {
                    let out = &mut plane[k * nx..][..nx];
                    let o = g.index(0, j, k);
                    for i in 0..nx {
                        let id = o + i;
                        let lap: f64 =
                            s.iter().map(|&d| u[id + d] + u[id - d]).sum::<f64>() - 6.0 * u[id];
                        out[i] = f * (a * hc[id] + b * hp[id] + 2.0 * c * lap * inv2);
                    }
                    // Wall-normal faces on the low wall are not unknowns.
                    if wall_normal {
                        match comp {
                            0 => out[0] = 0.0,
                            1 if j == 0 => out.fill(0.0),
                            2 if k == 0 => out.fill(0.0),
                            _ => {}
                        }
                    }
                }
            });
            solver.solve_helmholtz(1.0 / c);
            let du = solver.solution();
            vel.c[comp].par_chunks_mut(s[2]).enumerate().for_each(|(kp, plane)| {
                if kp < 1 || kp > nz {
                    return;
                }
                let k = kp - 1;
                for j in 0..g.n[1] {
                    let src = &du[(j * nz + k) * nx..][..nx];
                    let o = 1 + (j + 1) * s[1];
                    for (d, v) in plane[o..o + nx].iter_mut().zip(src) {
                        *d += v;
                    }
                }
            });
        }
    }
}

//! Caller-owned fluid state and face-located vector fields, in the layout of [`crate::grid`].

use crate::grid::Grid;

/// A vector field with one component on each family of staggered faces (x-faces carry `x`,
/// y-faces `y`, z-faces `z`), each in the padded layout of [`crate::grid`].
#[derive(Debug, Clone, PartialEq)]
pub struct FaceField {
    /// Components on x-, y- and z-faces.
    pub c: [Vec<f64>; 3],
}

impl FaceField {
    /// A zero field on `grid`.
    pub fn zeros(grid: &Grid) -> Self {
        let n = grid.len();
        Self { c: [vec![0.0; n], vec![0.0; n], vec![0.0; n]] }
    }
    /// Sets every entry to 0.
    pub fn fill_zero(&mut self) {
        for c in &mut self.c {
            c.fill(0.0);
        }
    }
}

/// A body-force density on the faces (N/m³): F of eq. 2, set by the coupler before each step.
pub type ForceField = FaceField;

/// The state of the fluid, owned by the caller; the solver only reads and advances it.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidState {
    /// Face velocities ũ, m/s.
    pub velocity_m_s: FaceField,
    /// Pressure with the hydrostatic part of the pure fluid removed, at cell centres, Pa
    /// (from the last projection).
    pub pressure_pa: Vec<f64>,
    /// Pressure of the projection before the last one, Pa (Dodd–Ferrante extrapolation).
    pub pressure_prev_pa: Vec<f64>,
    /// Mixture density ρ̄ at cell centres, kg/m³ (eq. 4; set by the coupler).
    pub density_kg_m3: Vec<f64>,
    /// Time, s.
    pub t_s: f64,
    /// The Adams–Bashforth history ([`crate::Integrator::Ab2`] only): `None` for RK3 and
    /// Euler, and before the first AB2 step (which is a forward-Euler step and allocates it).
    pub ab2: Option<Ab2History>,
}

/// What an AB2 step needs of the previous one: its right-hand side, its convective term
/// (for the fluid acceleration Dũ/Dt) and its step size. Part of the state, so that a
/// checkpointed run resumes bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub struct Ab2History {
    /// Momentum right-hand side Hⁿ⁻¹ of the previous step, m/s².
    pub rhs_m_s2: FaceField,
    /// Convective term C(uⁿ⁻¹) of the previous step, m/s².
    pub convection_m_s2: FaceField,
    /// Size of the previous step, s.
    pub dt_s: f64,
}

impl FluidState {
    /// Fluid at rest, uniform density `density_kg_m3`, t = 0.
    pub fn at_rest(grid: &Grid, density_kg_m3: f64) -> Self {
        let n = grid.len();
        Self {
            velocity_m_s: FaceField::zeros(grid),
            pressure_pa: vec![0.0; n],
            pressure_prev_pa: vec![0.0; n],
            density_kg_m3: vec![density_kg_m3; n],
            t_s: 0.0,
            ab2: None,
        }
    }
}

impl FaceField {
    /// Sets every logical face `0..n` of each component to `f(component axis, face position)`;
    /// wall faces are reset to 0 by the solver.
    pub fn set_from(&mut self, grid: &Grid, f: impl Fn(crate::Axis, [f64; 3]) -> f64) {
        for a in crate::Axis::ALL {
            for k in 0..grid.n[2] {
                for j in 0..grid.n[1] {
                    for i in 0..grid.n[0] {
                        let id = grid.index(i, j, k);
                        self.c[a.index()][id] = f(a, grid.face_centre_m(a, i, j, k));
                    }
                }
            }
        }
    }
}

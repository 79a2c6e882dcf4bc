//! Per-step diagnostics: divergence, CFL, kinetic energy, pressure-solve effort, stage timings.

/// Wall time of the stages of one step, s.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageTimings {
    /// Ghost filling, eddy viscosity and SGS stress.
    pub sgs_s: f64,
    /// Momentum right-hand side and predictor update (incl. ghost filling).
    pub momentum_s: f64,
    /// Pressure projection: divergence, Poisson solve(s), velocity correction.
    pub pressure_s: f64,
    /// Of `pressure_s`, the time inside the direct Poisson solver (for the direct and
    /// Dodd–Ferrante projections this includes writing the right-hand side into the solver's
    /// planes — the divergence, or a copy — which is fused into its first pass).
    pub poisson_s: f64,
    /// End-of-step diagnostics and acceleration.
    pub diagnostics_s: f64,
    /// The whole step.
    pub total_s: f64,
}

/// What one call of [`crate::FluidSolver::step`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepDiagnostics {
    /// Time after the step, s.
    pub t_s: f64,
    /// Step size used, s.
    pub dt_s: f64,
    /// Convective Courant number Δt·max_cells(|u|+|v|+|w|)/Δ after the step.
    pub cfl: f64,
    /// Viscous number Δt·ν_max/Δ² (molecular on the lightest cell plus max ν_t).
    pub viscous_number: f64,
    /// max |∇·u| over the cells after the step, 1/s.
    pub max_divergence_1_s: f64,
    /// max |∇·u|·Δ / max |u| (0 for fluid at rest).
    pub divergence_relative: f64,
    /// Largest face-velocity magnitude, m/s.
    pub max_velocity_m_s: f64,
    /// Kinetic energy Σ_faces ½ ρ̄_face u² Δ³, J (the quantity the convection conserves).
    pub kinetic_energy_j: f64,
    /// Whether ρ̄ was non-uniform (variable-density projection used).
    pub variable_density: bool,
    /// Direct Poisson solves (all projections of the step, incl. CG preconditioning).
    pub poisson_solves: usize,
    /// CG iterations summed over the projections (0 for direct / Dodd–Ferrante).
    pub cg_iterations: usize,
    /// Largest final CG relative residual ‖r‖/‖b‖ of the step (`None` without CG).
    pub cg_residual: Option<f64>,
    /// Largest eddy viscosity, m²/s (0 without SGS).
    pub max_eddy_viscosity_m2_s: f64,
    /// Timings.
    pub timings: StageTimings,
}

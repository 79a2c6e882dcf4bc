//! Physical and numerical parameters of the fluid solver, with SI units and defaults.

use crate::FluidError;

/// Smagorinsky subgrid model ν_t = (C_s Δ f_vD)² |S̃|, |S̃| = √(2 S_ij S_ij).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Smagorinsky {
    /// Smagorinsky constant C_s (dimensionless). Default 0.1 (channel-flow value; 0.17 is the
    /// isotropic-turbulence value).
    pub cs: f64,
    /// Van Driest damping f_vD = 1 − exp(−y⁺/A⁺), with y⁺ from the distance to the nearest
    /// no-slip wall normal to y and the plane-averaged wall shear of that wall. Default false.
    pub van_driest: bool,
    /// Van Driest constant A⁺, the damping length in wall units (dimensionless). Default 26
    /// (van Driest 1956, the smooth-wall value).
    pub van_driest_a_plus: f64,
}

impl Default for Smagorinsky {
    fn default() -> Self {
        Self { cs: 0.1, van_driest: false, van_driest_a_plus: 26.0 }
    }
}

/// Oscillatory forcing ρUΩcos(Ωt) along x: the free stream then moves as U sin(Ωt).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Oscillatory {
    /// Free-stream velocity amplitude U, m/s. Default 0.6.
    pub amplitude_m_s: f64,
    /// Period T = 2π/Ω, s. Default 5.0.
    pub period_s: f64,
}

impl Default for Oscillatory {
    fn default() -> Self {
        Self { amplitude_m_s: 0.6, period_s: 5.0 }
    }
}

/// Time integrator of the momentum equation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Integrator {
    /// Wray's low-storage third-order Runge–Kutta, a pressure projection per stage (3 per step).
    Rk3,
    /// Forward Euler with one projection per step. First order, and unstable for pure central
    /// convection without viscosity: for coupling-scheme checks (with it, overwriting the
    /// velocity by eq. 7 and adding eq. 8 as a source are the same thing), not production.
    Euler,
    /// Second-order Adams–Bashforth with variable Δt, one pressure projection per step:
    /// u* = uⁿ + Δt(β₀Hⁿ + β₁Hⁿ⁻¹), β₀ = 1 + r/2, β₁ = −r/2, r = Δtₙ/Δtₙ₋₁ (the first step,
    /// with no history, is forward Euler). With central convection it is weakly unstable
    /// unless viscosity damps the flow, so it needs `cfl ≤ 0.5` (0.2–0.3 for nearly inviscid
    /// flow) and `viscous_number ≤ 1/12` (the explicit diffusion). With
    /// [`ViscousTreatment::CrankNicolson`] it is the classic CN–AB2 scheme.
    Ab2,
}

impl Integrator {
    /// The scheme's name as scenes and benchmarks write it (`rk3`, `euler`, `ab2`).
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Rk3 => "rk3",
            Integrator::Euler => "euler",
            Integrator::Ab2 => "ab2",
        }
    }

    /// The viscous number Δt·ν/Δ² the solver's defaults use with this integrator, below its
    /// explicit-diffusion limit in 3-D: 0.15 for RK3 (limit 0.209) and Euler (1/6), 0.08 for
    /// AB2 (1/12, and 1/(6(1 + r)) with steps growing by r ≤ 1.05).
    pub fn viscous_number(self) -> f64 {
        match self {
            Integrator::Rk3 | Integrator::Euler => 0.15,
            Integrator::Ab2 => 0.08,
        }
    }

    /// Pressure projections per step (3 for RK3, 1 otherwise).
    pub fn projections_per_step(self) -> usize {
        match self {
            Integrator::Rk3 => 3,
            Integrator::Euler | Integrator::Ab2 => 1,
        }
    }
}

/// Treatment of the molecular viscous term (the SGS stress is always explicit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ViscousTreatment {
    /// Explicit, in the Runge–Kutta right-hand side; Δt limited by ν Δt/Δ² ≤ `viscous_number`.
    Explicit,
    /// Crank–Nicolson per RK stage, solved as a Helmholtz problem with the same transforms as
    /// the pressure (3 extra direct solves per stage); removes the molecular viscous limit
    /// (the SGS viscosity and, for non-uniform ρ̄, the remainder (μ/ρ̄ − ν)∇²u stay explicit).
    CrankNicolson,
}

/// Pressure solver.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum PressureSolver {
    /// Dodd & Ferrante (2014): one constant-coefficient direct solve per projection, with the
    /// variable-density remainder evaluated on the extrapolated pressure p̂ = 2pⁿ − pⁿ⁻¹.
    /// Divergence-free to round-off; the pressure carries an O(Δt) splitting error.
    DoddFerrante,
    /// Conjugate gradient on ∇·(ρ̄⁻¹∇p) = ∇·u*/Δt, preconditioned by the direct
    /// constant-coefficient solver; stops when ‖r‖₂ ≤ `tolerance`·‖b‖₂ or after
    /// `max_iterations` (an error).
    Pcg {
        /// Relative residual tolerance (dimensionless). Typical 1e-10.
        tolerance: f64,
        /// Iteration limit; reaching it without convergence is [`FluidError::PressureNotConverged`].
        max_iterations: usize,
    },
}

/// All parameters of [`crate::FluidSolver`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FluidParams {
    /// Density ρ of the pure fluid (water), kg/m³. Default 1000.
    pub density_kg_m3: f64,
    /// Kinematic viscosity ν of the pure fluid, m²/s. Default 1.0e-6 (water, 20 °C).
    /// The dynamic viscosity μ = ρν is used in the mixture: the viscous term at a face is
    /// μ∇²u/ρ̄_face.
    pub kinematic_viscosity_m2_s: f64,
    /// Gravity vector, m/s². Default [0, −9.81, 0] (y is vertical).
    pub gravity_m_s2: [f64; 3],
    /// Subgrid model; `None` (default) = laminar/DNS, no SGS pass at all.
    pub smagorinsky: Option<Smagorinsky>,
    /// Oscillatory forcing along x; `None` (default) = off.
    pub oscillatory: Option<Oscillatory>,
    /// Time integrator. Default [`Integrator::Rk3`].
    pub integrator: Integrator,
    /// Molecular viscous treatment. Default [`ViscousTreatment::Explicit`].
    pub viscous: ViscousTreatment,
    /// Pressure solver for variable ρ̄ (a uniform ρ̄ always uses one direct solve).
    /// Default [`PressureSolver::DoddFerrante`].
    pub pressure_solver: PressureSolver,
    /// Convective limit: Δt·max(|u|+|v|+|w|)/Δ ≤ cfl (dimensionless). Default 0.8
    /// (RK3 with central differences is stable up to √3 ≈ 1.73).
    pub cfl: f64,
    /// Viscous limit: Δt·ν_max/Δ² ≤ viscous_number (dimensionless). Default 0.15
    /// (explicit RK3 in 3-D is stable to 2.51/12 ≈ 0.209; Euler to 1/6).
    pub viscous_number: f64,
    /// Upper bound on Δt from [`crate::FluidSolver::stable_dt`], s. Default +∞ (no cap).
    pub dt_max_s: f64,
    /// Worker threads of the solver's own rayon pool; 0 (default) = one per core, except for
    /// grids under 16 384 cells, which run on 1 thread (parallel overhead exceeds the work).
    /// Results are bitwise identical for any thread count.
    pub threads: usize,
}

impl Default for FluidParams {
    fn default() -> Self {
        Self {
            density_kg_m3: 1000.0,
            kinematic_viscosity_m2_s: 1.0e-6,
            gravity_m_s2: [0.0, -9.81, 0.0],
            smagorinsky: None,
            oscillatory: None,
            integrator: Integrator::Rk3,
            viscous: ViscousTreatment::Explicit,
            pressure_solver: PressureSolver::DoddFerrante,
            cfl: 0.8,
            viscous_number: Integrator::Rk3.viscous_number(),
            dt_max_s: f64::INFINITY,
            threads: 0,
        }
    }
}

fn bad(field: &str, value: f64, allowed: &str, reason: &str) -> FluidError {
    FluidError::InvalidParameter {
        field: field.into(),
        value: value.to_string(),
        allowed: allowed.into(),
        reason: reason.into(),
    }
}

impl FluidParams {
    /// Dynamic viscosity μ = ρν, Pa·s.
    pub fn dynamic_viscosity_pa_s(&self) -> f64 {
        self.density_kg_m3 * self.kinematic_viscosity_m2_s
    }

    /// Checks every field; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<(), FluidError> {
        let pos = |f: &str, v: f64, why: &str| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(bad(f, v, "finite and > 0", why)) }
        };
        pos("density_kg_m3", self.density_kg_m3, "fluid density")?;
        if !(self.kinematic_viscosity_m2_s.is_finite() && self.kinematic_viscosity_m2_s >= 0.0) {
            return Err(bad(
                "kinematic_viscosity_m2_s",
                self.kinematic_viscosity_m2_s,
                "finite and >= 0",
                "molecular viscosity",
            ));
        }
        for (a, g) in self.gravity_m_s2.iter().enumerate() {
            if !g.is_finite() {
                return Err(bad(&format!("gravity_m_s2[{a}]"), *g, "finite", "gravity vector"));
            }
        }
        if let Some(s) = self.smagorinsky
            && !(s.cs.is_finite() && s.cs >= 0.0 && s.cs <= 1.0)
        {
            return Err(bad("smagorinsky.cs", s.cs, "0 ..= 1", "typical values are 0.1–0.2"));
        }
        if let Some(s) = self.smagorinsky
            && s.van_driest
            && !(s.van_driest_a_plus.is_finite() && s.van_driest_a_plus > 0.0)
        {
            return Err(bad(
                "smagorinsky.van_driest_a_plus",
                s.van_driest_a_plus,
                "finite and > 0",
                "damping length in wall units, 26 for a smooth wall (van Driest 1956)",
            ));
        }
        if let Some(o) = self.oscillatory {
            if !o.amplitude_m_s.is_finite() {
                return Err(bad("oscillatory.amplitude_m_s", o.amplitude_m_s, "finite", "U"));
            }
            pos("oscillatory.period_s", o.period_s, "T = 2π/Ω")?;
        }
        if !(self.cfl.is_finite() && self.cfl > 0.0 && self.cfl <= 1.7) {
            return Err(bad("cfl", self.cfl, "(0, 1.7]", "RK3 + central convection: ≤ √3"));
        }
        if !(self.viscous_number.is_finite()
            && self.viscous_number > 0.0
            && self.viscous_number <= 0.2)
        {
            return Err(bad(
                "viscous_number",
                self.viscous_number,
                "(0, 0.2]",
                "explicit diffusion in 3-D: RK3 stable to 0.209, Euler to 0.167",
            ));
        }
        if self.integrator == Integrator::Ab2 {
            if self.cfl > 0.5 {
                return Err(bad(
                    "cfl",
                    self.cfl,
                    "(0, 0.5] with integrator Ab2",
                    "AB2 with central convection is only damped by viscosity: set cfl ≤ 0.5 \
                     (0.2–0.3 for nearly inviscid flow), or use Rk3",
                ));
            }
            if self.viscous_number > 1.0 / 12.0 {
                return Err(bad(
                    "viscous_number",
                    self.viscous_number,
                    "(0, 1/12] with integrator Ab2",
                    "explicit diffusion (the molecular term, or with Crank–Nicolson the SGS \
                     part) with AB2 in 3-D is stable to 1/12 ≈ 0.083: set viscous_number ≤ \
                     0.08, or use Rk3",
                ));
            }
        }
        if self.dt_max_s.is_nan() || self.dt_max_s <= 0.0 {
            return Err(bad("dt_max_s", self.dt_max_s, "> 0 (may be +inf)", "step cap"));
        }
        if let PressureSolver::Pcg { tolerance, max_iterations } = self.pressure_solver {
            if !(tolerance.is_finite() && tolerance > 0.0 && tolerance < 1.0) {
                return Err(bad("pressure_solver.tolerance", tolerance, "(0, 1)", "relative"));
            }
            if max_iterations == 0 {
                return Err(bad("pressure_solver.max_iterations", 0.0, ">= 1", "iterations"));
            }
        }
        Ok(())
    }
}

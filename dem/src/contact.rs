//! Contact laws: linear spring–dashpot (Cundall–Strack tangential history, Coulomb limit),
//! optional Hertz–Mindlin and rolling resistance, and the stable sub-step they imply.

use std::f64::consts::PI;

use crate::DemError;
use crate::error::check_param;

/// The normal force model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NormalModel {
    /// Linear spring: F_n = k_n δ − c_n v_n, tangential spring k_t.
    Hooke {
        /// Normal stiffness k_n, N/m.
        k_n_n_m: f64,
        /// Tangential stiffness k_t, N/m.
        k_t_n_m: f64,
    },
    /// Hertz–Mindlin (no-slip), the LIGGGHTS `hertz` form: k_n = 4/3 Y* √(R* δ),
    /// k_t = 8 G* √(R* δ), with Y* = Y / (2(1 − ν²)), G* = Y / (4(2 − ν)(1 + ν)) for
    /// identical materials.
    Hertz {
        /// Young's modulus Y, Pa.
        youngs_modulus_pa: f64,
        /// Poisson's ratio ν, dimensionless.
        poisson_ratio: f64,
        /// Impact speed used to estimate the contact time for the stable sub-step, m/s.
        reference_speed_m_s: f64,
    },
}

/// How dissipation is specified.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Damping {
    /// Absolute dashpot coefficients (LIGGGHTS `absolute_damping on`).
    Absolute {
        /// Normal damping c_n, N s/m.
        c_n_n_s_m: f64,
        /// Tangential damping c_t, N s/m.
        c_t_n_s_m: f64,
    },
    /// From the coefficient of restitution e: per pair, c_n = 2ζ√(m* k_n) with
    /// ζ = −ln e / √(π² + ln² e), and c_t = 2ζ√(m* k_t) (same damping ratio). For Hertz the
    /// LIGGGHTS form γ = 2√(5/6) ζ √(S m*) is used.
    Restitution {
        /// Coefficient of restitution e in (0, 1], dimensionless.
        e: f64,
    },
}

/// One contact law (particle–particle or particle–wall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactLaw {
    /// Normal (and tangential stiffness) model.
    pub normal: NormalModel,
    /// Dissipation.
    pub damping: Damping,
    /// Sliding friction coefficient μ (Coulomb limit |F_t| ≤ μ|F_n|), dimensionless.
    pub friction: f64,
    /// Rolling-resistance coefficient μ_r (constant directional torque
    /// |M_r| = μ_r R* |F_n|); 0 switches it off. Dimensionless.
    pub rolling_friction: f64,
}

impl Default for ContactLaw {
    /// The LIGGGHTS peer law of `peers/liggghts/`: k_n = 1000 N/m, k_t = 823.5 N/m,
    /// c_n = 0.08951 N s/m, c_t = 0.08123 N s/m, μ = 0.4, no rolling resistance.
    fn default() -> Self {
        Self::absolute(1000.0, 823.5, 0.08951, 0.08123, 0.4)
    }
}

/// The stable sub-step of a law for a particle set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StableStep {
    /// Normal contact duration of the stiffest pair, s.
    pub contact_time_s: f64,
    /// Period-based limit of the tangential (stick) oscillation, s (π/ω_t).
    pub tangential_time_s: f64,
    /// The stable sub-step min(t_c, t_t)/C, s.
    pub dt_s: f64,
}

impl ContactLaw {
    /// Linear law from absolute coefficients (k_n, k_t in N/m; c_n, c_t in N s/m; μ).
    pub fn absolute(k_n_n_m: f64, k_t_n_m: f64, c_n_n_s_m: f64, c_t_n_s_m: f64, mu: f64) -> Self {
        Self {
            normal: NormalModel::Hooke { k_n_n_m, k_t_n_m },
            damping: Damping::Absolute { c_n_n_s_m, c_t_n_s_m },
            friction: mu,
            rolling_friction: 0.0,
        }
    }

    /// Linear law from k_n (N/m), restitution e, friction μ and the ratio k_t/k_n.
    pub fn from_restitution(
        k_n_n_m: f64,
        e: f64,
        mu: f64,
        kt_over_kn: f64,
    ) -> Result<Self, DemError> {
        let law = Self {
            normal: NormalModel::Hooke { k_n_n_m, k_t_n_m: kt_over_kn * k_n_n_m },
            damping: Damping::Restitution { e },
            friction: mu,
            rolling_friction: 0.0,
        };
        law.validate("law")?;
        Ok(law)
    }

    /// Checks every field; `name` prefixes the field names in the error.
    pub fn validate(&self, name: &str) -> Result<(), DemError> {
        match self.normal {
            NormalModel::Hooke { k_n_n_m, k_t_n_m } => {
                check_param(
                    k_n_n_m > 0.0 && k_n_n_m.is_finite(),
                    &format!("{name}.k_n_n_m"),
                    k_n_n_m,
                    "> 0",
                    "the normal spring must repel",
                )?;
                check_param(
                    k_t_n_m >= 0.0 && k_t_n_m.is_finite(),
                    &format!("{name}.k_t_n_m"),
                    k_t_n_m,
                    ">= 0",
                    "a negative tangential spring is unstable",
                )?;
            }
            NormalModel::Hertz { youngs_modulus_pa, poisson_ratio, reference_speed_m_s } => {
                check_param(
                    youngs_modulus_pa > 0.0 && youngs_modulus_pa.is_finite(),
                    &format!("{name}.youngs_modulus_pa"),
                    youngs_modulus_pa,
                    "> 0",
                    "the normal spring must repel",
                )?;
                check_param(
                    poisson_ratio > -1.0 && poisson_ratio <= 0.5,
                    &format!("{name}.poisson_ratio"),
                    poisson_ratio,
                    "(-1, 0.5]",
                    "Poisson's ratio of an isotropic solid (at -1 the effective moduli are infinite)",
                )?;
                check_param(
                    reference_speed_m_s > 0.0,
                    &format!("{name}.reference_speed_m_s"),
                    reference_speed_m_s,
                    "> 0",
                    "the Hertz contact time depends on the impact speed",
                )?;
            }
        }
        match self.damping {
            Damping::Absolute { c_n_n_s_m, c_t_n_s_m } => {
                check_param(
                    c_n_n_s_m >= 0.0 && c_n_n_s_m.is_finite(),
                    &format!("{name}.c_n_n_s_m"),
                    c_n_n_s_m,
                    ">= 0",
                    "negative damping adds energy",
                )?;
                check_param(
                    c_t_n_s_m >= 0.0 && c_t_n_s_m.is_finite(),
                    &format!("{name}.c_t_n_s_m"),
                    c_t_n_s_m,
                    ">= 0",
                    "negative damping adds energy",
                )?;
            }
            Damping::Restitution { e } => {
                check_param(
                    e > 0.0 && e <= 1.0,
                    &format!("{name}.e"),
                    e,
                    "(0, 1]",
                    "restitution of a passive contact",
                )?;
            }
        }
        check_param(
            self.friction >= 0.0 && self.friction.is_finite(),
            &format!("{name}.friction"),
            self.friction,
            ">= 0",
            "Coulomb friction coefficient",
        )?;
        check_param(
            self.rolling_friction >= 0.0 && self.rolling_friction.is_finite(),
            &format!("{name}.rolling_friction"),
            self.rolling_friction,
            ">= 0",
            "rolling resistance coefficient",
        )?;
        Ok(())
    }

    /// Whether the normal spring is linear (Hooke), whose dashpot force jumps at δ = 0.
    #[inline(always)]
    pub fn is_linear(&self) -> bool {
        matches!(self.normal, NormalModel::Hooke { .. })
    }

    /// Whether the per-pair coefficients depend on the effective mass or radius.
    #[inline(always)]
    pub fn uses_pair_mass(&self) -> bool {
        !matches!(
            (self.normal, self.damping),
            (NormalModel::Hooke { .. }, Damping::Absolute { .. })
        )
    }

    /// Damping ratio ζ = −ln e / √(π² + ln² e) (0 for absolute damping).
    pub fn damping_ratio(&self) -> f64 {
        match self.damping {
            Damping::Restitution { e } => zeta_from_restitution(e),
            Damping::Absolute { .. } => 0.0,
        }
    }

    /// Normal contact time of a pair of effective mass m* (kg) and effective radius R* (m):
    /// t_c = π / √(k_n/m* − (c_n/2m*)²) for Hooke; 2.87 (m*²/(R* E*² v))^{1/5} for Hertz.
    /// Returns infinity for an over-damped contact.
    pub fn contact_time_s(&self, m_eff_kg: f64, r_eff_m: f64) -> f64 {
        match self.normal {
            NormalModel::Hooke { k_n_n_m, .. } => {
                let c_n = self.normal_damping(m_eff_kg, k_n_n_m);
                let w2 = k_n_n_m / m_eff_kg - (c_n / (2.0 * m_eff_kg)).powi(2);
                if w2 > 0.0 { PI / w2.sqrt() } else { f64::INFINITY }
            }
            NormalModel::Hertz { youngs_modulus_pa, poisson_ratio, reference_speed_m_s } => {
                let y_eff = youngs_modulus_pa / (2.0 * (1.0 - poisson_ratio * poisson_ratio));
                2.868
                    * (m_eff_kg * m_eff_kg / (r_eff_m * y_eff * y_eff * reference_speed_m_s))
                        .powf(0.2)
            }
        }
    }

    /// Normal dashpot coefficient for a pair of effective mass m* and normal stiffness k (N s/m).
    #[inline]
    pub fn normal_damping(&self, m_eff_kg: f64, k_n_n_m: f64) -> f64 {
        match self.damping {
            Damping::Absolute { c_n_n_s_m, .. } => c_n_n_s_m,
            Damping::Restitution { e } => {
                2.0 * zeta_from_restitution(e) * (m_eff_kg * k_n_n_m).sqrt()
            }
        }
    }

    /// Stable sub-step for pairs whose lightest member has mass `m_min_kg`, radius
    /// `r_min_m` and smallest principal moment `i_min_kg_m2`: Δt = min(t_c, t_t) / C.
    /// The tangential limit uses ω_t² = k_t (1/m*)(1 + m r²/I), the stick oscillation of two
    /// particles coupled by the tangential spring through translation and rotation.
    pub fn stable_step(
        &self,
        m_min_kg: f64,
        r_min_m: f64,
        i_min_kg_m2: f64,
        courant: f64,
    ) -> StableStep {
        let m_eff = 0.5 * m_min_kg;
        let r_eff = 0.5 * r_min_m;
        let t_c = self.contact_time_s(m_eff, r_eff);
        let k_t = match self.normal {
            NormalModel::Hooke { k_t_n_m, .. } => k_t_n_m,
            NormalModel::Hertz { youngs_modulus_pa, poisson_ratio, reference_speed_m_s } => {
                // Stiffness at the peak overlap of the reference impact.
                let y_eff = youngs_modulus_pa / (2.0 * (1.0 - poisson_ratio * poisson_ratio));
                let g_eff =
                    youngs_modulus_pa / (4.0 * (2.0 - poisson_ratio) * (1.0 + poisson_ratio));
                let delta = (15.0 * m_eff * reference_speed_m_s.powi(2)
                    / (16.0 * y_eff * r_eff.sqrt()))
                .powf(0.4);
                8.0 * g_eff * (r_eff * delta).sqrt()
            }
        };
        let t_t = if k_t > 0.0 && self.friction > 0.0 {
            let w2 = k_t / m_eff * (1.0 + m_min_kg * r_min_m * r_min_m / i_min_kg_m2);
            PI / w2.sqrt()
        } else {
            f64::INFINITY
        };
        let dt_s = t_c.min(t_t) / courant;
        StableStep { contact_time_s: t_c, tangential_time_s: t_t, dt_s }
    }
}

/// ζ = −ln e / √(π² + ln² e).
#[inline]
pub fn zeta_from_restitution(e: f64) -> f64 {
    let l = e.ln();
    -l / (PI * PI + l * l).sqrt()
}

/// Per-pair coefficients evaluated at the current overlap.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PairCoeffs {
    pub k_n: f64,
    pub k_t: f64,
    pub c_n: f64,
    pub c_t: f64,
}

impl ContactLaw {
    /// Stiffness and damping for overlap δ, effective mass m*, effective radius R*.
    #[inline(always)]
    pub(crate) fn coeffs(&self, delta: f64, m_eff: f64, r_eff: f64) -> PairCoeffs {
        match self.normal {
            NormalModel::Hooke { k_n_n_m, k_t_n_m } => {
                let (c_n, c_t) = match self.damping {
                    Damping::Absolute { c_n_n_s_m, c_t_n_s_m } => (c_n_n_s_m, c_t_n_s_m),
                    Damping::Restitution { e } => {
                        let z2 = 2.0 * zeta_from_restitution(e);
                        (z2 * (m_eff * k_n_n_m).sqrt(), z2 * (m_eff * k_t_n_m).sqrt())
                    }
                };
                PairCoeffs { k_n: k_n_n_m, k_t: k_t_n_m, c_n, c_t }
            }
            NormalModel::Hertz { youngs_modulus_pa, poisson_ratio, .. } => {
                let y_eff = youngs_modulus_pa / (2.0 * (1.0 - poisson_ratio * poisson_ratio));
                let g_eff =
                    youngs_modulus_pa / (4.0 * (2.0 - poisson_ratio) * (1.0 + poisson_ratio));
                let a = (r_eff * delta).sqrt();
                let s_n = 2.0 * y_eff * a;
                let s_t = 8.0 * g_eff * a;
                let (c_n, c_t) = match self.damping {
                    Damping::Absolute { c_n_n_s_m, c_t_n_s_m } => (c_n_n_s_m, c_t_n_s_m),
                    Damping::Restitution { e } => {
                        let b = 2.0 * (5.0f64 / 6.0).sqrt() * zeta_from_restitution(e);
                        (b * (s_n * m_eff).sqrt(), b * (s_t * m_eff).sqrt())
                    }
                };
                PairCoeffs { k_n: 2.0 / 3.0 * s_n, k_t: s_t, c_n, c_t }
            }
        }
    }
}

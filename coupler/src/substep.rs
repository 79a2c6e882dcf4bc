//! DEM sub-stepping: how many DEM sub-steps cover one fluid (coupling) step.
//!
//! n_sub = ceil(Δt_fluid / Δt_dem), Δt_dem the stable sub-step of the stiffest contact law
//! (reported by the DEM side: t_c / C, DESIGN §4). It is recomputed every coupling step from
//! the current fluid Δt, so it adapts when Δt changes. A user may ask for more sub-steps
//! (a smaller DEM step), never for fewer than the stable count.

use crate::CouplerError;

/// The user's sub-step request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SubstepRequest {
    /// Derive n_sub from the stiffness and the current Δt (default).
    #[default]
    Auto,
    /// Exactly this many sub-steps per coupling step (refused if below the stable count).
    Fixed(u32),
}

/// Relative slack on Δt/Δt_dem before rounding up, so that a ratio that is an integer up to
/// round-off (e.g. 3.0000000000000004) does not cost an extra sub-step.
const ROUND_OFF: f64 = 1e-12;

/// The stable number of sub-steps ceil(Δt_fluid / Δt_dem) (at least 1).
pub fn stable_count(dt_fluid_s: f64, dt_dem_stable_s: f64) -> Result<u32, CouplerError> {
    if !(dt_fluid_s.is_finite() && dt_fluid_s > 0.0) {
        return Err(CouplerError::InvalidInput {
            what: "fluid time step".into(),
            detail: format!("{dt_fluid_s} s is not a positive finite step"),
        });
    }
    if dt_dem_stable_s.is_nan() || dt_dem_stable_s <= 0.0 {
        return Err(CouplerError::InvalidInput {
            what: "DEM stable sub-step".into(),
            detail: format!(
                "{dt_dem_stable_s} s is not positive; check the contact stiffness and particle masses"
            ),
        });
    }
    if dt_dem_stable_s.is_infinite() {
        return Ok(1);
    }
    let ratio = dt_fluid_s / dt_dem_stable_s;
    let n = (ratio * (1.0 - ROUND_OFF)).ceil().max(1.0);
    if n > u32::MAX as f64 {
        return Err(CouplerError::InvalidInput {
            what: "DEM sub-steps".into(),
            detail: format!(
                "Δt_fluid {} s / Δt_dem {} s needs {n:.3e} sub-steps; lower the contact stiffness or the fluid Δt",
                crate::error::Num(dt_fluid_s),
                crate::error::Num(dt_dem_stable_s)
            ),
        });
    }
    Ok(n as u32)
}

/// The sub-step count to use this step: the stable count, or the request if it is not below it.
pub fn choose(
    dt_fluid_s: f64,
    dt_dem_stable_s: f64,
    request: SubstepRequest,
) -> Result<u32, CouplerError> {
    let stable = stable_count(dt_fluid_s, dt_dem_stable_s)?;
    match request {
        SubstepRequest::Auto => Ok(stable),
        SubstepRequest::Fixed(n) if n >= stable => Ok(n),
        SubstepRequest::Fixed(n) => Err(CouplerError::InvalidInput {
            what: "coupling.substeps".into(),
            detail: format!(
                "{n} sub-steps per fluid step of {dt_fluid_s:.6e} s give a DEM step of {:.6e} s, above the stable limit {dt_dem_stable_s:.6e} s of the stiffest contact; use at least {stable} (or 'auto')",
                dt_fluid_s / n as f64
            ),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn count_is_the_ceiling_and_adapts_with_dt() {
        assert_eq!(stable_count(1e-3, 1e-4).ok(), Some(10));
        assert_eq!(stable_count(1.05e-3, 1e-4).ok(), Some(11));
        assert_eq!(stable_count(0.5e-3, 1e-4).ok(), Some(5));
        assert_eq!(stable_count(1e-5, 1e-4).ok(), Some(1));
        // 0.3/0.1 is 2.9999999999999996 in f64: still 3, not 4.
        assert_eq!(stable_count(0.3, 0.1).ok(), Some(3));
        assert_eq!(stable_count(1e-3, f64::INFINITY).ok(), Some(1));
    }

    #[test]
    fn a_request_below_the_stable_count_is_refused_with_the_limit() {
        assert_eq!(choose(1e-3, 1e-4, SubstepRequest::Fixed(20)).ok(), Some(20));
        let e = choose(1e-3, 1e-4, SubstepRequest::Fixed(4))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("at least 10"), "{e}");
        assert!(choose(-1.0, 1e-4, SubstepRequest::Auto).is_err());
        assert!(choose(1e-3, 0.0, SubstepRequest::Auto).is_err());
    }
}

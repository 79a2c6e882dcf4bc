//! Verification `restitution`: normal sphere–sphere and sphere–wall impacts against the
//! linear spring–dashpot formulas (restitution e within 0.5 %, contact time within 1 %).
//!
//! Reference: for F_n = k_n δ − c_n δ̇ with c_n = 2ζ√(m* k_n), ζ = −ln e/√(π² + ln² e), the
//! contact lasts t_c = π/√(k_n/m* − (c_n/2m*)²) and the normal relative velocity is reversed
//! with factor e (exact solution of the damped oscillator, contact ending at δ = 0).
//! Sub-step Δt = min(t_c, t_t)/C with C = 50 (the crate's stable-step rule); the velocity
//! prediction of the dashpot makes the error second order in Δt (0.06 % at e = 0.3 here).

use std::time::Instant;

use dem::{ContactLaw, Dem, DemParams, Gravity, Particles, Vec3, Wall, World};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "restitution";

/// Result of one impact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impact {
    /// Measured restitution (outgoing over incoming normal relative speed).
    pub e: f64,
    /// Measured contact time (interpolated zero crossings of the overlap), s.
    pub t_contact_s: f64,
    /// Spring–dashpot contact time t_c, s.
    pub t_formula_s: f64,
}

/// One head-on impact; `wall` = sphere onto a plane, else two equal spheres.
fn impact(e: f64, wall: bool, courant: f64) -> Result<Impact, CouplerError> {
    impact_with(1000.0, e, wall, courant)
}

/// One head-on impact (radius 5 mm, 1318 kg/m³, 0.2 m/s) with normal stiffness
/// `k_n_n_m` (N/m), restitution `e` and sub-steps per contact time `courant` (C);
/// `wall` = sphere onto a plane, else two equal spheres.
pub fn impact_with(k_n_n_m: f64, e: f64, wall: bool, courant: f64) -> Result<Impact, CouplerError> {
    let (k_n, r, rho, v0) = (k_n_n_m, 0.005, 1318.0, 0.2);
    let law = ContactLaw::from_restitution(k_n, e, 0.0, 0.8)?;
    let mut world = World::new(
        Vec3::new(-0.1, -0.1, -0.1),
        Vec3::new(0.1, 0.1, 0.1),
        [false; 3],
        Gravity::Off,
    )?;
    let mut p = Particles::new();
    if wall {
        world = world.with_wall(Wall::new(
            "plane",
            Vec3::new(-0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
        )?);
        p.push_ball(0, 0, Vec3::new(r + 0.0007, 0.0, 0.0), r, rho)?;
        p.velocity_m_s[0] = Vec3::new(-v0, 0.0, 0.0);
    } else {
        p.push_ball(0, 0, Vec3::new(-r - 0.0007, 0.0, 0.0), r, rho)?;
        p.push_ball(1, 0, Vec3::new(r + 0.0007, 0.0, 0.0), r, rho)?;
        p.velocity_m_s[0] = Vec3::new(0.5 * v0, 0.0, 0.0);
        p.velocity_m_s[1] = Vec3::new(-0.5 * v0, 0.0, 0.0);
    }
    let mut dem = Dem::new(world, law, DemParams { courant, ..Default::default() })?;
    let m = p.mass_kg[0];
    let m_eff = if wall { m } else { 0.5 * m };
    let t_formula_s = law.contact_time_s(m_eff, r);
    let dt = dem.stable_step(&p).dt_s;
    let overlap = |p: &Particles| -> f64 {
        if wall { r - p.position_m[0].x } else { 2.0 * r - (p.position_m[1].x - p.position_m[0].x) }
    };
    let rel_v = |p: &Particles| -> f64 {
        if wall { -p.velocity_m_s[0].x } else { p.velocity_m_s[0].x - p.velocity_m_s[1].x }
    };
    let v_in = rel_v(&p);
    let (mut t, mut d_prev) = (0.0, overlap(&p));
    let (mut t_start, mut t_end) = (None, None);
    // Long enough for the approach (gap 0.7 mm per sphere at closing speed v0) and 20 contact
    // times; the loop ends two steps after the contact anyway.
    let t_max = 20.0 * t_formula_s + 2.0 * 0.0007 / v0;
    while t < t_max {
        dem.advance(&mut p, &[], &[], dt, 1)?;
        t += dt;
        let d = overlap(&p);
        // Linear interpolation of the zero crossings of the overlap.
        if d_prev <= 0.0 && d > 0.0 && t_start.is_none() {
            t_start = Some(t - dt * d / (d - d_prev));
        }
        if d_prev > 0.0 && d <= 0.0 && t_start.is_some() && t_end.is_none() {
            t_end = Some(t - dt * d / (d - d_prev));
        }
        d_prev = d;
        if t_end.is_some() && t > t_end.unwrap_or(0.0) + 2.0 * dt {
            break;
        }
    }
    let t_contact_s = match (t_start, t_end) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    Ok(Impact { e: -rel_v(&p) / v_in, t_contact_s, t_formula_s })
}

/// Runs the case (both sizes are cheap: Full adds C = 20 and C = 100 convergence rows).
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let mut out = Vec::new();
    let courants: &[f64] = match size {
        Size::Test => &[50.0],
        Size::Full => &[20.0, 50.0, 100.0],
    };
    for &c in courants {
        for wall in [false, true] {
            for e in [0.3, 0.6, 0.9] {
                let t0 = Instant::now();
                let r = impact(e, wall, c)?;
                let wall_s = t0.elapsed().as_secs_f64();
                let what = if wall { "sphere-wall" } else { "sphere-sphere" };
                // C = 20 is reported for the error-versus-cost table with the tolerance it meets.
                let (tol_e, tol_t) = if c < 50.0 { (0.02, 0.02) } else { (0.005, 0.01) };
                out.push(Check {
                    case: CASE.into(),
                    metric: format!("{what} e={e} restitution, C={c}"),
                    value: r.e,
                    reference: e,
                    tolerance: tol_e * e,
                    unit: "-".into(),
                    pass: (r.e - e).abs() <= tol_e * e,
                    wall_s,
                });
                out.push(Check {
                    case: CASE.into(),
                    metric: format!("{what} e={e} contact time, C={c}"),
                    value: r.t_contact_s,
                    reference: r.t_formula_s,
                    tolerance: tol_t * r.t_formula_s,
                    unit: "s".into(),
                    pass: (r.t_contact_s - r.t_formula_s).abs() <= tol_t * r.t_formula_s,
                    wall_s,
                });
            }
        }
    }
    Ok(out)
}

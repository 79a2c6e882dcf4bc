//! Verification `rolling`: a sphere launched sliding without spin on a frictional floor ends
//! rolling at 5/7 of its launch speed, at the time t* = 2v0/(7μg) of rigid-body theory.
//!
//! Reference: during sliding the friction μmg decelerates the centre (v = v0 − μgt) and spins
//! the sphere up (ω = 5μgt/(2R)); slip stops when v = ωR, at t* = 2v0/(7μg), with v = 5v0/7
//! (any textbook of rigid-body dynamics). The DEM floor contact (k_n = 1e5 N/m) sinks by
//! mg/k_n = 1.3e-7 m, which changes the lever arm by 1e-5 relative: negligible against the
//! 0.5 % (speed) and 1 % (time) tolerances.

use std::time::Instant;

use dem::{ContactLaw, Dem, DemParams, Gravity, Particles, Vec3, Wall, World};

use super::{Check, Size};
use crate::CouplerError;

const CASE: &str = "rolling";

/// Runs the case: Test one friction coefficient, Full three.
pub fn run(size: Size) -> Result<Vec<Check>, CouplerError> {
    let mus: &[f64] = match size {
        Size::Test => &[0.3],
        Size::Full => &[0.1, 0.3, 0.6],
    };
    let mut out = Vec::new();
    for &mu in mus {
        let t0 = Instant::now();
        let (r, rho, v0, g, k_n) = (0.005, 2500.0, 0.5, 9.81, 1.0e5);
        let law = ContactLaw::from_restitution(k_n, 0.5, mu, 2.0 / 7.0)?;
        let world = World::new(
            Vec3::new(-1.0, -0.1, -0.1),
            Vec3::new(1.0, 0.1, 0.1),
            [false; 3],
            Gravity::On { acceleration_m_s2: Vec3::new(0.0, -g, 0.0) },
        )?
        .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0))?);
        let mut p = Particles::new();
        p.push_ball(0, 0, Vec3::zeros(), r, rho)?;
        let m = p.mass_kg[0];
        p.position_m[0] = Vec3::new(0.0, r - m * g / k_n, 0.0); // resting at equilibrium overlap
        p.velocity_m_s[0] = Vec3::new(v0, 0.0, 0.0);
        let mut dem = Dem::new(world, law, DemParams { courant: 50.0, ..Default::default() })?;
        let dt = dem.stable_step(&p).dt_s;
        let t_star = 2.0 * v0 / (7.0 * mu * g);
        let slip = |p: &Particles| -> f64 {
            let lever = Vec3::new(0.0, -p.position_m[0].y, 0.0);
            (p.velocity_m_s[0] + p.omega_rad_s[0].cross(&lever)).x
        };
        let (mut t, mut s_prev) = (0.0, slip(&p));
        let mut t_stick = f64::NAN;
        while t < 3.0 * t_star {
            dem.advance(&mut p, &[], &[], dt, 1)?;
            t += dt;
            let s = slip(&p);
            if t_stick.is_nan() && s_prev > 0.0 && s <= 0.0 {
                t_stick = t - dt * s / (s - s_prev);
            }
            s_prev = s;
        }
        let v_end = p.velocity_m_s[0].x;
        let wall_s = t0.elapsed().as_secs_f64();
        let v_ref = 5.0 / 7.0 * v0;
        out.push(Check {
            case: CASE.into(),
            metric: format!("final speed, mu={mu}"),
            value: v_end,
            reference: v_ref,
            tolerance: 0.005 * v_ref,
            unit: "m/s".into(),
            pass: (v_end - v_ref).abs() <= 0.005 * v_ref,
            wall_s,
        });
        out.push(Check {
            case: CASE.into(),
            metric: format!("time slip stops, mu={mu}"),
            value: t_stick,
            reference: t_star,
            tolerance: 0.01 * t_star,
            unit: "s".into(),
            pass: (t_stick - t_star).abs() <= 0.01 * t_star,
            wall_s,
        });
        let w_ref = v_end / (r - m * g / k_n);
        let w_end = -p.omega_rad_s[0].z;
        out.push(Check {
            case: CASE.into(),
            metric: format!("final spin against v/R (rolling without slip), mu={mu}"),
            value: w_end,
            reference: w_ref,
            tolerance: 0.005 * w_ref,
            unit: "rad/s".into(),
            pass: (w_end - w_ref).abs() <= 0.005 * w_ref,
            wall_s,
        });
    }
    Ok(out)
}

//! Quantities derived from a scene's numbers: oscillation amplitude from a Shields number,
//! terminal settling speed, the viscous step limit, and volume-weighted particle means.
//! (Contact times and the stable DEM step come from the `dem` crate itself.)

use std::f64::consts::PI;

/// A sphere, as the estimates need it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Diameter, m.
    pub diameter_m: f64,
    /// Density, kg/m³.
    pub density_kg_m3: f64,
}

impl Sphere {
    /// Volume, m³.
    pub fn volume_m3(&self) -> f64 {
        PI / 6.0 * self.diameter_m.powi(3)
    }
    /// Mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.density_kg_m3 * self.volume_m3()
    }
}

/// Volume-weighted mean diameter d_m = Σ V_i d_i / Σ V_i and volume-weighted mean density,
/// over (sphere, count) pairs. `None` when there are no particles.
pub fn volume_weighted_means(spheres: &[(Sphere, u64)]) -> Option<(f64, f64)> {
    let mut v = 0.0;
    let mut vd = 0.0;
    let mut vr = 0.0;
    for (s, n) in spheres {
        let vol = s.volume_m3() * *n as f64;
        v += vol;
        vd += vol * s.diameter_m;
        vr += vol * s.density_kg_m3;
    }
    (v > 0.0).then(|| (vd / v, vr / v))
}

/// The oscillatory flow derived from a peak Shields number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShieldsDerivation {
    /// Peak Shields number θ.
    pub shields_number: f64,
    /// Volume-weighted mean diameter d_m, m.
    pub mean_diameter_m: f64,
    /// Specific gravity σ = ρ_p/ρ (volume-weighted mean ρ_p).
    pub specific_gravity: f64,
    /// Peak friction velocity u* = √(θ (σ−1) g d_m), m/s.
    pub friction_velocity_m_s: f64,
    /// Swart's wave friction factor f_w at the solution.
    pub friction_factor: f64,
    /// Free-stream velocity amplitude U, m/s.
    pub velocity_amplitude_m_s: f64,
    /// Orbital excursion A = U/Ω, m.
    pub excursion_m: f64,
    /// Fixed-point iterations used.
    pub iterations: u32,
}

/// Swart's (1974) wave friction factor f_w = exp(5.213 (k_s/A)^0.194 − 5.977), capped at 0.3
/// (the cap is Swart's value for k_s/A ≥ 0.63, where the formula leaves its range).
pub fn swart_friction_factor(roughness_m: f64, excursion_m: f64) -> f64 {
    (5.213 * (roughness_m / excursion_m).powf(0.194) - 5.977).exp().min(0.3)
}

/// Free-stream amplitude U of an oscillatory flow of angular frequency Ω whose peak Shields
/// number on the diameter `mean_diameter_m` is θ:
/// θ = u*²/((σ−1) g d_m) gives u*; u* = √(f_w/2)·U with Swart's f_w(k_s/A), k_s = 2.5 d_m,
/// A = U/Ω, solved for U by the fixed-point iteration U ← u* √(2/f_w(U/Ω)) from f_w = 0.05.
/// The iteration contracts: |d ln U_new / d ln U| = 0.5·5.213·0.194·(k_s/A)^0.194 < 0.51 for
/// k_s/A < 1 (and 0 where the cap holds). `None` when the inputs make no sense (σ ≤ 1, …).
pub fn amplitude_from_shields(
    shields_number: f64,
    mean_diameter_m: f64,
    specific_gravity: f64,
    gravity_m_s2: f64,
    omega_rad_s: f64,
) -> Option<ShieldsDerivation> {
    let ok = |x: f64| x.is_finite() && x > 0.0;
    if !(ok(shields_number)
        && ok(mean_diameter_m)
        && ok(specific_gravity - 1.0)
        && ok(gravity_m_s2)
        && ok(omega_rad_s))
    {
        return None;
    }
    let u_star =
        (shields_number * (specific_gravity - 1.0) * gravity_m_s2 * mean_diameter_m).sqrt();
    let ks = 2.5 * mean_diameter_m;
    let mut fw: f64 = 0.05;
    let mut u = u_star * (2.0 / fw).sqrt();
    for it in 1..=200 {
        fw = swart_friction_factor(ks, u / omega_rad_s);
        let next = u_star * (2.0 / fw).sqrt();
        let change = (next - u).abs() / next;
        u = next;
        if change < 1e-13 {
            return Some(ShieldsDerivation {
                shields_number,
                mean_diameter_m,
                specific_gravity,
                friction_velocity_m_s: u_star,
                friction_factor: fw,
                velocity_amplitude_m_s: u,
                excursion_m: u / omega_rad_s,
                iterations: it,
            });
        }
    }
    None
}

/// Terminal settling speed of a sphere in a fluid, from the drag law of Schiller & Naumann
/// (C_d = 24/Re (1 + 0.15 Re^0.687), Re < 1000; 0.44 above), by fixed-point iteration from
/// Stokes' speed. Used only to estimate the fluid step of a settling scene.
pub fn terminal_speed_m_s(
    sphere: Sphere,
    fluid_density_kg_m3: f64,
    viscosity_pa_s: f64,
    gravity_m_s2: f64,
) -> f64 {
    let d = sphere.diameter_m;
    let drho = (sphere.density_kg_m3 - fluid_density_kg_m3).abs();
    let mut v = drho * gravity_m_s2 * d * d / (18.0 * viscosity_pa_s);
    for _ in 0..100 {
        let re = (fluid_density_kg_m3 * v * d / viscosity_pa_s).max(1e-12);
        let cd = if re < 1000.0 { 24.0 / re * (1.0 + 0.15 * re.powf(0.687)) } else { 0.44 };
        let next = (4.0 * drho * gravity_m_s2 * d / (3.0 * cd * fluid_density_kg_m3)).sqrt();
        if (next - v).abs() <= 1e-12 * next {
            return next;
        }
        v = 0.5 * (v + next);
    }
    v
}

/// Explicit viscous stability limit of a 3-D uniform grid, Δ²/(6ν), s.
pub fn viscous_limit_s(cell_size_m: f64, kinematic_viscosity_m2_s: f64) -> f64 {
    cell_size_m * cell_size_m / (6.0 * kinematic_viscosity_m2_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seed scene's numbers (DESIGN §2): θ = 0.27, d_m ≈ 0.99 cm, σ = 1.318, T = 5 s give
    /// u* ≈ 0.09 m/s, f_w ≈ 0.05, U ≈ 0.6 m/s, A ≈ 0.47 m; and the solution satisfies the
    /// defining equations to round-off.
    #[test]
    fn shields_derivation_reproduces_design_numbers_and_is_self_consistent() {
        let omega = 2.0 * PI / 5.0;
        let d = amplitude_from_shields(0.27, 0.0099, 1.318, 9.81, omega).expect("converges");
        assert!((d.friction_velocity_m_s - 0.0913).abs() < 5e-4, "{d:?}");
        assert!((d.friction_factor - 0.048).abs() < 3e-3, "{d:?}");
        assert!((d.velocity_amplitude_m_s - 0.59).abs() < 0.02, "{d:?}");
        assert!((d.excursion_m - 0.47).abs() < 0.02, "{d:?}");
        let fw = swart_friction_factor(2.5 * 0.0099, d.velocity_amplitude_m_s / omega);
        let u_star = (fw / 2.0).sqrt() * d.velocity_amplitude_m_s;
        let theta = u_star * u_star / ((1.318 - 1.0) * 9.81 * 0.0099);
        assert!((theta - 0.27).abs() < 1e-10, "θ back-computed = {theta}");
    }

    #[test]
    fn shields_derivation_refuses_light_particles() {
        assert!(amplitude_from_shields(0.27, 0.01, 0.9, 9.81, 1.0).is_none());
    }

    /// Stokes regime: the settling speed tends to Δρ g d²/(18μ) when Re ≪ 1 (Re ≈ 4e-3 here:
    /// the Schiller–Naumann correction is 0.4 %); at Re ≈ 0.5 the speed balances the drag law.
    #[test]
    fn terminal_speed_tends_to_stokes_and_balances_drag() {
        let s = Sphere { diameter_m: 2e-5, density_kg_m3: 2000.0 };
        let v = terminal_speed_m_s(s, 1000.0, 1e-3, 9.81);
        let stokes = 1000.0 * 9.81 * 4e-10 / 18e-3;
        assert!((v / stokes - 1.0).abs() < 0.01, "v = {v}, Stokes = {stokes}");
        let s = Sphere { diameter_m: 1e-4, density_kg_m3: 2000.0 };
        let v = terminal_speed_m_s(s, 1000.0, 1e-3, 9.81);
        let re = 1000.0 * v * 1e-4 / 1e-3;
        let drag = 3.0 * PI * 1e-3 * 1e-4 * v * (1.0 + 0.15 * re.powf(0.687));
        let weight = 1000.0 * 9.81 * s.volume_m3();
        assert!((drag / weight - 1.0).abs() < 1e-9, "drag {drag} vs submerged weight {weight}");
    }
}

//! Debug: sliding sphere.
use dem::*;
fn main() -> Result<(), DemError> {
    let (r, rho, v0, g, k_n, mu) = (0.005, 2500.0, 0.5, 9.81, 1.0e5, 0.3);
    let law = ContactLaw::from_restitution(k_n, 0.5, mu, 2.0 / 7.0)?;
    let world = World::new(Vec3::new(-1.0, -0.1, -0.1), Vec3::new(1.0, 0.1, 0.1), [false; 3], Gravity::On { acceleration_m_s2: Vec3::new(0.0, -g, 0.0) })?
        .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0))?);
    let mut p = Particles::new();
    p.push_ball(0, 0, Vec3::zeros(), r, rho)?;
    let m = p.mass_kg[0];
    p.position_m[0] = Vec3::new(0.0, r - m * g / k_n, 0.0);
    p.velocity_m_s[0] = Vec3::new(v0, 0.0, 0.0);
    let mut dem = Dem::new(world, law, DemParams { courant: 50.0, ..Default::default() })?;
    let dt = dem.stable_step(&p).dt_s;
    println!("dt {dt} m {m}");
    for k in 0..5000 {
        dem.advance(&mut p, &[], &[], dt, 1)?;
        if k % 250 == 0 {
            let f = p.contacts.force_n()[0];
            println!("t {:.5} v {:.6} w {:.4} y {:.4e} Fx {:.4e} Fy {:.4e} ratio {:.4}", (k + 1) as f64 * dt, p.velocity_m_s[0].x, p.omega_rad_s[0].z, p.position_m[0].y - r, f.x, f.y, f.x / f.y);
        }
    }
    Ok(())
}

//! Quick sanity run: worst restitution error over the impact phase, against C.
use dem::*;
fn main() -> Result<(), DemError> {
    for e in [0.3, 0.6, 0.9] {
        for c in [50.0, 100.0, 200.0, 400.0] {
            let mut worst: f64 = 0.0;
            for ph in 0..16 {
                let law = ContactLaw::from_restitution(1000.0, e, 0.0, 0.8)?;
                let world = World::new(Vec3::new(-1.0, -1.0, -1.0), Vec3::new(1.0, 1.0, 1.0), [false; 3], Gravity::Off)?
                    .with_wall(Wall::new("w", Vec3::zeros(), Vec3::new(1.0, 0.0, 0.0))?);
                let mut dem = Dem::new(world, law, DemParams { courant: c, ..Default::default() })?;
                let mut p = Particles::new();
                p.push_ball(0, 0, Vec3::new(0.0057, 0.0, 0.0), 0.005, 1318.0)?;
                p.velocity_m_s[0].x = -0.2;
                let st = dem.stable_step(&p);
                // shift the phase: first advance a fraction of a step
                dem.advance(&mut p, &[], &[], st.dt_s * (ph as f64 + 0.5) / 16.0, 1)?;
                let n = (0.02 / st.dt_s) as usize;
                dem.advance(&mut p, &[], &[], st.dt_s * n as f64, n)?;
                let em = p.velocity_m_s[0].x / 0.2;
                worst = worst.max((em / e - 1.0).abs());
            }
            println!("e {e} C {c}: worst rel err {worst:.2e}");
        }
    }
    Ok(())
}

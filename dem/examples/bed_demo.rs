//! Generates and settles a small seed-mixture bed, printing progress.
use dem::bed::*;
use dem::*;
fn main() -> Result<(), DemError> {
    let world = World::new(
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.05, 0.3, 0.05),
        [true, false, true],
        Gravity::earth_minus_y(),
    )?
    .with_wall(Wall::new("floor", Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0))?);
    let spec = BedSpec {
        classes: vec![
            SizeClass { diameter_m: 0.005, count: 770 / 4, density_kg_m3: 1318.0 },
            SizeClass { diameter_m: 0.010, count: 103 / 4, density_kg_m3: 1318.0 },
            SizeClass { diameter_m: 0.015, count: 27 / 4, density_kg_m3: 1318.0 },
        ],
        region_min_m: Vec3::new(0.0, 0.0, 0.0),
        region_max_m: Vec3::new(0.05, 0.1, 0.05),
        seed: 7,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let mut p = insert_random(&spec, &world)?;
    println!("inserted {} in {:?}", p.len(), t0.elapsed());
    let law = ContactLaw::default();
    let rep = settle(&mut p, &world, &law, &SettleParams::default(), &mut |pr| {
        if pr.steps % 2000 < 200 {
            println!("{pr:?}")
        }
    })?;
    println!("{rep:?} wall {:?}", t0.elapsed());
    let st = stats(&p, &world, &Vec3::new(0.0, 1.0, 0.0))?;
    println!("{st:?}");
    save(&p, std::path::Path::new("/tmp/bed.csv"))?;
    let q = load(std::path::Path::new("/tmp/bed.csv"))?;
    assert_eq!(q.position_m, p.position_m);
    Ok(())
}

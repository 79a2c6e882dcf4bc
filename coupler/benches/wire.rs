//! Benchmark of the process protocol's cost per coupling step: encoding and decoding the
//! frames of one step of the quick scene (216 grains of `sheet-flow-quick`'s seeded bed on its
//! 48 × 48 × 32 grid), dominated by the occupancy (four sparse fraction lists). Reports bytes
//! per frame and ms per encode and decode for both bulk encodings (base64 and binary); the sum
//! over a step's four hops (DEM → coupler → fluid, twice encoded and twice decoded) is the
//! floor of process mode's overhead against thread mode.
//!
//! Run: `cargo bench -p coupler --bench wire` (timings are for this machine only).

mod common;

use std::time::Instant;

use coupler::occupancy::{self, Body, Occupancy, OccupancyParams, OccupancyScratch};
use coupler::transport::wire::{self, Frame};

fn time_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let t0 = Instant::now();
    for _ in 0..reps {
        f();
    }
    t0.elapsed().as_secs_f64() * 1e3 / reps as f64
}

fn main() -> anyhow::Result<()> {
    let (grid, centres, radii) = common::quick_bed()?;
    let n = centres.len();
    let mut occ = Occupancy::default();
    let mut scratch = OccupancyScratch::default();
    occupancy::compute_with(
        &grid,
        &OccupancyParams::default(),
        n,
        |i| (centres[i], Body::Sphere { radius_m: radii[i] }),
        &mut scratch,
        &mut occ,
    );
    let mut msg = coupler::backend::fluid::empty_occupancy_message();
    coupler::backend::fluid::to_message(&grid, &occ, 1, &mut msg);
    let ids: Vec<u32> = (0..n as u32).collect();
    let kin = coupler::schema::ParticleKinematics {
        step: 1,
        ids: ids.clone().into(),
        positions_m: centres.iter().flatten().copied().collect::<Vec<f64>>().into(),
        velocities_m_s: vec![0.1; 3 * n].into(),
        angular_velocities_rad_s: vec![0.2; 3 * n].into(),
        orientations: vec![0.5; 4 * n].into(),
    };
    let frame = Frame::Exchange { kinematics: kin, occupancy: msg };
    let entries: usize = occ.at.iter().map(|s| s.len()).sum();
    println!("wire: exchange frame of {n} grains, {entries} occupancy entries");
    let mut writer = wire::FrameWriter::default();
    for bulk in [wire::Bulk::Base64, wire::Bulk::Binary] {
        let mut buf = Vec::with_capacity(8 << 20);
        let enc = time_ms(20, || {
            buf.clear();
            writer.write(&mut buf, &frame, bulk).expect("encode to memory");
        });
        let bytes = buf.len();
        let mut raw = wire::RawFrame::default();
        let mut back = None;
        let dec = time_ms(20, || {
            let mut r = &buf[..];
            wire::read_frame(&mut r, &mut raw).expect("reads");
            back = Some(wire::decode_frame(&mut raw).expect("decodes"));
        });
        assert!(back.as_ref() == Some(&frame), "round trip is exact");
        println!(
            "wire: {:<6} {:.2} MB; encode {enc:.2} ms, decode {dec:.2} ms ({:.0} MB/s, {:.0} MB/s); per coupling step in process mode (DEM → coupler → fluid) ≈ {:.1} ms",
            bulk.name(),
            bytes as f64 / 1e6,
            bytes as f64 / 1e3 / enc,
            bytes as f64 / 1e3 / dec,
            2.0 * (enc + dec)
        );
    }
    Ok(())
}

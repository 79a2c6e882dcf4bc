//! Benchmark of the process protocol's cost per coupling step: encoding and decoding the
//! frames of one step of the quick scene (216 grains of `sheet-flow-quick`'s seeded bed on its
//! 48 × 48 × 32 grid), dominated by the occupancy (four sparse fraction lists). Reports bytes
//! per frame and ms per encode and decode for both bulk encodings (base64 and binary); the sum
//! over a step's four hops (DEM → coupler → fluid, twice encoded and twice decoded) is the
//! floor of process mode's overhead against thread mode.
//!
//! It also reports what the recorder pays per step for the same occupancy in the log (JSON, then
//! an MCAP chunk with each compression `record::LogWriter` offers), in the run-length form the
//! schema uses and, for comparison in the same run, in the explicit form of one particle and one
//! cell index per entry that schema 0.1 used.
//!
//! Run: `cargo bench -p coupler --bench wire` (timings are for this machine only).

mod common;

use std::io::Cursor;
use std::time::Instant;

use coupler::occupancy::{self, Body, Occupancy, OccupancyParams, OccupancyScratch};
use coupler::record::LogCompression;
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
    log_cost(&msg)?;
    let frame = Frame::Exchange { kinematics: kin, occupancy: msg };
    let entries: usize = occ.at.iter().map(|s| s.len()).sum();
    let runs: usize = occ
        .at
        .iter()
        .map(|s| {
            (0..s.particle.len())
                .filter(|&e| {
                    e == 0 || s.particle[e] != s.particle[e - 1] || s.cell[e] != s.cell[e - 1] + 1
                })
                .count()
        })
        .sum();
    println!(
        "wire: exchange frame of {n} grains, {entries} occupancy entries in {runs} runs ({:.2} entries per run)",
        entries as f64 / runs as f64
    );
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

/// One occupancy list in the explicit form of schema 0.1 (particle and cell index per entry).
#[derive(serde::Serialize)]
struct Explicit<'a> {
    dims: [u32; 3],
    particle: &'a coupler::schema::U32Array,
    cell: &'a coupler::schema::U32Array,
    fraction: &'a coupler::schema::F64Array,
}

/// The occupancy message in the explicit form of schema 0.1.
#[derive(serde::Serialize)]
struct ExplicitOccupancy<'a> {
    step: u64,
    centre: Explicit<'a>,
    face_x: Explicit<'a>,
    face_y: Explicit<'a>,
    face_z: Explicit<'a>,
}

/// Prints bytes and ms per step of the occupancy message in the log: JSON encoding (the log's
/// spliced encoder, plain serde_json, and schema 0.1's explicit form), then the message written
/// into an MCAP chunk in memory with each chunk compression the log offers.
fn log_cost(msg: &coupler::schema::Occupancy) -> anyhow::Result<()> {
    fn explicit(s: &coupler::schema::SparseFractions) -> Explicit<'_> {
        Explicit { dims: s.dims, particle: &s.particle, cell: &s.cell, fraction: &s.fraction }
    }
    let old = ExplicitOccupancy {
        step: msg.step,
        centre: explicit(&msg.centre),
        face_x: explicit(&msg.face_x),
        face_y: explicit(&msg.face_y),
        face_z: explicit(&msg.face_z),
    };
    let message = coupler::schema::Message::Occupancy(msg.clone());
    let spliced = |out: &mut Vec<u8>| message.encode_json(out).expect("JSON to memory");
    let plain = |out: &mut Vec<u8>| serde_json::to_writer(out, msg).expect("JSON to memory");
    let explicit_form = |out: &mut Vec<u8>| serde_json::to_writer(out, &old).expect("JSON");
    type Encoder<'a> = &'a dyn Fn(&mut Vec<u8>);
    let forms: [(&str, Encoder); 3] = [
        ("runs, spliced (the log's encoder)", &spliced),
        ("runs, plain serde_json", &plain),
        ("explicit (0.1), plain serde_json", &explicit_form),
    ];
    let mut reference = Vec::new();
    spliced(&mut reference);
    for (name, encode) in forms {
        let mut json = Vec::with_capacity(4 << 20);
        let enc = time_ms(20, || {
            json.clear();
            encode(&mut json);
        });
        println!("log:  {name:<34} JSON {:.2} MB, encode {enc:.2} ms", json.len() as f64 / 1e6);
        if name.starts_with("runs, plain") {
            assert!(json == reference, "the spliced encoding is serde_json's, byte for byte");
            continue;
        }
        for compression in [
            LogCompression::Zstd { level: 1 },
            LogCompression::Zstd { level: -1 },
            LogCompression::Zstd { level: -3 },
            LogCompression::Lz4,
            LogCompression::None,
        ] {
            let mut bytes = 0usize;
            let t = time_ms(10, || bytes = chunk_bytes(&json, compression));
            println!(
                "log:    {:<10} chunk {:.2} MB ({:.0} % of the JSON) in {t:.2} ms; recorder ≈ {:.1} ms per step",
                compression.to_string(),
                bytes as f64 / 1e6,
                100.0 * bytes as f64 / json.len() as f64,
                enc + t
            );
        }
    }
    Ok(())
}

/// Size of an in-memory MCAP file holding `json` as one message in one chunk.
fn chunk_bytes(json: &[u8], compression: LogCompression) -> usize {
    let mut w = compression
        .apply(mcap::WriteOptions::new())
        .compression_threads(0)
        .chunk_size(Some(4 << 20))
        .disable_seeking(true)
        .create(Cursor::new(Vec::with_capacity(4 << 20)))
        .expect("in-memory MCAP");
    let schema = w.add_schema("occupancy", "jsonschema", b"{}").expect("schema");
    let channel =
        w.add_channel(schema, "/dem/occupancy", "json", &Default::default()).expect("channel");
    let header = mcap::records::MessageHeader {
        channel_id: channel,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&header, json).expect("message");
    w.finish().expect("finish");
    w.into_inner().into_inner().len()
}

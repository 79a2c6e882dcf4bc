//! Cost of recording the flagship scene's exchange: 900 particles per step. Checks that the
//! messages round-trip bit-exactly and prints (does not assert: timings are for reading, not
//! for passing) the JSON bytes, encode/decode µs per message, and, for a 200-step recorder run,
//! file bytes per step and recorder time per step. Run with `--nocapture` to see the figures.

#[path = "record_common/mod.rs"]
mod common;

use std::time::Instant;

use coupler::record::{LogHeader, LogOptions, RecordPolicy, Recorder, RecorderOptions};
use coupler::schema::{Channel, Message};

fn median_us(mut f: impl FnMut(), reps: usize) -> f64 {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

#[test]
fn cost_of_recording_900_particles() {
    const N: usize = 900;
    let msgs = [
        Message::Kinematics(common::kinematics(0, N)),
        Message::Loads(common::loads(0, N)),
        Message::Occupancy(common::occupancy(0, N, 27)),
    ];
    println!("message (900 particles)           JSON bytes   encode µs   decode µs");
    let mut buf = Vec::new();
    for m in &msgs {
        buf.clear();
        m.encode_json(&mut buf).expect("encodes");
        let back = Message::decode_json(m.channel(), &buf).expect("decodes");
        assert_eq!(&back, m, "{} round-trips", m.channel());
        let enc = median_us(
            || {
                buf.clear();
                m.encode_json(&mut buf).expect("encodes");
            },
            101,
        );
        let json = buf.clone();
        let dec = median_us(
            || {
                let _ = Message::decode_json(m.channel(), &json).expect("decodes");
            },
            101,
        );
        let label = match m.channel() {
            Channel::Occupancy => "/dem/occupancy (27 cells x 4 loc)".to_string(),
            c => c.topic().to_string(),
        };
        println!("{label:<34}{:>10} {enc:>11.1} {dec:>11.1}", json.len());
    }

    // A recorder run: step control + kinematics + loads of 900 particles, every step.
    let dir = common::test_dir("cost900");
    let path = dir.join("run.mcap");
    let opts = RecorderOptions {
        policy: RecordPolicy::Exchange,
        log: LogOptions::default(),
        ..RecorderOptions::default()
    };
    let rec = Recorder::start(&path, opts, &LogHeader::default()).expect("starts");
    let steps = 200u64;
    let prepared: Vec<[Message; 3]> = (0..steps)
        .map(|s| {
            [
                Message::Step(common::step_control(s)),
                Message::Kinematics(common::kinematics(s, N)),
                Message::Loads(common::loads(s, N)),
            ]
        })
        .collect();
    let t0 = Instant::now();
    let mut send_s = 0.0;
    for (s, batch) in prepared.into_iter().enumerate() {
        for m in batch {
            let t = Instant::now();
            rec.record(s as u64, s as f64 * common::DT_S, m).expect("recorded");
            send_s += t.elapsed().as_secs_f64();
        }
    }
    let report = rec.finish().expect("finishes");
    let wall = t0.elapsed().as_secs_f64();
    assert_eq!(report.writer.messages, 3 * steps);
    let per = |x: f64| x / steps as f64;
    println!(
        "recorder, {steps} steps of step+kinematics+loads (900 particles), policy exchange:\n  \
         JSON {:.0} B/step, file {:.0} B/step (zstd), recorder encode {:.1} µs/step, \
         write+compress {:.1} µs/step, sender record() {:.1} µs/step, blocked {:.1} µs/step, \
         wall {:.1} µs/step",
        per(report.writer.message_bytes as f64),
        per(report.writer.file_bytes as f64),
        per(report.encode_s) * 1e6,
        per(report.writer.write_s) * 1e6,
        per(send_s) * 1e6,
        per(report.send_blocked_s) * 1e6,
        per(wall) * 1e6,
    );
}

//! `cosim inspect` and `cosim diff` on real logs written by the recorder: inspect summarises a
//! complete log and a truncated one (exit 0, reported as truncated), and refuses a missing file,
//! a file that is not MCAP and an MCAP file without cosim channels (exit 2); diff of identical
//! logs exits 0, of logs where one particle's velocity differs by 1e-9 at step 7 exits 1 and
//! names step 7, that particle id, field `velocities_m_s` and magnitude 1e-9; a tolerance above
//! the difference exits 0; a missing file, a negative tolerance or an unknown channel exit 2.

#[path = "../../tests/tests/record_common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use coupler::record::{LogHeader, LogOptions, RecordPolicy, Recorder, RecorderOptions};
use coupler::schema::Message;

const STEPS: u64 = 10;
const PARTICLES: usize = 6;
const ID: usize = 4;

fn write_log(path: &Path, perturb: Option<f64>) -> PathBuf {
    let header = LogHeader::standard("thread", 1, 1, "all", Some(common::SCENE.to_string()));
    let opts = RecorderOptions {
        policy: RecordPolicy::All,
        log: LogOptions { flush_every_steps: 1, flush_interval_s: 0.0, ..LogOptions::default() },
        queue_capacity: 16,
    };
    let rec = Recorder::start(path, opts, &header).expect("recorder starts");
    for step in 0..STEPS {
        for mut m in common::step_messages(step, PARTICLES, 2, false) {
            if let (7, Message::Kinematics(k), Some(dv)) = (step, &mut m, perturb) {
                k.velocities_m_s.0[3 * ID] += dv;
            }
            rec.record(step, step as f64 * common::DT_S, m).expect("recorded");
        }
    }
    rec.finish().expect("finishes");
    path.to_path_buf()
}

fn cosim(args: &[&str]) -> (Option<i32>, String, String) {
    let out: Output = Command::new(env!("CARGO_BIN_EXE_cosim")).args(args).output().expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    println!("$ cosim {}\n{stdout}{stderr}", args.join(" "));
    (out.status.code(), stdout, stderr)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temp paths are UTF-8")
}

#[test]
fn inspect_complete_truncated_and_bad_files() {
    let dir = common::test_dir("cli-inspect");
    let log = write_log(&dir.join("run.mcap"), None);

    let (code, out, _) = cosim(&["inspect", s(&log)]);
    assert_eq!(code, Some(0));
    assert!(out.contains("status     complete"), "{out}");
    assert!(out.contains("/dem/kinematics") && out.contains("steps 0..=9"), "{out}");
    let (code, out, _) = cosim(&["inspect", s(&log), "--json"]);
    assert_eq!(code, Some(0));
    let j: serde_json::Value = serde_json::from_str(&out).expect("JSON on stdout");
    assert_eq!(j["complete"], true);
    assert_eq!(j["steps"]["count"], STEPS);

    // Cut at 25 % (a killed writer): still summarised, reported truncated, exit 0.
    let bytes = std::fs::read(&log).expect("log");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 4]).expect("write cut");
    let (code, out, err) = cosim(&["inspect", s(&cut)]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("TRUNCATED"), "{out}");
    assert!(err.contains("truncated"), "{err}");
    let (code, out, _) = cosim(&["inspect", s(&cut), "--json"]);
    assert_eq!(code, Some(0));
    let j: serde_json::Value = serde_json::from_str(&out).expect("JSON on stdout");
    assert_eq!(j["complete"], false);
    assert!(j["truncation"]["valid_bytes"].as_u64().is_some(), "{j}");
    let steps = j["steps"]["count"].as_u64().expect("count");
    assert!(steps > 0 && steps < STEPS, "{steps} steps before the cut");

    // Missing file, not MCAP, MCAP without cosim channels: exit 2 with a message naming it.
    let missing = dir.join("nope.mcap");
    let (code, _, err) = cosim(&["inspect", s(&missing)]);
    assert_eq!(code, Some(2));
    assert!(err.contains("nope.mcap") && err.contains("no such file"), "{err}");
    let text = dir.join("scene.toml");
    std::fs::write(&text, common::SCENE).expect("write");
    let (code, _, err) = cosim(&["inspect", s(&text)]);
    assert_eq!(code, Some(2));
    assert!(err.contains("not an MCAP file"), "{err}");
    let foreign = dir.join("foreign.mcap");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&foreign).expect("create"));
        let mut w = mcap::Writer::new(f).expect("mcap writer");
        let sid = w.add_schema("demo.Point", "jsonschema", b"{}").expect("schema");
        let cid = w.add_channel(sid, "/robot/pose", "json", &Default::default()).expect("channel");
        let h = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&h, b"{\"x\":1}").expect("message");
        w.finish().expect("finish");
    }
    let (code, _, err) = cosim(&["inspect", s(&foreign)]);
    assert_eq!(code, Some(2));
    assert!(err.contains("not a cosim log") && err.contains("/robot/pose"), "{err}");
    let (code, _, err) = cosim(&["diff", s(&log), s(&foreign)]);
    assert_eq!(code, Some(2));
    assert!(err.contains("not a cosim log"), "{err}");
    // An empty file, or one cut inside the magic, is no log at all (not "an MCAP file").
    for n in [0, 5] {
        let short = dir.join(format!("short{n}.mcap"));
        std::fs::write(&short, &std::fs::read(&log).expect("log")[..n]).expect("write");
        for args in [vec!["inspect", s(&short)], vec!["diff", s(&log), s(&short)]] {
            let (code, _, err) = cosim(&args);
            assert_eq!(code, Some(2), "{err}");
            assert!(err.contains(&format!("it holds {n} bytes")), "{err}");
            assert!(!err.contains("it is an MCAP file"), "{err}");
        }
    }
}

#[test]
fn diff_identical_different_tolerated_and_bad_input() {
    let dir = common::test_dir("cli-diff");
    let a = write_log(&dir.join("a.mcap"), None);
    let b = write_log(&dir.join("b.mcap"), None);
    let c = write_log(&dir.join("c.mcap"), Some(1e-9));

    let (code, out, _) = cosim(&["diff", s(&a), s(&b)]);
    assert_eq!(code, Some(0));
    assert!(out.contains("IDENTICAL"), "{out}");

    let (code, out, _) = cosim(&["diff", s(&a), s(&c)]);
    assert_eq!(code, Some(1));
    let first = out.lines().find(|l| l.starts_with("first difference")).expect("named");
    for needle in ["step 7", "/dem/kinematics", "velocities_m_s (x)", &format!("particle id {ID}")]
    {
        assert!(first.contains(needle), "{needle} in {first}");
    }
    let (code, out, _) = cosim(&["diff", s(&a), s(&c), "--json"]);
    assert_eq!(code, Some(1));
    let j: serde_json::Value = serde_json::from_str(&out).expect("JSON on stdout");
    assert_eq!(j["equal"], false);
    assert_eq!(j["first"]["step"], 7);
    assert_eq!(j["first"]["particle_id"], ID);
    assert_eq!(j["first"]["field"], "velocities_m_s");
    let m = j["first"]["magnitude"].as_f64().expect("magnitude");
    assert!((m - 1e-9).abs() < 1e-15, "{m}");
    assert_eq!(j["differing_values"], 1);

    // Tolerance above the difference; and a channel selection that leaves it out.
    let (code, _, _) = cosim(&["diff", s(&a), s(&c), "--abs-tol", "2e-9"]);
    assert_eq!(code, Some(0));
    let (code, _, _) = cosim(&["diff", s(&a), s(&c), "--abs-tol", "5e-10"]);
    assert_eq!(code, Some(1));
    let (code, _, _) =
        cosim(&["diff", s(&a), s(&c), "--channel", "loads", "--channel", "/dem/occupancy"]);
    assert_eq!(code, Some(0));

    // Bad input.
    let missing = dir.join("missing.mcap");
    let (code, _, err) = cosim(&["diff", s(&a), s(&missing)]);
    assert_eq!(code, Some(2));
    assert!(err.contains("missing.mcap"), "{err}");
    let (code, _, err) = cosim(&["diff", s(&a), s(&b), "--rel-tol", "-1"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("relative tolerance"), "{err}");
    let (code, _, err) = cosim(&["diff", s(&a), s(&b), "--channel", "/viz/grid"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("/dem/kinematics"), "the message lists the channels: {err}");
}

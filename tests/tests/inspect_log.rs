//! `coupler::inspect` summarises a log: scene from the attachment, steps, channels with counts,
//! min/mean/max/last of each diagnostic (checked against the values written), the first fault;
//! the JSON form parses back and the text form names the same things.

#[path = "record_common/mod.rs"]
mod common;

use coupler::inspect::{InspectReport, inspect};
use coupler::record::{LogHeader, RecordPolicy, Recorder, RecorderOptions};
use coupler::schema::Message;

#[test]
fn inspect_summarises_a_log() {
    let dir = common::test_dir("inspect");
    let path = dir.join("run.mcap");
    let header = LogHeader::standard("process", 2, 1, "all", Some(common::SCENE.to_string()));
    let opts = RecorderOptions { policy: RecordPolicy::All, ..RecorderOptions::default() };
    let rec = Recorder::start(&path, opts, &header).expect("starts");
    let steps = 10u64;
    for step in 0..steps {
        for m in common::step_messages(step, 12, 2, step % 5 == 0) {
            rec.record(step, step as f64 * common::DT_S, m).expect("recorded");
        }
        if step == 6 || step == 8 {
            rec.record(step, step as f64 * common::DT_S, Message::Fault(common::fault(step)))
                .expect("recorded");
        }
    }
    rec.finish().expect("finishes");

    let r = inspect(&path).expect("inspects");
    assert!(r.complete && r.has_summary && r.truncation.is_none());
    assert_eq!(r.scene.as_deref(), Some(common::SCENE));
    assert_eq!(r.metadata["mode"], "process");
    assert_eq!(r.metadata["fluid_threads"], "2");
    assert_eq!(r.steps.count, steps);
    assert_eq!((r.steps.first, r.steps.last), (Some(0), Some(steps - 1)));
    let t_end = r.steps.t_end_s.expect("t_end");
    assert!((t_end - steps as f64 * common::DT_S).abs() < 1e-15, "{t_end}");

    // Diagnostics summaries against the values written.
    let cfl: Vec<f64> = (0..steps).map(common::cfl_of).collect();
    let s = &r.fluid["cfl"];
    assert_eq!(s.count, steps);
    assert_eq!(s.min, cfl.iter().copied().fold(f64::INFINITY, f64::min));
    assert_eq!(s.max, cfl.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    let mean = cfl.iter().sum::<f64>() / steps as f64;
    assert!((s.mean - mean).abs() <= 1e-15 * mean, "{} vs {mean}", s.mean);
    assert_eq!(s.last, common::cfl_of(steps - 1));
    let c = &r.dem["contact_count"];
    assert_eq!((c.min, c.max, c.last), (100.0, 109.0, 109.0));
    assert!(r.fluid.contains_key("stage_time_s.pressure"));
    assert!(r.dem.contains_key("stage_time_s.contacts"));

    // Channels and counts.
    let count = |topic: &str| r.channels.iter().find(|c| c.topic == topic).map(|c| c.messages);
    assert_eq!(count("/dem/kinematics"), Some(steps));
    assert_eq!(count("/viz/particles"), Some(2));
    assert_eq!(count("/fault"), Some(2));
    for c in &r.channels {
        assert_eq!(
            (c.schema_encoding.as_str(), c.message_encoding.as_str()),
            ("jsonschema", "json")
        );
    }

    // The first fault, not the last.
    assert_eq!(r.fault_count, 2);
    assert_eq!(r.first_fault.as_ref(), Some(&common::fault(6)));
    assert!(r.decode_errors.is_empty(), "{:?}", r.decode_errors);

    // JSON form round-trips; text form names the essentials.
    let back: InspectReport = serde_json::from_str(&r.to_json()).expect("JSON parses");
    assert_eq!(back.first_fault, r.first_fault);
    assert_eq!(back.steps.count, steps);
    let text = r.to_text();
    println!("{text}");
    for needle in [
        "/dem/kinematics",
        "cosim.ParticleKinematics",
        "first fault (2 in all): dem side, step 6",
        "particle 17",
        "record-test",
        "cfl",
    ] {
        assert!(text.contains(needle), "text lacks '{needle}':\n{text}");
    }
}

#[test]
fn inspect_reports_non_finite_diagnostics() {
    let dir = common::test_dir("inspect-nan");
    let path = dir.join("run.mcap");
    let opts = RecorderOptions { policy: RecordPolicy::All, ..RecorderOptions::default() };
    let rec = Recorder::start(&path, opts, &LogHeader::default()).expect("starts");
    for step in 0..4 {
        let mut d = common::fluid_diag(step);
        if step == 3 {
            d.ke_j = f64::NAN;
        }
        rec.record(step, 0.0, d).expect("recorded");
    }
    rec.finish().expect("finishes");
    let r = inspect(&path).expect("inspects");
    let ke = &r.fluid["ke_j"];
    assert_eq!((ke.count, ke.non_finite), (4, 1));
    assert!(ke.last.is_nan());
    assert_eq!(ke.max, 2e-4);
    assert!(r.to_text().contains("1 non-finite"));
    let back: InspectReport = serde_json::from_str(&r.to_json()).expect("JSON parses");
    assert!(back.fluid["ke_j"].last.is_nan());
}

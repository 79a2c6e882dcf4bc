//! The recorder thread writes a real MCAP log that reads back message for message (bit-exact),
//! under each policy (all, exchange only, every N, flight recorder of the last K steps, off),
//! with concurrent senders, and reports a full disk as an error instead of panicking.

#[path = "record_common/mod.rs"]
mod common;

use std::collections::BTreeSet;
use std::path::Path;

use coupler::CouplerError;
use coupler::record::{
    LogHeader, LogOptions, RecordPolicy, Recorder, RecorderOptions, read_log, read_messages,
};
use coupler::schema::{Channel, Message};

fn options(policy: RecordPolicy) -> RecorderOptions {
    RecorderOptions {
        policy,
        log: LogOptions {
            chunk_size_bytes: 256 << 10,
            flush_every_steps: 3,
            ..LogOptions::default()
        },
        queue_capacity: 8,
    }
}

fn header(policy: RecordPolicy) -> LogHeader {
    LogHeader::standard("thread", 1, 1, &policy.to_string(), Some(common::SCENE.to_string()))
}

/// Records `steps` coupling steps (with a fault at `fault_at`) and returns what was sent.
fn record_run(
    path: &Path,
    policy: RecordPolicy,
    steps: u64,
    fault_at: Option<u64>,
) -> Vec<(u64, Message)> {
    let rec = Recorder::start(path, options(policy), &header(policy)).expect("recorder starts");
    let mut sent = Vec::new();
    for step in 0..steps {
        let mut msgs = common::step_messages(step, 40, 5, true);
        if fault_at == Some(step) {
            msgs.push(Message::Fault(common::fault(step)));
        }
        for m in msgs {
            rec.record(step, step as f64 * common::DT_S, m.clone()).expect("recorded");
            sent.push((step, m));
        }
    }
    let report = rec.finish().expect("recorder finishes");
    assert_eq!(report.received + report.filtered, sent.len() as u64, "{report:?}");
    assert_eq!(report.dropped_after_error, 0);
    sent
}

fn steps_of(msgs: &[coupler::record::DecodedMessage]) -> BTreeSet<u64> {
    msgs.iter().filter_map(|m| m.message.step()).collect()
}

#[test]
fn policy_all_reads_back_bit_exact() {
    let dir = common::test_dir("rec-all");
    let path = dir.join("run.mcap");
    let sent = record_run(&path, RecordPolicy::All, 7, Some(5));
    let (got, outcome) = read_messages(&path).expect("log reads");
    assert!(outcome.complete && outcome.has_summary && outcome.truncation.is_none(), "{outcome:?}");
    assert!(outcome.chunks >= 2, "chunks are flushed every 3 steps: {outcome:?}");
    assert_eq!(got.len(), sent.len());
    for (g, (step, s)) in got.iter().zip(&sent) {
        assert_eq!(&g.message, s, "step {step} {}", s.channel());
        assert_eq!(g.log_time_ns, (*step as f64 * common::DT_S * 1e9).round() as u64);
    }
    // Header: metadata and scene attachment.
    let mut meta = None;
    let mut scene = None;
    read_log(&path, |e| {
        match e {
            coupler::record::LogEvent::Metadata { name, entries } => {
                meta = Some((name.to_string(), entries.clone()))
            }
            coupler::record::LogEvent::Attachment(a) => scene = Some(a.data.clone()),
            _ => {}
        }
        Ok(())
    })
    .expect("log reads");
    let (name, entries) = meta.expect("metadata record");
    assert_eq!(name, "cosim");
    assert_eq!(entries["mode"], "thread");
    assert_eq!(entries["policy"], "all");
    assert_eq!(entries["schema_version"], coupler::schema::SCHEMA_VERSION);
    assert_eq!(scene.as_deref(), Some(common::SCENE.as_bytes()));
}

#[test]
fn policy_exchange_keeps_only_the_exchange() {
    let dir = common::test_dir("rec-exchange");
    let path = dir.join("run.mcap");
    record_run(&path, RecordPolicy::Exchange, 5, Some(3));
    let (got, _) = read_messages(&path).expect("log reads");
    let channels: BTreeSet<Channel> = got.iter().map(|m| m.channel).collect();
    let want: BTreeSet<Channel> =
        [Channel::Step, Channel::Loads, Channel::Kinematics, Channel::Occupancy, Channel::Fault]
            .into();
    assert_eq!(channels, want);
    assert_eq!(got.len(), 5 * 4 + 1);
}

#[test]
fn policy_every_n_keeps_multiples_of_n() {
    let dir = common::test_dir("rec-every");
    let path = dir.join("run.mcap");
    record_run(&path, RecordPolicy::Every(4), 11, Some(5));
    let (got, _) = read_messages(&path).expect("log reads");
    // Steps 0, 4, 8 in full (8 messages each, viz included); the fault of step 5 always.
    assert_eq!(steps_of(&got), [0, 4, 5, 8].into());
    assert_eq!(got.len(), 3 * 8 + 1, "8 messages (viz included) per kept step + the fault");
    assert_eq!(got.iter().filter(|m| m.channel == Channel::VizGrid).count(), 3);
}

#[test]
fn flight_recorder_writes_the_window_before_a_fault_and_at_the_end() {
    let dir = common::test_dir("rec-flight");
    let path = dir.join("run.mcap");
    let sent = record_run(&path, RecordPolicy::Flight(3), 12, Some(7));
    let (got, outcome) = read_messages(&path).expect("log reads");
    assert!(outcome.complete);
    // Window before the fault: steps 5, 6, 7 (with the fault); at the end: steps 9, 10, 11.
    // Viz messages carry no step of their own but are held with the step they were sent for.
    assert_eq!(steps_of(&got), [5, 6, 7, 9, 10, 11].into());
    let want: Vec<&Message> =
        sent.iter().filter(|(s, _)| [5, 6, 7, 9, 10, 11].contains(s)).map(|(_, m)| m).collect();
    let got_msgs: Vec<&Message> = got.iter().map(|m| &m.message).collect();
    assert_eq!(got_msgs, want, "the flight window is written in order, complete");
}

#[test]
fn policy_off_writes_only_the_header() {
    let dir = common::test_dir("rec-off");
    let path = dir.join("run.mcap");
    record_run(&path, RecordPolicy::Off, 3, None);
    let (got, outcome) = read_messages(&path).expect("log reads");
    assert!(got.is_empty() && outcome.complete);
}

#[test]
fn concurrent_senders_all_arrive() {
    let dir = common::test_dir("rec-threads");
    let path = dir.join("run.mcap");
    let rec = Recorder::start(&path, options(RecordPolicy::All), &header(RecordPolicy::All))
        .expect("recorder starts");
    let steps = 20u64;
    std::thread::scope(|s| {
        let fluid = rec.sender();
        let dem = rec.sender();
        s.spawn(move || {
            for step in 0..steps {
                let t = step as f64 * common::DT_S;
                fluid.record(step, t, common::loads(step, 30)).expect("recorded");
                fluid.record(step, t, common::fluid_diag(step)).expect("recorded");
            }
        });
        s.spawn(move || {
            for step in 0..steps {
                let t = step as f64 * common::DT_S;
                dem.record(step, t, common::kinematics(step, 30)).expect("recorded");
                dem.record(step, t, common::occupancy(step, 30, 4)).expect("recorded");
                dem.record(step, t, common::dem_diag(step)).expect("recorded");
            }
        });
    });
    let report = rec.finish().expect("finishes");
    assert_eq!(report.writer.messages, 5 * steps);
    assert_eq!(report.writer.per_topic["/dem/occupancy"], steps);
    assert!(
        report.writer.file_bytes > 0 && report.writer.message_bytes > report.writer.file_bytes / 2
    );
    let (got, _) = read_messages(&path).expect("log reads");
    assert_eq!(got.len() as u64, 5 * steps);
    // Each sender's messages keep their order.
    let kin_steps: Vec<u64> = got
        .iter()
        .filter(|m| m.channel == Channel::Kinematics)
        .filter_map(|m| m.message.step())
        .collect();
    assert_eq!(kin_steps, (0..steps).collect::<Vec<_>>());
}

#[test]
fn full_disk_is_an_error_not_a_panic() {
    // /dev/full accepts the open and fails every write with ENOSPC.
    let path = Path::new("/dev/full");
    assert!(path.exists(), "this test needs /dev/full (Linux)");
    let r = Recorder::start(path, options(RecordPolicy::All), &header(RecordPolicy::All));
    match r {
        Err(CouplerError::Record { path, detail }) => {
            assert_eq!(path, "/dev/full");
            assert!(detail.to_lowercase().contains("space"), "{detail}");
        }
        Err(other) => panic!("wrong error {other}"),
        Ok(_) => panic!("writing to /dev/full must fail"),
    }
    let bad = Recorder::start(
        Path::new("/nonexistent-dir/run.mcap"),
        RecorderOptions::default(),
        &LogHeader::default(),
    );
    let e = bad.err().expect("missing directory is an error");
    assert!(e.to_string().contains("/nonexistent-dir/run.mcap"), "{e}");
}

#[test]
fn write_error_mid_run_is_reported_not_a_panic() {
    // The log is a FIFO whose reader goes away after 4 kB: later writes fail with EPIPE, as a
    // disk that fills up mid-run fails later writes.
    let dir = common::test_dir("rec-epipe");
    let fifo = dir.join("run.mcap");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo runs");
    assert!(made.success(), "mkfifo failed");
    let reader_path = fifo.clone();
    let reader = std::thread::spawn(move || {
        use std::io::Read;
        let mut f = std::fs::File::open(&reader_path).expect("fifo opens");
        let mut buf = [0u8; 4096];
        f.read_exact(&mut buf).expect("header arrives");
    });
    let opts = RecorderOptions {
        policy: RecordPolicy::All,
        log: LogOptions { flush_every_steps: 1, ..LogOptions::default() },
        queue_capacity: 4,
    };
    let rec = Recorder::start(&fifo, opts, &header(RecordPolicy::All)).expect("recorder starts");
    let mut first_error = None;
    for step in 0..200 {
        for m in common::step_messages(step, 40, 5, false) {
            if let Err(e) = rec.record(step, 0.0, m) {
                first_error.get_or_insert(e.to_string());
            }
        }
    }
    reader.join().expect("reader thread");
    let e = rec.finish().expect_err("the broken log is reported at finish");
    let text = e.to_string();
    assert!(text.contains("run.mcap") && text.to_lowercase().contains("pipe"), "{text}");
    let during = first_error.expect("record() reports the failure while the run goes on");
    assert!(during.to_lowercase().contains("pipe"), "{during}");
}

#[test]
fn policies_parse_from_text() {
    for (text, p) in [
        ("all", RecordPolicy::All),
        ("exchange", RecordPolicy::Exchange),
        ("off", RecordPolicy::Off),
        ("every:10", RecordPolicy::Every(10)),
        ("flight:50", RecordPolicy::Flight(50)),
    ] {
        assert_eq!(text.parse::<RecordPolicy>().expect("parses"), p);
        assert_eq!(p.to_string(), text);
    }
    for bad in ["every:0", "flight:x", "sometimes", "every"] {
        let e = bad.parse::<RecordPolicy>().expect_err("refused");
        assert!(e.to_string().contains(bad), "{e}");
    }
    // Scene form (serde): "all" or { every = 10 }.
    let p: RecordPolicy = serde_json::from_str(r#"{"every": 10}"#).expect("parses");
    assert_eq!(p, RecordPolicy::Every(10));
}

#[test]
fn a_written_occupancy_comes_back_to_the_sender_for_reuse() {
    // The driver moves each step's occupancy into the recorder instead of copying it, and takes
    // the lists back for the next step once the recorder has written them.
    let dir = common::test_dir("rec-returned");
    let path = dir.join("run.mcap");
    let policy = RecordPolicy::Exchange;
    let rec = Recorder::start(&path, options(policy), &header(policy)).expect("recorder starts");
    let sender = rec.sender();
    let mut sent = Vec::new();
    for step in 0..3 {
        for m in common::step_messages(step, 40, 5, true) {
            if let Message::Occupancy(o) = &m {
                sent.push(o.clone());
            }
            sender.record(step, step as f64 * common::DT_S, m).expect("recorded");
        }
    }
    assert_eq!(sent.len(), 3, "one occupancy per step");
    rec.finish().expect("recorder finishes");
    let back: Vec<_> = std::iter::from_fn(|| sender.take_returned()).collect();
    assert_eq!(back, sent, "each written occupancy is handed back, in order, unchanged");
    let (got, _) = read_messages(&path).expect("log reads");
    let logged: Vec<_> = got
        .iter()
        .filter_map(|g| match &g.message {
            Message::Occupancy(o) => Some(o.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(logged, sent, "and the log holds them");
}

//! A log whose writer was killed stays readable: cut at any byte offset, the reader and the
//! inspector deliver every message of the chunks before the cut (a prefix of what was written),
//! say the log is truncated and where; a child process really killed (SIGKILL) mid-run leaves a
//! log the inspector reads (DESIGN §3 "A log must stay readable when the run is killed").

#[path = "record_common/mod.rs"]
mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use coupler::inspect::inspect;
use coupler::record::{
    LogHeader, LogOptions, RecordPolicy, Recorder, RecorderOptions, read_messages,
};
use coupler::schema::Message;

const CHILD_ENV: &str = "COSIM_TEST_CHILD_LOG";

fn flush_every_step() -> RecorderOptions {
    RecorderOptions {
        policy: RecordPolicy::All,
        log: LogOptions { flush_every_steps: 1, flush_interval_s: 0.0, ..LogOptions::default() },
        queue_capacity: 16,
    }
}

fn write_log(path: &Path, steps: u64) -> Vec<Message> {
    let header = LogHeader::standard("thread", 1, 1, "all", Some(common::SCENE.to_string()));
    let rec = Recorder::start(path, flush_every_step(), &header).expect("recorder starts");
    let mut sent = Vec::new();
    for step in 0..steps {
        for m in common::step_messages(step, 20, 3, false) {
            rec.record(step, step as f64 * common::DT_S, m.clone()).expect("recorded");
            sent.push(m);
        }
    }
    rec.finish().expect("finishes");
    sent
}

#[test]
fn cut_at_any_offset_reads_a_prefix() {
    let dir = common::test_dir("truncate");
    let full = dir.join("full.mcap");
    let sent = write_log(&full, 12);
    let bytes = std::fs::read(&full).expect("log exists");
    let n = bytes.len();
    // Offsets: the first bytes one by one, then ~80 spread over the file, and the last bytes.
    let mut cuts: Vec<usize> = (0..24).collect();
    cuts.extend((1..80).map(|k| k * n / 80));
    cuts.extend(n - 24..n);
    let cut_path = dir.join("cut.mcap");
    let mut last_count = 0;
    let mut max_steps_seen = 0;
    for &cut in &cuts {
        std::fs::write(&cut_path, &bytes[..cut]).expect("write cut");
        let report = inspect(&cut_path).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        let t = report
            .truncation
            .as_ref()
            .unwrap_or_else(|| panic!("cut at {cut} of {n}: not reported truncated"));
        assert!(t.valid_bytes as usize <= cut, "cut {cut}: valid {}", t.valid_bytes);
        assert!(!report.complete);
        let (got, outcome) = read_messages(&cut_path).expect("reads");
        assert!(outcome.truncation.is_some());
        assert!(got.len() <= sent.len());
        for (i, g) in got.iter().enumerate() {
            assert_eq!(&g.message, &sent[i], "cut {cut}: message {i} differs");
        }
        assert!(got.len() >= last_count, "more bytes never give fewer messages (cut {cut})");
        last_count = got.len();
        max_steps_seen = max_steps_seen.max(report.steps.count);
        if report.steps.count > 0 {
            // The metadata and the scene are written before any message.
            assert_eq!(
                report.metadata.get("mode").map(String::as_str),
                Some("thread"),
                "cut {cut}"
            );
            assert_eq!(report.scene.as_deref(), Some(common::SCENE), "cut {cut}");
        }
    }
    // Chunks are flushed every step, so a cut 24 bytes before the end keeps all 12 steps.
    assert_eq!(max_steps_seen, 12);
    let report = inspect(&full).expect("full log");
    assert!(report.complete && report.truncation.is_none());
    // A cut at a record boundary (just before the summary) is also reported.
    let text = inspect(&cut_path).expect("reads").to_text();
    assert!(text.contains("TRUNCATED"), "{text}");
}

#[test]
fn a_record_claiming_an_absurd_length_is_a_truncation() {
    // What a writer that patches chunk headers in place leaves when killed: a chunk record
    // whose length is still the placeholder u64::MAX. The reader must not try to allocate it.
    let dir = common::test_dir("absurd");
    let full = dir.join("full.mcap");
    write_log(&full, 3);
    let bytes = std::fs::read(&full).expect("log exists");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let valid = inspect(&cut).expect("reads").truncation.expect("truncated").valid_bytes as usize;
    let mut damaged = bytes[..valid].to_vec();
    damaged.push(0x06); // chunk opcode
    damaged.extend_from_slice(&u64::MAX.to_le_bytes());
    damaged.extend_from_slice(&[0xAB; 100]);
    std::fs::write(&cut, &damaged).expect("write");
    let r = inspect(&cut).expect("a damaged tail is not an error");
    assert_eq!(r.truncation.expect("truncated").valid_bytes as usize, valid);
}

#[test]
fn not_an_mcap_file_is_an_error() {
    let dir = common::test_dir("notmcap");
    let p = dir.join("x.mcap");
    std::fs::write(&p, b"this is not an mcap file at all").expect("write");
    let e = inspect(&p).expect_err("refused");
    assert!(e.to_string().contains("not an MCAP file"), "{e}");
    let e = inspect(&dir.join("missing.mcap")).expect_err("refused");
    assert!(e.to_string().contains("missing.mcap"), "{e}");
}

/// Child-process side of `killed_writer_leaves_a_readable_log`: records steps until killed.
#[test]
#[ignore = "helper: run as a child process by killed_writer_leaves_a_readable_log"]
fn child_writer_until_killed() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        panic!("run only by killed_writer_leaves_a_readable_log (needs {CHILD_ENV})");
    };
    let header = LogHeader::standard("thread", 1, 1, "all", Some(common::SCENE.to_string()));
    let rec =
        Recorder::start(Path::new(&path), flush_every_step(), &header).expect("recorder starts");
    for step in 0.. {
        for m in common::step_messages(step, 20, 3, false) {
            rec.record(step, step as f64 * common::DT_S, m).expect("recorded");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn killed_writer_leaves_a_readable_log() {
    let dir = common::test_dir("killed");
    let path = dir.join("run.mcap");
    let exe = std::env::current_exe().expect("test binary path");
    let mut child = std::process::Command::new(exe)
        .args(["--exact", "child_writer_until_killed", "--ignored", "--nocapture"])
        .env(CHILD_ENV, &path)
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("child starts");
    // Wait until the child has flushed at least 20 steps (inspecting the live file), then kill.
    let t0 = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(20));
        if let Some(status) = child.try_wait().expect("child status") {
            panic!("child exited on its own: {status}");
        }
        if path.exists() && inspect(&path).is_ok_and(|r| r.steps.count >= 20) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "child wrote no 20 steps in 60 s");
    }
    child.kill().expect("SIGKILL");
    let status = child.wait().expect("reaped");
    assert!(!status.success());
    let report = inspect(&path).expect("a killed writer's log is readable");
    println!("{}", report.to_text());
    assert!(!report.complete && !report.has_summary);
    assert!(report.truncation.is_some());
    assert!(report.steps.count >= 20, "{}", report.steps.count);
    assert_eq!(report.scene.as_deref(), Some(common::SCENE));
    // Every step before the last one read has all its 6 messages.
    let (got, _) = read_messages(&path).expect("reads");
    let last = report.steps.last.expect("steps");
    for step in 0..last {
        let n = got.iter().filter(|m| m.message.step() == Some(step)).count();
        assert_eq!(n, 6, "step {step}");
    }
}

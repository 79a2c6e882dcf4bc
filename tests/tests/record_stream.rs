//! Schema messages sent as an unchunked MCAP stream through a real OS pipe arrive one by one,
//! bit-exactly, and the stream ends cleanly; the captured traffic is itself a log that
//! `read_log`/`inspect` read (DESIGN §3 "Process mode"); a peer that dies mid-stream, bytes
//! that are not MCAP, and a message that does not decode are errors that say so.

#[path = "record_common/mod.rs"]
mod common;

use coupler::CouplerError;
use coupler::inspect::inspect;
use coupler::record::{StreamReader, StreamWriter, read_messages};
use coupler::schema::Message;

fn messages(steps: u64) -> Vec<(f64, Message)> {
    let mut v = Vec::new();
    for step in 0..steps {
        for m in common::step_messages(step, 25, 3, step == 0) {
            v.push((step as f64 * common::DT_S, m));
        }
    }
    v
}

#[test]
fn messages_cross_a_pipe_one_by_one() {
    let (rx, tx) = std::io::pipe().expect("pipe");
    let sent = messages(4);
    let to_send = sent.clone();
    let writer = std::thread::spawn(move || {
        let mut w = StreamWriter::new(tx, "test pipe").expect("stream starts");
        for (t, m) in &to_send {
            w.send(*t, m).expect("sent");
        }
        w.finish().expect("stream ends");
    });
    let mut r = StreamReader::new(rx, "test pipe");
    let mut got = Vec::new();
    while let Some(m) = r.next_message().expect("reads") {
        assert_eq!(m.channel, m.message.channel());
        got.push(m.message);
    }
    writer.join().expect("writer thread");
    let want: Vec<Message> = sent.into_iter().map(|(_, m)| m).collect();
    assert_eq!(got, want);
    assert!(r.next_message().expect("still ended").is_none());
}

#[test]
fn captured_traffic_is_a_log() {
    let sent = messages(3);
    let mut w = StreamWriter::new(Vec::new(), "capture").expect("stream starts");
    for (t, m) in &sent {
        w.send(*t, m).expect("sent");
    }
    let bytes = w.finish().expect("stream ends");
    let dir = common::test_dir("stream-log");
    let path = dir.join("wire.mcap");
    std::fs::write(&path, &bytes).expect("write");
    let (got, outcome) = read_messages(&path).expect("reads as a log");
    assert!(outcome.complete && outcome.truncation.is_none(), "{outcome:?}");
    assert_eq!(outcome.chunks, 0, "unchunked");
    let got: Vec<Message> = got.into_iter().map(|m| m.message).collect();
    let want: Vec<Message> = sent.into_iter().map(|(_, m)| m).collect();
    assert_eq!(got, want);
    assert_eq!(inspect(&path).expect("inspects").steps.count, 3);
}

#[test]
fn a_peer_that_dies_mid_stream_is_an_error() {
    let mut w = StreamWriter::new(Vec::new(), "capture").expect("stream starts");
    for (t, m) in messages(2) {
        w.send(t, &m).expect("sent");
    }
    // Bytes a peer wrote before dying: all 14 messages but no footer, or cut mid-message.
    let bytes = w.finish().expect("ends");
    for (cut, want) in [(bytes.len() - 200, Some(14)), (bytes.len() / 2, None)] {
        let mut r = StreamReader::new(&bytes[..cut], "dem worker stdout");
        let mut n = 0;
        let err = loop {
            match r.next_message() {
                Ok(Some(_)) => n += 1,
                Ok(None) => panic!("a cut stream must not end cleanly"),
                Err(e) => break e,
            }
        };
        match want {
            Some(w) => assert_eq!(n, w, "every message before the cut arrives"),
            None => assert!(n > 0 && n < 14, "{n}"),
        }
        let text = err.to_string();
        assert!(
            text.contains("dem worker stdout") && text.contains("ended before its footer"),
            "{text}"
        );
    }
}

#[test]
fn garbage_and_bad_messages_are_errors() {
    let mut r = StreamReader::new(
        &b"Traceback (most recent call last):\n  File ..."[..],
        "dem worker stdout",
    );
    let e = r.next_message().expect_err("not MCAP");
    assert!(e.to_string().contains("not an MCAP stream"), "{e}");

    // A well-framed message whose JSON lacks a field: the decode error names message and field.
    let mut w = StreamWriter::new(Vec::new(), "capture").expect("stream starts");
    let mut k = common::kinematics(0, 3);
    k.ids.0.push(7);
    w.send(0.0, &Message::Kinematics(k)).expect("sent");
    let mut bytes = w.finish().expect("ends");
    let needle = b"\"positions_m\":\"";
    // `"positions_m":"` is in the message only (the schema records have `"positions_m":{`).
    let at = bytes.windows(needle.len()).position(|x| x == needle).expect("field present");
    bytes[at + 1] = b'P'; // "Positions_m": unknown field, and positions_m missing
    let mut r = StreamReader::new(&bytes[..], "fluid worker stdout");
    match r.next_message() {
        Err(CouplerError::Decode { message, detail, .. }) => {
            assert_eq!(message, "cosim.ParticleKinematics");
            assert!(detail.contains("Positions_m") || detail.contains("positions_m"), "{detail}");
        }
        other => panic!("expected a decode error, got {other:?}"),
    }
}

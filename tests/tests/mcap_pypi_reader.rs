//! A real third-party reader, the `mcap` package from PyPI, opens a recorder log and finds the
//! channels, schema names, encodings (`jsonschema`/`json`), message counts, metadata and scene
//! attachment we wrote, with each chunk compression the log offers (zstd at the default fast level
//! and at level 1, LZ4, none); every message validates (PyPI `jsonschema`) against the JSON Schema
//! stored for its channel, and a base64 array decodes in Python to the values written.
//! Needs: python3 -m pip install -r tests/python/requirements.txt (fails with that hint if not).

#[path = "record_common/mod.rs"]
mod common;

use coupler::record::{
    LogCompression, LogHeader, LogOptions, RecordPolicy, Recorder, RecorderOptions,
};
use coupler::schema::{Channel, Message};
use serde_json::json;

#[test]
fn pypi_mcap_reads_our_log() {
    for (compression, in_file) in [
        (LogCompression::default(), "zstd"),
        (LogCompression::Zstd { level: 1 }, "zstd"),
        (LogCompression::Lz4, "lz4"),
        (LogCompression::None, ""),
    ] {
        println!("--- {compression}");
        reads_with(compression, in_file);
    }
}

fn reads_with(compression: LogCompression, in_file: &str) {
    let dir = common::test_dir(&format!("pypi-{}", compression.to_string().replace(':', "")));
    let path = dir.join("run.mcap");
    let header = LogHeader::standard("thread", 1, 1, "all", Some(common::SCENE.to_string()));
    let opts = RecorderOptions {
        policy: RecordPolicy::All,
        log: LogOptions { flush_every_steps: 2, compression, ..LogOptions::default() },
        ..RecorderOptions::default()
    };
    let rec = Recorder::start(&path, opts, &header).expect("starts");
    let steps = 6u64;
    let mut counts = std::collections::BTreeMap::<Channel, u64>::new();
    for step in 0..steps {
        let mut msgs = common::step_messages(step, 30, 4, step % 2 == 0);
        if step == 4 {
            msgs.push(Message::Fault(common::fault(step)));
        }
        for m in msgs {
            *counts.entry(m.channel()).or_default() += 1;
            rec.record(step, step as f64 * common::DT_S, m).expect("recorded");
        }
    }
    rec.finish().expect("finishes");

    let channels: serde_json::Map<String, serde_json::Value> = counts
        .iter()
        .map(|(c, n)| (c.topic().to_string(), json!({"schema": c.schema_name(), "count": n})))
        .collect();
    let k = common::kinematics(0, 30);
    let expect = json!({
        "channels": channels,
        "metadata": {"mode": "thread", "policy": "all", "schema_version": coupler::schema::SCHEMA_VERSION},
        "attachments": ["scene.toml"],
        "chunk_compression": in_file,
        "probe": {
            "topic": "/dem/kinematics",
            "index": 0,
            "f64": {"positions_m": &k.positions_m.0[..6], "orientations": &k.orientations.0[..4]},
            "u32": {"ids": &k.ids.0[..5]}
        }
    });
    common::run_python_check(&path, &expect, None);
}

//! The `/viz/particles` (`foxglove.SceneUpdate`) and `/viz/grid` (`foxglove.Grid`) messages we
//! record validate against the OFFICIAL Foxglove JSON schemas — npm `@foxglove/schemas` 2.1.0,
//! generated from foxglove-sdk `schemas/jsonschema/` (the Rust `foxglove` crate 0.30 ships only
//! protobuf descriptors, so it cannot serve here) — read from the log by PyPI `mcap` and checked
//! with PyPI `jsonschema`. Needs: python3 -m pip install -r tests/python/requirements.txt and
//! npm ci --prefix tests/foxglove (fails with those hints if not).

#[path = "record_common/mod.rs"]
mod common;

use coupler::record::{LogHeader, RecordPolicy, Recorder, RecorderOptions};
use serde_json::json;

#[test]
fn viz_messages_match_official_foxglove_schemas() {
    let dir = common::test_dir("foxglove");
    let path = dir.join("viz.mcap");
    let opts = RecorderOptions { policy: RecordPolicy::All, ..RecorderOptions::default() };
    let rec = Recorder::start(&path, opts, &LogHeader::default()).expect("starts");
    let steps = 3u64;
    for step in 0..steps {
        let t = step as f64 * common::DT_S;
        rec.record(step, t, common::viz_particles(step, 27)).expect("recorded");
        rec.record(step, t, common::viz_grid(step)).expect("recorded");
    }
    rec.finish().expect("finishes");
    let expect = json!({
        "channels": {
            "/viz/particles": {"schema": "foxglove.SceneUpdate", "count": steps},
            "/viz/grid": {"schema": "foxglove.Grid", "count": steps}
        },
        "official": ["foxglove.SceneUpdate", "foxglove.Grid"]
    });
    let npm = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("foxglove");
    common::run_python_check(&path, &expect, Some(&npm));
}

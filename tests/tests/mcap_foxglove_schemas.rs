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

/// The viz messages a real coupled run publishes (`recording.foxglove_every = 2`, 10 steps:
/// the ends of steps 2, 4, …, 10 publish, 5 of each) validate against the same official
/// schemas.
#[test]
fn a_coupled_runs_viz_messages_match_official_foxglove_schemas() {
    let dir = common::test_dir("foxglove-run");
    let scene = r#"name = "foxglove-run"
[physics]
fluid = true
turbulence = false
rotation = true
contacts = true
oscillatory = false
gravity = true
recording = true
[domain]
cell_size_m = 0.001
cells = [16, 16, 16]
[domain.boundary]
x_min = "periodic"
x_max = "periodic"
y_min = "no_slip"
y_max = "free_slip"
z_min = "periodic"
z_max = "periodic"
[[particles.list]]
id = 1
diameter_m = 0.004
density_kg_m3 = 1500.0
position_m = [0.008, 0.008, 0.008]
[[particles.list]]
id = 2
diameter_m = 0.006
density_kg_m3 = 1500.0
position_m = [0.003, 0.0035, 0.012]
[coupling]
duration_s = 0.01
[recording]
policy = "all"
foxglove_every = 2
"#;
    let loaded = coupler::scene::from_text(scene, coupler::scene::SceneOrigin::Text, &dir)
        .expect("scene is valid");
    let opts = coupler::driver::RunOptions {
        out_dir: dir.clone(),
        mode: Some(coupler::transport::Mode::Thread),
        handover: coupler::exchange::Handover::Overwrite,
        write_summary: false,
        resume: None,
    };
    let mut quiet = coupler::progress::Progress::new(coupler::progress::ProgressMode::Silent);
    let summary = coupler::driver::run(&loaded, &opts, &mut quiet).expect("runs");
    assert_eq!(summary.steps, 10);
    let expect = json!({
        "channels": {
            "/viz/particles": {"schema": "foxglove.SceneUpdate", "count": 5},
            "/viz/grid": {"schema": "foxglove.Grid", "count": 5},
            // Every step, plus the initial state of the DEM side.
            "/coupling/step": {"schema": "cosim.StepControl", "count": 10},
            "/fluid/loads": {"schema": "cosim.HydroLoads", "count": 10},
            "/fluid/diagnostics": {"schema": "cosim.FluidDiagnostics", "count": 10},
            "/dem/diagnostics": {"schema": "cosim.DemDiagnostics", "count": 10},
            "/dem/kinematics": {"schema": "cosim.ParticleKinematics", "count": 11},
            "/dem/occupancy": {"schema": "cosim.Occupancy", "count": 11}
        },
        "official": ["foxglove.SceneUpdate", "foxglove.Grid"]
    });
    let npm = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("foxglove");
    common::run_python_check(&dir.join("run.mcap"), &expect, Some(&npm));
}

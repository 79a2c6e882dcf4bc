//! `cosim replay` on a real log written by `cosim run` (three 8 mm spheres in a 16³ box, two
//! of them hitting the floor and each other, 20 coupling steps, policy "all"). Expected, since
//! both in-process backends are deterministic: replaying either side with the attached scene
//! reproduces the log bit for bit (exit 0, "identical: 20 steps"), with 1, 3 or the default
//! number of rayon threads; a changed DEM parameter (friction, restitution) makes the DEM replay
//! differ (exit 1, the report names the step, the particle, the field and |log − replay| > 0)
//! but not the fluid replay, which is fed the recorded kinematics; a changed viscosity makes the
//! fluid replay differ (exit 1, from step 0's loads) but not the DEM replay, which is fed the
//! recorded loads; a log recorded with policy every_n, a log without the particles attachment,
//! a missing file and an invalid replacement scene are refused (exit 2, with the fix); a
//! truncated log replays its complete steps (exit 0, said); a copy of the log with one message
//! or one whole step left out is refused, naming the step and what is missing (exit 2); the
//! same run written with `recording.direct_io = false` (through the page cache) compares equal
//! to the default log (`cosim diff` exit 0); a copy with a NaN Δt, 2^32−1 sub-steps or an
//! infinite position is refused, naming the step and the field (exit 2); with its last chunk
//! damaged, the log replays and diffs as incomplete (exit 1, what was compared identical), and a
//! log with no step diffs as "nothing compared" (exit 1).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use coupler::record::writer::{METADATA_NAME, PARTICLES_ATTACHMENT, SCENE_ATTACHMENT};
use coupler::record::{
    LogEvent, LogHeader, LogOptions, LogWriter, RecordPolicy, Recorder, RecorderOptions, read_log,
    read_messages,
};
use coupler::schema::Message;

/// Coupling steps of the scene: duration 0.02 s at dt_max 1e-3 s (the CFL stays below 0.2).
const STEPS: u64 = 20;

const SCENE: &str = r#"name = "replay-tiny"
description = "replay test: three spheres in a 16^3 box, two hit the floor and one another"

[physics]
fluid = true
turbulence = false
rotation = true
contacts = true
oscillatory = false
gravity = true
recording = true

[domain]
cell_size_m = 0.002
cells = [16, 16, 16]

[domain.boundary]
x_min = "periodic"
x_max = "periodic"
y_min = "no_slip"
y_max = "no_slip"
z_min = "periodic"
z_max = "periodic"

[fluid]
density_kg_m3 = 1000.0
viscosity_pa_s = 0.01

[forcing]
gravity_m_s2 = [0.0, -9.81, 0.0]

[[particles.list]]
id = 3
diameter_m = 0.008
density_kg_m3 = 2500.0
position_m = [0.008, 0.0045, 0.016]
velocity_m_s = [0.1, -0.2, 0.0]

[[particles.list]]
id = 7
diameter_m = 0.008
density_kg_m3 = 2500.0
position_m = [0.0165, 0.0045, 0.016]
velocity_m_s = [-0.1, -0.2, 0.0]

[[particles.list]]
id = 11
diameter_m = 0.008
density_kg_m3 = 2500.0
position_m = [0.016, 0.02, 0.016]

[dem]
model = "linear"
normal_stiffness_n_m = 1000.0
restitution = 0.5
friction = 0.4
tangential_stiffness_ratio = 0.8235

[coupling]
scheme = "serial"
duration_s = 0.02
cfl = 0.5
dt_min_s = 1.0e-7
dt_max_s = 1.0e-3
substep_policy = "auto"
substep_safety_factor = 30.0

[recording]
policy = "all"
"#;

fn cosim(args: &[&str]) -> (Option<i32>, String, String) {
    cosim_threads(args, None)
}

/// `cosim ARGS`, with `RAYON_NUM_THREADS` set when `threads` is given.
fn cosim_threads(args: &[&str], threads: Option<usize>) -> (Option<i32>, String, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cosim"));
    if let Some(n) = threads {
        c.env("RAYON_NUM_THREADS", n.to_string());
    }
    let out: Output = c.args(args).output().expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    println!("$ cosim {}\n{stdout}{stderr}", args.join(" "));
    (out.status.code(), stdout, stderr)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temp paths are UTF-8")
}

fn dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("cosim-cli-replay-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir is writable");
        d
    })
}

/// Writes `text` as `name.toml` and runs it into `name/`; returns the log.
fn run_scene(name: &str, text: &str) -> PathBuf {
    let scene = dir().join(format!("{name}.toml"));
    std::fs::write(&scene, text).expect("write scene");
    let out = dir().join(name);
    let (code, _, err) = cosim(&["run", s(&scene), "--out", s(&out), "--quiet"]);
    assert_eq!(code, Some(0), "cosim run {name}: {err}");
    let log = out.join("run.mcap");
    assert!(log.is_file(), "{} written", log.display());
    log
}

/// The log of the scene as given (written once, shared by the tests).
fn log() -> &'static Path {
    static LOG: OnceLock<PathBuf> = OnceLock::new();
    LOG.get_or_init(|| run_scene("base", SCENE))
}

/// The scene with one line replaced, written as a replacement scene file.
fn changed(name: &str, from: &str, to: &str) -> PathBuf {
    assert!(SCENE.contains(from), "{from} in the scene");
    let p = dir().join(format!("{name}.toml"));
    std::fs::write(&p, SCENE.replace(from, to)).expect("write scene");
    p
}

fn replay(drive: &str, extra: &[&str]) -> (Option<i32>, String, String) {
    let mut args = vec!["replay", s(log()), "--drive", drive];
    args.extend_from_slice(extra);
    cosim(&args)
}

#[test]
fn both_sides_replay_bit_exactly() {
    for (drive, per_step) in [("dem", 3), ("fluid", 2)] {
        let (code, out, err) = replay(drive, &[]);
        assert_eq!(code, Some(0), "{drive}: {out}{err}");
        let first = out.lines().next().expect("a report line");
        assert!(first.starts_with(&format!("identical: {STEPS} steps")), "{first}");
        assert!(first.contains("bit-exact"), "{first}");
        // DEM: kinematics + occupancy + diagnostics per step, plus the final state's two;
        // fluid: loads + diagnostics per step.
        let messages = per_step * STEPS + if drive == "dem" { 2 } else { 0 };
        assert!(first.contains(&format!("{messages} messages")), "{first}");

        let (code, out, _) = replay(drive, &["--json"]);
        assert_eq!(code, Some(0));
        let j: serde_json::Value = serde_json::from_str(&out).expect("JSON on stdout");
        assert_eq!(j["equal"], true);
        assert_eq!(j["label_a"], "log");
        assert_eq!(j["label_b"], "replay");
        assert_eq!(j["differing_values"], 0);
        let fields = j["fields"].as_array().expect("fields");
        let compared = |name: &str| {
            fields.iter().find(|f| f["field"] == name).and_then(|f| f["compared"].as_u64())
        };
        if drive == "dem" {
            // 3 particles × 3 components × 21 states (initial + 20 steps).
            assert_eq!(compared("positions_m"), Some(3 * 3 * (STEPS + 1)), "{out}");
            assert_eq!(compared("contact_count"), Some(STEPS), "{out}");
            assert!(compared("centre.fraction").is_some_and(|n| n > 0), "{out}");
        } else {
            assert_eq!(compared("force_n"), Some(3 * 3 * STEPS), "{out}");
            assert_eq!(compared("ke_j"), Some(STEPS), "{out}");
        }

        // The backends reduce deterministically: any thread count replays the same bits.
        for threads in [1, 3] {
            let (code, out, err) =
                cosim_threads(&["replay", s(log()), "--drive", drive], Some(threads));
            assert_eq!(code, Some(0), "{drive}, {threads} threads: {out}{err}");
        }
    }
}

/// The first-difference line of a text report, checked for a step, a channel and a field.
fn first_difference(out: &str, channel: &str, fields: &[&str]) -> String {
    let line = out
        .lines()
        .find(|l| l.starts_with("first difference: step "))
        .unwrap_or_else(|| panic!("no first difference in {out}"))
        .to_string();
    assert!(line.contains(channel), "{channel} in {line}");
    assert!(fields.iter().any(|f| line.contains(&format!("field {f}"))), "{fields:?} in {line}");
    line
}

#[test]
fn a_changed_dem_parameter_differs_on_the_dem_side_only() {
    let dem_fields = ["positions_m", "velocities_m_s", "angular_velocities_rad_s", "orientations"];
    for (name, from, to) in [
        ("friction", "friction = 0.4", "friction = 0.1"),
        ("restitution", "restitution = 0.5", "restitution = 0.9"),
    ] {
        let scene = changed(name, from, to);
        let (code, out, err) = replay("dem", &["--scene", s(&scene)]);
        assert_eq!(code, Some(1), "{name}: {out}{err}");
        let line = first_difference(
            &out,
            "/dem/",
            &[&dem_fields[..], &["centre.fraction", "max_overlap_ratio"][..]].concat(),
        );
        assert!(line.contains("particle id"), "{line}");
        let (code, out, _) = replay("dem", &["--scene", s(&scene), "--json"]);
        assert_eq!(code, Some(1));
        let j: serde_json::Value = serde_json::from_str(&out).expect("JSON on stdout");
        assert_eq!(j["equal"], false);
        let step = j["first"]["step"].as_u64().expect("a step");
        // The change acts only once a contact forms: never in the initial state.
        assert!((1..=STEPS).contains(&step), "{name}: first difference at step {step}");
        let m = j["first"]["magnitude"].as_f64().expect("magnitude");
        assert!(m > 0.0 && m.is_finite(), "{name}: magnitude {m}");
        assert!(j["first"]["particle_id"].is_u64(), "{out}");
        assert!(j["notes"].to_string().contains("scene replaced"), "{out}");

        // The fluid side is fed the recorded kinematics: a contact parameter cannot change it.
        let (code, out, err) = replay("fluid", &["--scene", s(&scene)]);
        assert_eq!(code, Some(0), "{name} on the fluid side: {out}{err}");
    }
}

#[test]
fn a_changed_viscosity_differs_on_the_fluid_side_only() {
    let scene = changed("viscosity", "viscosity_pa_s = 0.01", "viscosity_pa_s = 0.012");
    let (code, out, err) = replay("fluid", &["--scene", s(&scene)]);
    assert_eq!(code, Some(1), "{out}{err}");
    let line = first_difference(&out, "/fluid/loads", &["force_n", "torque_n_m"]);
    // The drag of the first step already depends on the viscosity.
    assert!(line.starts_with("first difference: step 0,"), "{line}");
    assert!(line.contains("particle id"), "{line}");

    // The DEM side is fed the recorded loads: the viscosity cannot change it.
    let (code, out, err) = replay("dem", &["--scene", s(&scene)]);
    assert_eq!(code, Some(0), "{out}{err}");
}

#[test]
fn a_truncated_log_replays_its_complete_steps() {
    let bytes = std::fs::read(log()).expect("log");
    let cut = dir().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).expect("write cut");
    for drive in ["dem", "fluid"] {
        let (code, out, err) = cosim(&["replay", s(&cut), "--drive", drive]);
        assert_eq!(code, Some(0), "{out}{err}");
        let first = out.lines().next().expect("a report line");
        let n: u64 = first
            .strip_prefix("identical: ")
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("a step count in {first}"));
        assert!(n > 0 && n < STEPS, "{n} steps before the cut");
        assert!(first.contains("truncated"), "{first}");
        assert!(out.contains(&format!("the {n} complete steps before the cut")), "{out}");
    }
}

#[test]
fn logs_replay_cannot_use_are_refused() {
    // Every 5th step only: the exchange of the other steps is missing.
    let every =
        run_scene("every", &SCENE.replace("policy = \"all\"", "policy = \"every_n\"\nevery_n = 5"));
    let (code, out, err) = cosim(&["replay", s(&every), "--drive", "dem"]);
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(err.contains("every:5"), "{err}");
    assert!(err.contains("policy = \"all\" or \"exchange\""), "{err}");

    // An exchange-only log replays (without diagnostics to compare).
    let exchange =
        run_scene("exchange", &SCENE.replace("policy = \"all\"", "policy = \"exchange\""));
    let (code, out, err) = cosim(&["replay", s(&exchange), "--drive", "dem"]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("no diagnostics"), "{out}");

    // A log without the particles attachment (not written by `cosim run`).
    let bare = dir().join("bare.mcap");
    let mut header = LogHeader::standard("thread", 1, 1, "all", Some(SCENE.to_string()));
    header.metadata.insert("handover".into(), "overwrite".into());
    let opts = RecorderOptions { policy: RecordPolicy::All, ..RecorderOptions::default() };
    Recorder::start(&bare, opts, &header).expect("recorder").finish().expect("finish");
    let (code, _, err) = cosim(&["replay", s(&bare), "--drive", "fluid"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("particles.json") && err.contains("`cosim run`"), "{err}");

    // A missing file, a file that is not MCAP, an invalid replacement scene, a bad tolerance.
    let (code, _, err) = cosim(&["replay", s(&dir().join("nope.mcap")), "--drive", "dem"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("nope.mcap") && err.contains("no such file"), "{err}");
    let text = dir().join("base.toml");
    let _ = log();
    let (code, _, err) = cosim(&["replay", s(&text), "--drive", "dem"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("not an MCAP file"), "{err}");
    let bad = changed("bad", "friction = 0.4", "friction = -1.0");
    let (code, _, err) = replay("dem", &["--scene", s(&bad)]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("dem.friction"), "{err}");
    let (code, _, _) = replay("dem", &["--abs-tol", "-1"]);
    assert_eq!(code, Some(2));
    let (code, _, _) = cosim(&["replay", s(log()), "--drive", "sideways"]);
    assert_eq!(code, Some(2));

    // A log of an older message schema (0.1 sent occupancy entries, not runs): refused up
    // front, naming both versions, by replay and by diff.
    let old = old_schema_log();
    let (code, _, err) = cosim(&["replay", s(&old), "--drive", "dem"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("schema 0.1.0") && err.contains("reads schema 0.2"), "{err}");
    let (code, _, err) = cosim(&["diff", s(&old), s(log())]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("schema 0.1.0") && err.contains("old-schema.mcap"), "{err}");
}

/// A minimal MCAP file as schema 0.1 wrote it: the run metadata and one occupancy message in
/// the explicit (particle, cell) form, written with the `mcap` crate directly.
fn old_schema_log() -> PathBuf {
    let path = dir().join("old-schema.mcap");
    let file = std::io::BufWriter::new(std::fs::File::create(&path).expect("create"));
    let mut w = mcap::WriteOptions::new().create(file).expect("mcap");
    let metadata = [("schema_version", "0.1.0"), ("policy", "all"), ("handover", "overwrite")]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    w.write_metadata(&mcap::records::Metadata { name: METADATA_NAME.to_string(), metadata })
        .expect("metadata");
    let schema = w.add_schema("cosim.Occupancy", "jsonschema", b"{}").expect("schema");
    let channel = w.add_channel(schema, "/dem/occupancy", "json", &Default::default()).expect("ch");
    let old = br#"{"step":0,"centre":{"dims":[1,1,1],"particle":"AAAAAA==","cell":"AAAAAA==","fraction":"AAAAAAAA8D8="},"face_x":{"dims":[1,1,1],"particle":"","cell":"","fraction":""},"face_y":{"dims":[1,1,1],"particle":"","cell":"","fraction":""},"face_z":{"dims":[1,1,1],"particle":"","cell":"","fraction":""}}"#;
    let header = mcap::records::MessageHeader {
        channel_id: channel,
        sequence: 1,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&header, old).expect("message");
    w.finish().expect("finish");
    path
}

/// Copies the base log (header, attachments, messages) to `name.mcap`, leaving out the messages
/// `drop` selects (by the recorder's step and the message).
fn copy_without(name: &str, drop: impl Fn(u64, &Message) -> bool) -> PathBuf {
    copy_edited(name, |step, m| !drop(step, m))
}

/// Copies the base log to `name.mcap` through `keep`, which may change a message (given the
/// recorder's step) and returns whether to keep it.
fn copy_edited(name: &str, mut keep: impl FnMut(u64, &mut Message) -> bool) -> PathBuf {
    let mut header = LogHeader::default();
    read_log(log(), |e| {
        match e {
            LogEvent::Metadata { name, entries } if name == METADATA_NAME => {
                header.metadata.extend(entries.iter().map(|(k, v)| (k.clone(), v.clone())));
            }
            LogEvent::Attachment(a) if a.name == SCENE_ATTACHMENT => {
                header.scene = Some(String::from_utf8(a.data.clone()).expect("UTF-8 scene"));
            }
            LogEvent::Attachment(a) if a.name == PARTICLES_ATTACHMENT => {
                header.particles_json =
                    Some(String::from_utf8(a.data.clone()).expect("UTF-8 particles"));
            }
            _ => {}
        }
        Ok(())
    })
    .expect("base log reads");
    let (messages, _) = read_messages(log()).expect("base log decodes");
    let path = dir().join(format!("{name}.mcap"));
    let mut w = LogWriter::create(&path, LogOptions::default(), &header).expect("writer");
    // The recorder's step of a message: the step control's, for everything up to the next one.
    let mut step = 0;
    for mut m in messages {
        if let Message::Step(c) = &m.message {
            step = c.step;
        }
        if keep(step, &mut m.message) {
            w.write(step, m.log_time_ns as f64 * 1e-9, &m.message).expect("write");
        }
    }
    w.finish().expect("finish");
    path
}

#[test]
fn a_log_written_through_the_page_cache_is_the_same_log() {
    let buffered = run_scene(
        "buffered",
        &SCENE.replace("policy = \"all\"", "policy = \"all\"\ndirect_io = false"),
    );
    // Every message is compared; the scene attachments differ by the one line only.
    let (code, out, err) = cosim(&["diff", s(&buffered), s(log())]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("the scenes differ (first at line 70"), "{out}");
}

#[test]
fn a_log_with_a_step_or_message_left_out_is_refused() {
    // The unchanged copy replays: the copy itself is faithful.
    let same = copy_without("same", |_, _| false);
    let (code, out, err) = cosim(&["replay", s(&same), "--drive", "dem"]);
    assert_eq!(code, Some(0), "{out}{err}");

    let no_loads = copy_without("no-loads", |step, m| step == 7 && matches!(m, Message::Loads(_)));
    for drive in ["dem", "fluid"] {
        let (code, out, err) = cosim(&["replay", s(&no_loads), "--drive", drive]);
        assert_eq!(code, Some(2), "{out}{err}");
        assert!(err.contains("step 7 lacks /fluid/loads"), "{err}");
    }
    let no_step = copy_without("no-step", |step, _| step == 7);
    let (code, out, err) = cosim(&["replay", s(&no_step), "--drive", "fluid"]);
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(err.contains("step 8 follows step 6"), "{err}");
    let no_start =
        copy_without("no-start", |step, m| step == 0 && matches!(m, Message::Kinematics(_)));
    let (code, out, err) = cosim(&["replay", s(&no_start), "--drive", "dem"]);
    assert_eq!(code, Some(2), "{out}{err}");
}

#[test]
fn a_log_with_impossible_recorded_values_is_refused() {
    // A step control whose Δt is NaN, one with 4 billion sub-steps, a particle position that
    // is not finite: each refused before a backend is fed it, naming the step and the field.
    let nan_dt = copy_edited("nan-dt", |step, m| {
        if let (4, Message::Step(c)) = (step, &mut *m) {
            c.dt_s = f64::NAN;
        }
        true
    });
    for drive in ["dem", "fluid"] {
        let (code, out, err) = cosim(&["replay", s(&nan_dt), "--drive", drive]);
        assert_eq!(code, Some(2), "{out}{err}");
        assert!(err.contains("nan-dt.mcap") && err.contains("step 4"), "{err}");
        assert!(err.contains("dt_s"), "{err}");
    }
    let many_sub = copy_edited("many-sub", |step, m| {
        if let (3, Message::Step(c)) = (step, &mut *m) {
            c.n_sub = u32::MAX;
        }
        true
    });
    let (code, out, err) = cosim(&["replay", s(&many_sub), "--drive", "dem"]);
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(err.contains("step 3") && err.contains("n_sub"), "{err}");
    let far = copy_edited("nan-position", |step, m| {
        if let (6, Message::Kinematics(k)) = (step, &mut *m) {
            let mut p = k.positions_m.to_vec();
            p[4] = f64::INFINITY;
            k.positions_m = p.into();
        }
        true
    });
    let (code, out, err) = cosim(&["replay", s(&far), "--drive", "fluid"]);
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(err.contains("positions_m") && err.contains("id 7"), "{err}");
}

#[test]
fn a_damaged_log_replays_and_diffs_as_incomplete() {
    // Flip one byte in the compressed data of the log's last chunk: the chunk fails its check
    // and is skipped (the writer finished, so this is damage, not truncation).
    let bytes = std::fs::read(log()).expect("log");
    let mut off = 8;
    let mut chunks = Vec::new();
    while off + 9 <= bytes.len() - 8 {
        let len = u64::from_le_bytes(bytes[off + 1..off + 9].try_into().expect("8 bytes"));
        let len = usize::try_from(len).expect("fits");
        if bytes[off] == 0x06 {
            chunks.push((off, len));
        }
        off += 9 + len;
    }
    let &(at, len) = chunks.last().expect("the log has chunks");
    let mut damaged = bytes.clone();
    damaged[at + 9 + len - 16] ^= 0xFF;
    let bad = dir().join("damaged.mcap");
    std::fs::write(&bad, &damaged).expect("write");

    let (code, out, err) = cosim(&["inspect", s(&bad)]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("DAMAGED") && out.contains(&format!("byte {at}")), "{out}");
    for drive in ["dem", "fluid"] {
        let (code, out, err) = cosim(&["replay", s(&bad), "--drive", drive]);
        assert_eq!(code, Some(1), "{out}{err}");
        assert!(out.starts_with("incomplete: "), "{out}");
        assert!(out.contains("replayed identical"), "what was replayed matches: {out}");
        assert!(out.contains("of the log, lost or incomplete"), "{out}");
    }
    let (code, out, err) = cosim(&["diff", s(log()), s(&bad)]);
    assert_eq!(code, Some(1), "{out}{err}");
    assert!(out.contains("INCOMPLETE") && out.contains("of log B"), "{out}");
    assert!(out.contains(" 0 differ"), "{out}");

    // Cut before its first chunk, a log holds no step: nothing compared is not equal.
    let empty = dir().join("no-steps.mcap");
    std::fs::write(&empty, &bytes[..chunks[0].0]).expect("write");
    let (code, out, err) = cosim(&["diff", s(log()), s(&empty)]);
    assert_eq!(code, Some(1), "{out}{err}");
    assert!(out.contains("NOTHING COMPARED"), "{out}");
}

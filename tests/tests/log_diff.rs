//! `coupler::compare::compare_logs` on real MCAP logs written by the recorder: identical logs
//! are equal bit for bit; one particle's velocity changed by 1e-9 at step 7 is the first (and
//! only) difference, named by step, channel, field, component, particle id and magnitude
//! (exactly |(v + 1e-9) − v| in f64); a tolerance above it makes the logs equal; an occupancy
//! change names its staggered location and cell [i, j, k]; particle order does not matter
//! (matched by id); a truncated log lists the steps it lacks; a different scene is a note.

#[path = "record_common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};

use coupler::compare::{CompareOptions, Tolerance, compare_logs};
use coupler::record::{LogHeader, LogOptions, RecordPolicy, Recorder, RecorderOptions};
use coupler::schema::Message;

const STEPS: u64 = 10;
const PARTICLES: usize = 8;

/// Writes the synthetic run, letting `edit` change any message first.
fn write_log(path: &Path, scene: &str, mut edit: impl FnMut(u64, &mut Message)) -> PathBuf {
    let header = LogHeader::standard("thread", 1, 1, "all", Some(scene.to_string()));
    let opts = RecorderOptions {
        policy: RecordPolicy::All,
        log: LogOptions { flush_every_steps: 1, flush_interval_s: 0.0, ..LogOptions::default() },
        queue_capacity: 16,
    };
    let rec = Recorder::start(path, opts, &header).expect("recorder starts");
    for step in 0..STEPS {
        for mut m in common::step_messages(step, PARTICLES, 2, step == 0) {
            edit(step, &mut m);
            rec.record(step, step as f64 * common::DT_S, m).expect("recorded");
        }
    }
    rec.finish().expect("finishes");
    path.to_path_buf()
}

fn exact() -> CompareOptions {
    CompareOptions::default()
}

#[test]
fn identical_logs_are_equal() {
    let dir = common::test_dir("diff-same");
    let a = write_log(&dir.join("a.mcap"), common::SCENE, |_, _| {});
    let b = write_log(&dir.join("b.mcap"), common::SCENE, |_, _| {});
    let r = compare_logs(&a, &b, exact()).expect("compares");
    println!("{}", r.to_text());
    assert!(r.equal, "{}", r.to_text());
    assert_eq!(r.first, None);
    assert_eq!((r.common_steps, r.differing_steps, r.differing_values), (STEPS, 0, 0));
    assert!(r.steps_only_in_a.is_empty() && r.steps_only_in_b.is_empty());
    assert!(r.notes.is_empty(), "{:?}", r.notes);
    // Every value was compared: 8 particles × 3 components × 10 steps of velocities.
    let vel = r.fields.iter().find(|f| f.field == "velocities_m_s").expect("velocities compared");
    assert_eq!(vel.compared, (3 * PARTICLES) as u64 * STEPS);
    let q = r.fields.iter().find(|f| f.field == "orientations").expect("orientations compared");
    assert_eq!(q.compared, (4 * PARTICLES) as u64 * STEPS);
    for field in ["centre.fraction", "face_y.fraction", "force_n", "torque_n_m", "cfl", "t_s"] {
        assert!(r.fields.iter().any(|f| f.field == field && f.compared > 0), "{field}");
    }
}

#[test]
fn one_velocity_differing_at_step_7_is_named_and_tolerated() {
    let dir = common::test_dir("diff-vel");
    let a = write_log(&dir.join("a.mcap"), common::SCENE, |_, _| {});
    let (id, comp) = (5usize, 1usize);
    let mut original = 0.0;
    let b = write_log(&dir.join("b.mcap"), common::SCENE, |step, m| {
        if let (7, Message::Kinematics(k)) = (step, m) {
            original = k.velocities_m_s.0[3 * id + comp];
            k.velocities_m_s.0[3 * id + comp] += 1e-9;
        }
    });
    let expected = ((original + 1e-9) - original).abs();

    let r = compare_logs(&a, &b, exact()).expect("compares");
    println!("{}", r.to_text());
    assert!(!r.equal);
    assert_eq!((r.differing_steps, r.differing_values), (1, 1));
    let d = r.first.as_ref().expect("a first difference");
    assert_eq!(d.step, 7);
    assert_eq!(d.channel, "/dem/kinematics");
    assert_eq!(d.field, "velocities_m_s");
    assert_eq!(d.component.as_deref(), Some("y"));
    assert_eq!(d.particle_id, Some(id as u32));
    assert_eq!(d.magnitude, expected);
    assert!((d.magnitude - 1e-9).abs() < 1e-15, "{}", d.magnitude);
    let text = r.to_text();
    assert!(text.contains("step 7") && text.contains("particle id 5"), "{text}");
    let vel = r.fields.iter().find(|f| f.field == "velocities_m_s").expect("stats");
    assert_eq!((vel.differing, vel.differing_steps, vel.max_magnitude), (1, 1, expected));

    // The JSON form carries the same.
    let json: serde_json::Value = serde_json::from_str(&r.to_json()).expect("JSON parses");
    assert_eq!(json["first"]["step"], 7);
    assert_eq!(json["first"]["particle_id"], 5);
    assert_eq!(json["first"]["magnitude"].as_f64(), Some(expected));

    // Tolerances above the difference: equal; below: still different.
    for (abs, rel, equal) in [(2e-9, 0.0, true), (0.0, 1e-6, true), (5e-10, 0.0, false)] {
        let opts = CompareOptions { tolerance: Tolerance { abs, rel }, ..exact() };
        let r = compare_logs(&a, &b, opts).expect("compares");
        assert_eq!(r.equal, equal, "abs {abs} rel {rel}: {}", r.to_text());
    }
}

#[test]
fn occupancy_order_truncation_and_scene() {
    let dir = common::test_dir("diff-misc");
    let a = write_log(&dir.join("a.mcap"), common::SCENE, |_, _| {});

    // An occupancy fraction at step 3: named by location and cell.
    let mut cell = 0;
    let b = write_log(&dir.join("occ.mcap"), common::SCENE, |step, m| {
        if let (3, Message::Occupancy(o)) = (step, m) {
            o.face_y.fraction.0[1] *= 0.5;
            cell = o.face_y.cell.0[1];
        }
    });
    let r = compare_logs(&a, &b, exact()).expect("compares");
    let d = r.first.as_ref().expect("differs");
    assert_eq!((d.step, d.field.as_str()), (3, "face_y.fraction"));
    let c = d.cell.as_ref().expect("a cell");
    assert_eq!((c.location.as_str(), c.index), ("face_y", cell));
    // face_y grid is 16 × 25 × 16.
    assert_eq!(c.ijk, [cell % 16, (cell / 16) % 25, cell / (16 * 25)]);
    assert_eq!(d.particle_id, Some(0), "entry 1 belongs to particle 0 (2 entries each)");

    // Particles in reverse order with the same values (and the occupancy's particle indices
    // renumbered to match): equal, because particles are matched by id.
    let b = write_log(&dir.join("rev.mcap"), common::SCENE, |_, m| match m {
        Message::Kinematics(k) => {
            let n = k.ids.len();
            k.ids.0.reverse();
            for (arr, w) in [
                (&mut k.positions_m.0, 3),
                (&mut k.velocities_m_s.0, 3),
                (&mut k.angular_velocities_rad_s.0, 3),
                (&mut k.orientations.0, 4),
            ] {
                let v: Vec<f64> =
                    (0..n).rev().flat_map(|i| arr[w * i..w * i + w].to_vec()).collect();
                *arr = v;
            }
        }
        Message::Occupancy(o) => {
            for s in [&mut o.centre, &mut o.face_x, &mut o.face_y, &mut o.face_z] {
                for p in s.particle.0.iter_mut() {
                    *p = PARTICLES as u32 - 1 - *p;
                }
            }
        }
        _ => {}
    });
    let r = compare_logs(&a, &b, exact()).expect("compares");
    assert!(r.equal, "{}", r.to_text());

    // A log cut after 6 steps (a killed writer) and a different scene.
    let full = std::fs::read(&a).expect("log");
    let other = write_log(&dir.join("scene.mcap"), "name = \"other\"\n", |_, _| {});
    let r = compare_logs(&a, &other, exact()).expect("compares");
    assert!(r.equal, "a scene difference is a note only");
    assert!(r.notes.iter().any(|n| n.contains("scenes differ")), "{:?}", r.notes);
    let cut = dir.join("cut.mcap");
    // Find the longest prefix that holds exactly steps 0..=5.
    let mut found = false;
    for len in (full.len() / 3..full.len()).rev().step_by(97) {
        std::fs::write(&cut, &full[..len]).expect("write cut");
        let r = compare_logs(&a, &cut, exact()).expect("compares");
        // A prefix never differs in a value; the step cut in the middle lacks messages.
        for f in r.fields.iter().filter(|f| f.differing > 0) {
            assert_eq!(f.field, "(message)", "cut at {len}: {}", r.to_text());
        }
        if r.steps_only_in_a.len() == 1 && r.steps_only_in_a[0][1] == STEPS - 1 {
            let first_missing = r.steps_only_in_a[0][0];
            assert!(!r.equal, "steps missing on one side make the logs different");
            assert!(r.notes.iter().any(|n| n.contains("truncated")), "{:?}", r.notes);
            let common_only = CompareOptions { require_same_steps: false, ..exact() };
            let r2 = compare_logs(&a, &cut, common_only).expect("compares");
            assert!(r2.equal && r2.common_steps >= first_missing, "{}", r2.to_text());
            found = true;
            break;
        }
    }
    assert!(found, "some prefix of the log lacks its last steps");
}

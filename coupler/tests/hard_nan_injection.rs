//! Hard case 8 of issue 8: a NaN or an Inf injected into one side's output mid-run. The DEM
//! side is an external backend, tests/python/faulty_dem.py (modes `nan`, `inf`); the fluid
//! side is the real `cosim worker fluid` behind tests/python/faulty_proxy.py, which passes
//! every frame through and corrupts the loads of one step. Expected, in thread mode (the other
//! side on a thread) and process mode (both sides children): the run stops at the injected
//! step with exit 3 and `error: SIDE side, step N: FIELD of particle ID is NaN|inf`; the log
//! is finalized and readable, holds every step before the fault and one `/fault` message
//! naming side, step, kind `NonFinite`, field, particle and value, and `cosim inspect --json`
//! reports it as `first_fault`; with the flight recorder (`policy = "flight"`, K steps) the log
//! holds exactly the K complete steps before the fault. Source: the coupler's message checks
//! (coupler/src/checks.rs). Not provoked: the fluid solver's own non-finite check
//! (FluidError::BadValue, naming the cell). An absurd `dt_max_s` does not make the built-in
//! fluid blow up, because the adaptive Δt recovers after one step (0.2 s requested: 14 952
//! steps, no fault), and an unstable coupling is stopped earlier by the Δt floor (see
//! hard_density_ratio.rs).

mod hard_common;

use coupler::schema::{FaultKind, Side};
use hard_common::{MODES, box_scene, inspect_json, read_log, run, scratch, sphere};

/// Two spheres (in prescribed motion when the Python DEM runs them); `fault` injected at step
/// `at` into the output of `side`.
fn scene(side: Side, fault: &str, at: u64, recording: &str) -> String {
    let python = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/python");
    let particles = format!(
        "{}velocity_m_s = [0.01, 0.0, 0.0]\n{}velocity_m_s = [0.0, 0.005, 0.0]\n",
        sphere(1, 0.006, 1500.0, [0.0083, 0.004, 0.0078]),
        sphere(8, 0.006, 1500.0, [0.004, 0.011, 0.012])
    );
    let transport = match side {
        Side::Dem => format!(
            "[transport.dem]\nprocess = [\"python3\", \"{python}/faulty_dem.py\", \"{fault}\", \
             \"{at}\"]\n"
        ),
        _ => format!(
            "[transport.fluid]\nprocess = [\"python3\", \"{python}/faulty_proxy.py\", \
             \"{fault}\", \"{at}\", \"{}\", \"worker\", \"fluid\"]\n",
            env!("CARGO_BIN_EXE_cosim")
        ),
    };
    box_scene(
        &format!("hard-{fault}"),
        0.001,
        [16, 16, 16],
        1e-3,
        &particles,
        "duration_s = 0.02\ndt_max_s = 1e-3",
        &transport,
    )
    .replace("[recording]\npolicy = \"all\"", recording)
}

struct Expect {
    side: Side,
    fault: &'static str,
    field: &'static str,
    particle: u32,
    shown: &'static str,
}

const CASES: [Expect; 4] = [
    Expect {
        side: Side::Dem,
        fault: "nan",
        field: "kinematics.velocities_m_s",
        particle: 8,
        shown: "NaN",
    },
    Expect {
        side: Side::Dem,
        fault: "inf",
        field: "kinematics.angular_velocities_rad_s",
        particle: 1,
        shown: "inf",
    },
    Expect { side: Side::Fluid, fault: "nan", field: "loads.force_n", particle: 8, shown: "NaN" },
    Expect { side: Side::Fluid, fault: "inf", field: "loads.force_n", particle: 1, shown: "inf" },
];

#[test]
fn a_non_finite_value_stops_the_run_at_its_step_naming_side_field_and_particle() {
    let dir = scratch("nan");
    let at = 3;
    for e in CASES {
        for mode in MODES {
            let tag = format!("{}-{}-{mode}", e.side, e.fault);
            let all = "[recording]\npolicy = \"all\"";
            let o = run(&dir, &tag, &scene(e.side, e.fault, at, all), mode);
            println!("[{tag}] exit {:?}\n{}", o.code, o.stderr);
            assert_eq!(o.code, Some(3), "{tag}: a runtime fault exits 3: {}", o.stderr);
            let want = format!(
                "error: {} side, step {at}: {} of particle {} is {}",
                e.side, e.field, e.particle, e.shown
            );
            assert!(o.stderr.contains(&want), "{tag}: stderr must say {want:?}: {}", o.stderr);
            assert!(!o.stderr.contains("panicked"), "{tag}: no panic");

            let log = read_log(&o.log());
            assert!(log.complete, "{tag}: the log is finalized");
            let steps: Vec<u64> = log.steps.iter().map(|s| s.step).collect();
            assert_eq!(steps, (0..at).collect::<Vec<_>>(), "{tag}: every step before the fault");
            // The initial state plus one kinematics message per complete step, all finite.
            assert_eq!(log.kinematics.len() as u64, at + 1, "{tag}: kinematics messages");
            for k in &log.kinematics {
                assert!(k.velocities_m_s.as_slice().iter().all(|v| v.is_finite()), "{tag}");
            }
            assert_eq!(log.faults.len(), 1, "{tag}: one fault");
            let f = &log.faults[0];
            assert_eq!((f.side, f.step, f.kind), (e.side, at, FaultKind::NonFinite), "{tag}");
            assert_eq!(f.field.as_deref(), Some(e.field), "{tag}");
            assert_eq!(f.particle, Some(e.particle), "{tag}");
            let v = f.value.expect("the fault carries the value");
            assert!(if e.fault == "nan" { v.is_nan() } else { v == f64::INFINITY }, "{tag}: {v}");

            let report = inspect_json(&o.log());
            let ff = &report["first_fault"];
            assert_eq!(ff["side"], e.side.to_string(), "{tag}: {ff}");
            assert_eq!(ff["step"], at, "{tag}: {ff}");
            assert_eq!(ff["field"], e.field, "{tag}: {ff}");
            assert_eq!(ff["particle"], e.particle, "{tag}: {ff}");
            assert_eq!(report["complete"], true, "{tag}");
        }
    }
}

#[test]
fn the_flight_recorder_keeps_the_last_k_steps_before_the_fault() {
    let dir = scratch("nan-flight");
    let (at, k) = (6, 2);
    let recording = format!("[recording]\npolicy = \"flight\"\nflight_steps = {k}");
    for mode in MODES {
        let tag = format!("flight-{mode}");
        let o = run(&dir, &tag, &scene(Side::Dem, "nan", at, &recording), mode);
        println!("[{tag}] exit {:?}\n{}", o.code, o.stderr);
        assert_eq!(o.code, Some(3), "{tag}: {}", o.stderr);
        let log = read_log(&o.log());
        assert!(log.complete, "{tag}: the log is finalized");
        let steps: Vec<u64> = log.steps.iter().map(|s| s.step).collect();
        assert_eq!(steps, ((at - k)..at).collect::<Vec<_>>(), "{tag}: the last {k} steps");
        let kin: Vec<u64> = log.kinematics.iter().map(|m| m.step).collect();
        assert_eq!(kin.len() as u64, k, "{tag}: kinematics of the held steps: {kin:?}");
        assert_eq!(log.faults.len(), 1, "{tag}");
        assert_eq!((log.faults[0].side, log.faults[0].step), (Side::Dem, at), "{tag}");
        assert_eq!(log.faults[0].particle, Some(8), "{tag}");
    }
}

//! Deterministic coupling messages for the schema/recording tests (no solver needed to test
//! the log: these are messages of the real types with reproducible, awkward values).

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use coupler::schema::foxglove::{field_grid, particles_scene_update};
use coupler::schema::{
    DemDiagnostics, F64Array, Fault, FaultKind, FluidDiagnostics, HydroLoads, Message, Occupancy,
    ParticleKinematics, Side, SparseFractions, StepControl, U32Array,
};

/// splitmix64: a reproducible stream of u64.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }
}

/// Fluid time step of the synthetic run, s.
pub const DT_S: f64 = 1e-3;

pub fn step_control(step: u64) -> StepControl {
    StepControl { step, t_s: step as f64 * DT_S, dt_s: DT_S, n_sub: 20 + (step % 3) as u32 }
}

pub fn kinematics(step: u64, n: usize) -> ParticleKinematics {
    let mut r = Rng::new(1000 + step);
    let mut pos = Vec::with_capacity(3 * n);
    let mut vel = Vec::with_capacity(3 * n);
    let mut omega = Vec::with_capacity(3 * n);
    let mut q = Vec::with_capacity(4 * n);
    for _ in 0..n {
        for _ in 0..3 {
            pos.push(r.range(0.0, 0.1));
            vel.push(r.range(-0.05, 0.05));
            omega.push(r.range(-3.0, 3.0));
        }
        let (a, b, c, d) =
            (r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0));
        let norm = (a * a + b * b + c * c + d * d).sqrt();
        q.extend_from_slice(&[a / norm, b / norm, c / norm, d / norm]);
    }
    ParticleKinematics {
        step,
        ids: U32Array((0..n as u32).collect()),
        positions_m: F64Array(pos),
        velocities_m_s: F64Array(vel),
        angular_velocities_rad_s: F64Array(omega),
        orientations: F64Array(q),
    }
}

fn sparse(r: &mut Rng, dims: [u32; 3], n: usize, per_particle: usize) -> SparseFractions {
    let cells = dims[0] * dims[1] * dims[2];
    let mut s = SparseFractions { dims, ..Default::default() };
    for p in 0..n as u32 {
        let base = (r.next_u64() % u64::from(cells)) as u32;
        for k in 0..per_particle as u32 {
            s.particle.0.push(p);
            s.cell.0.push((base + k) % cells);
            s.fraction.0.push(if k % 3 == 0 { 1.0 } else { r.unit().max(1e-300) });
        }
    }
    s
}

/// Occupancy with `per_particle` entries per particle and location.
pub fn occupancy(step: u64, n: usize, per_particle: usize) -> Occupancy {
    let mut r = Rng::new(2000 + step);
    Occupancy {
        step,
        centre: sparse(&mut r, [16, 24, 16], n, per_particle),
        face_x: sparse(&mut r, [16, 24, 16], n, per_particle),
        face_y: sparse(&mut r, [16, 25, 16], n, per_particle),
        face_z: sparse(&mut r, [16, 24, 16], n, per_particle),
    }
}

pub fn loads(step: u64, n: usize) -> HydroLoads {
    let mut r = Rng::new(3000 + step);
    HydroLoads {
        step,
        ids: U32Array((0..n as u32).collect()),
        force_n: F64Array((0..3 * n).map(|_| r.range(-1e-3, 1e-3)).collect()),
        torque_n_m: F64Array((0..3 * n).map(|_| r.range(-1e-6, 1e-6)).collect()),
    }
}

/// The `cfl` of step `step` (so tests can compute the expected summaries).
pub fn cfl_of(step: u64) -> f64 {
    0.2 + 0.01 * ((step * 7) % 11) as f64
}

pub fn fluid_diag(step: u64) -> FluidDiagnostics {
    let mut stage = BTreeMap::new();
    stage.insert("advance".to_string(), 1e-3 * (1.0 + step as f64));
    stage.insert("pressure".to_string(), 5e-4);
    FluidDiagnostics {
        step,
        cfl: cfl_of(step),
        max_div_1_s: 1e-12 * (step + 1) as f64,
        poisson_iters: (step % 5) as u32,
        poisson_residual: 1e-10,
        ke_j: 1e-4 * step as f64,
        stage_time_s: stage,
    }
}

pub fn dem_diag(step: u64) -> DemDiagnostics {
    let mut stage = BTreeMap::new();
    stage.insert("contacts".to_string(), 2e-4);
    DemDiagnostics {
        step,
        contact_count: 100 + step,
        max_overlap_ratio: 0.001 * step as f64,
        n_sub: 20 + (step % 3) as u32,
        stage_time_s: stage,
    }
}

pub fn fault(step: u64) -> Fault {
    Fault {
        side: Side::Dem,
        step,
        kind: FaultKind::OverlapExceeded,
        detail: "overlap 0.21 of the smaller radius exceeds the limit 0.1".to_string(),
        particle: Some(17),
        cell: None,
        field: Some("positions_m".to_string()),
        value: Some(0.21),
    }
}

pub fn viz_particles(step: u64, n: usize) -> Message {
    let k = kinematics(step, n);
    let diam: Vec<f64> = (0..n).map(|i| [0.005, 0.010, 0.015][i % 3]).collect();
    let class: Vec<u32> = (0..n as u32).map(|i| i % 3).collect();
    let t = step as f64 * DT_S;
    Message::VizParticles(
        particles_scene_update(t, "world", &k.positions_m, &k.orientations, &diam, &class)
            .expect("consistent lengths"),
    )
}

pub fn viz_grid(step: u64) -> Message {
    let (cols, rows) = (16u32, 24u32);
    let values: Vec<f32> = (0..cols * rows).map(|i| (i as f32 * 0.01).sin()).collect();
    Message::VizGrid(
        field_grid(
            step as f64 * DT_S,
            "world",
            "u_x",
            [0.0, 0.0, 0.05],
            [0.00625, 0.00625],
            cols,
            rows,
            &values,
        )
        .expect("consistent lengths"),
    )
}

/// Every message of one full coupling step, in the order the driver sends them.
pub fn step_messages(step: u64, n: usize, per_particle: usize, viz: bool) -> Vec<Message> {
    let mut v = vec![
        Message::Step(step_control(step)),
        Message::Loads(loads(step, n)),
        Message::Kinematics(kinematics(step, n)),
        Message::Occupancy(occupancy(step, n, per_particle)),
        Message::FluidDiagnostics(fluid_diag(step)),
        Message::DemDiagnostics(dem_diag(step)),
    ];
    if viz {
        v.push(viz_particles(step, n));
        v.push(viz_grid(step));
    }
    v
}

/// A fresh, empty directory for one test's files.
pub fn test_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cosim-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir is writable");
    dir
}

/// A small scene file to attach.
pub const SCENE: &str = "# synthetic scene for the recording tests\nname = \"record-test\"\n[fluid]\ncells = [16, 24, 16]\n";

/// Runs `tests/python/check_mcap.py LOG EXPECT` (the PyPI `mcap` and `jsonschema` packages;
/// with `foxglove_npm`, also node and npm `@foxglove/schemas`) and fails the test on any failed
/// check, or with an install hint when python3 or a package is missing. Nothing is skipped.
pub fn run_python_check(
    log: &std::path::Path,
    expect: &serde_json::Value,
    foxglove_npm: Option<&std::path::Path>,
) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let script = root.join("python/check_mcap.py");
    let expect_path = log.with_extension("expect.json");
    std::fs::write(&expect_path, expect.to_string()).expect("write expectations");
    let mut cmd = std::process::Command::new("python3");
    cmd.arg(&script).arg(log).arg(&expect_path);
    if let Some(npm) = foxglove_npm {
        cmd.arg("--foxglove-npm").arg(npm);
    }
    let out = cmd.output().unwrap_or_else(|e| {
        panic!(
            "cannot run python3 ({e}): this test needs Python 3 with the PyPI packages in \
             tests/python/requirements.txt; install with: python3 -m pip install -r tests/python/requirements.txt"
        )
    });
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}{stderr}");
    match out.status.code() {
        Some(0) => {}
        Some(2) => panic!("a third-party tool is missing:\n{stdout}{stderr}"),
        _ => panic!("third-party checks failed:\n{stdout}{stderr}"),
    }
    assert!(stdout.contains(" passed, 0 failed"), "{stdout}");
}

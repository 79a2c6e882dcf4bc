//! The LIGGGHTS peer: the repository's inputs (embedded), reduced variants of them, running the
//! `liggghts` binary (1 process or `mpirun -np P`), and reading its timings and dumps.
//!
//! LIGGGHTS uses z as vertical; the project uses y. [`to_project_axes`] maps (x, y, z)_LIGGGHTS
//! to (x, z, y)_project (a reflection, under which the contact physics is invariant).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::DemError;
use crate::particles::{Particles, Vec3};

/// `peers/liggghts/in.lattice_drop`, unchanged.
pub const IN_LATTICE_DROP: &str = include_str!("../../peers/liggghts/in.lattice_drop");
/// `peers/liggghts/in.seed_bed`, unchanged.
pub const IN_SEED_BED: &str = include_str!("../../peers/liggghts/in.seed_bed");

/// How to install the peer (printed in every error about a missing binary).
pub const INSTALL_HINT: &str = "install LIGGGHTS 3.8 with `apt-get update && apt-get install -y liggghts` (Debian bookworm package `liggghts`, binary /usr/bin/liggghts; `mpirun` comes from openmpi-bin, pulled in by the package)";

/// One "Loop time of T on P procs for S steps with N atoms" line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopTime {
    /// Wall time of the run, s.
    pub time_s: f64,
    /// MPI processes.
    pub procs: usize,
    /// Steps.
    pub steps: u64,
    /// Atoms.
    pub atoms: u64,
}

impl LoopTime {
    /// Particle-steps per second, N S / T.
    pub fn particle_steps_per_s(&self) -> f64 {
        self.atoms as f64 * self.steps as f64 / self.time_s
    }
}

/// The `liggghts` binary on PATH, or an error saying how to install it.
pub fn find_binary() -> Result<PathBuf, DemError> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        let c = dir.join("liggghts");
        if c.is_file() {
            return Ok(c);
        }
    }
    Err(DemError::Peer { reason: format!("the `liggghts` binary is not on PATH; {INSTALL_HINT}") })
}

/// Runs `input` (text) in `workdir` on `procs` processes (1 = plain, > 1 = `mpirun
/// --allow-run-as-root -np procs`); returns every loop-time line and the standard output.
pub fn run(input: &str, workdir: &Path, procs: usize) -> Result<(Vec<LoopTime>, String), DemError> {
    let bin = find_binary()?;
    std::fs::create_dir_all(workdir).map_err(|e| DemError::Peer {
        reason: format!("cannot create {}: {e}", workdir.display()),
    })?;
    let file = workdir.join("in.generated");
    std::fs::write(&file, input)
        .map_err(|e| DemError::Peer { reason: format!("cannot write {}: {e}", file.display()) })?;
    let mut cmd = if procs > 1 {
        let mut c = Command::new("mpirun");
        c.args(["--allow-run-as-root", "-np", &procs.to_string()]).arg(&bin);
        c
    } else {
        Command::new(&bin)
    };
    cmd.args(["-in", "in.generated", "-echo", "none", "-log", "none"]).current_dir(workdir);
    let out = cmd.output().map_err(|e| DemError::Peer {
        reason: format!(
            "cannot start {} ({e}); {INSTALL_HINT}",
            if procs > 1 { "mpirun" } else { "liggghts" }
        ),
    })?;
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    if !out.status.success() || stdout.contains("ERROR") {
        let tail: Vec<&str> = stdout.lines().rev().take(15).collect();
        return Err(DemError::Peer {
            reason: format!(
                "liggghts exited with {} in {}; last output:\n{}\n{}",
                out.status,
                workdir.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join("\n"),
                String::from_utf8_lossy(&out.stderr)
            ),
        });
    }
    Ok((parse_loop_times(&stdout), stdout))
}

/// Parses the "Loop time of T on P procs for S steps with N atoms" lines.
pub fn parse_loop_times(stdout: &str) -> Vec<LoopTime> {
    let mut v = Vec::new();
    for line in stdout.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        if w.len() >= 12
            && w[0] == "Loop"
            && w[1] == "time"
            && w[2] == "of"
            && let (Ok(t), Ok(p), Ok(s), Ok(n)) =
                (w[3].parse(), w[5].parse(), w[8].parse(), w[11].parse())
        {
            v.push(LoopTime { time_s: t, procs: p, steps: s, atoms: n });
        }
    }
    v
}

/// Replaces one line that starts with `prefix` (must exist exactly once).
fn replace_line(input: &str, prefix: &str, new: &str) -> Result<String, DemError> {
    let hits = input.lines().filter(|l| l.starts_with(prefix)).count();
    if hits != 1 {
        return Err(DemError::Peer {
            reason: format!(
                "expected one line starting with '{prefix}' in the peer input, found {hits}"
            ),
        });
    }
    Ok(input
        .lines()
        .map(|l| if l.starts_with(prefix) { new.to_string() } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n")
}

/// The lattice-drop input with a horizontal box of `box_xy_m` (0.1 = the original) and the two
/// runs of `settle_steps` and `timed_steps`; appends a full-precision dump of the final
/// positions to `dump_file` (relative to the working directory).
pub fn lattice_drop_input(
    box_xy_m: f64,
    settle_steps: u64,
    timed_steps: u64,
    dump_file: &str,
) -> Result<String, DemError> {
    let mut s = replace_line(
        IN_LATTICE_DROP,
        "region reg block",
        &format!("region reg block 0 {box_xy_m} 0 {box_xy_m} 0 0.12 units box"),
    )?;
    s = replace_line(
        &s,
        "region fill block",
        &format!("region fill block 0 {box_xy_m} 0 {box_xy_m} 0.001 0.1 units box"),
    )?;
    s = replace_line(&s, "run 30000", &format!("run {settle_steps}"))?;
    s = replace_line(&s, "run 10000", &format!("run {timed_steps}"))?;
    s.push_str(&final_dump(dump_file));
    Ok(s)
}

fn final_dump(dump_file: &str) -> String {
    format!(
        "dump dfinal all custom 1 {dump_file} id type x y z radius vx vy vz\ndump_modify dfinal format \"%d %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g\"\nrun 0\n"
    )
}

/// The lattice points of `in.lattice_drop` for a horizontal box `box_xy_m`, in LIGGGHTS axes:
/// sc lattice 0.0052 m from the origin, x, y in [0, box) and z in [0.001, 0.1].
pub fn lattice_points(box_xy_m: f64) -> Vec<Vec3> {
    let a = 0.0052;
    let mut v = Vec::new();
    // LIGGGHTS orders atoms by z, then y, then x within the box.
    for k in 0..100 {
        let z = k as f64 * a;
        if z > 0.1 {
            break;
        }
        if z < 0.001 {
            continue;
        }
        for j in 0..100 {
            let y = j as f64 * a;
            if y >= box_xy_m {
                break;
            }
            for i in 0..100 {
                let x = i as f64 * a;
                if x >= box_xy_m {
                    break;
                }
                v.push(Vec3::new(x, y, z));
            }
        }
    }
    v
}

/// The seed-bed physics of `in.seed_bed` applied to an existing bed read from the LIGGGHTS data
/// file `data_file` (see [`write_data`], which also sets the box), timed over `timed_steps`.
pub fn seed_bed_timing_input(data_file: &str, timed_steps: u64) -> Result<String, DemError> {
    let mut out = Vec::new();
    for l in IN_SEED_BED.lines() {
        let skip = l.starts_with("region reg block")
            || l.starts_with("create_box")
            || l.starts_with("fix pts")
            || l.starts_with("fix pdd")
            || l.starts_with("region ins")
            || l.starts_with("fix ins")
            || l.starts_with("run ");
        if l.starts_with("create_box") {
            out.push(format!("read_data {data_file}"));
        }
        if !skip {
            out.push(l.to_string());
        }
    }
    out.push(format!("run {timed_steps}"));
    Ok(out.join("\n") + "\n")
}

/// Writes balls (project axes, y vertical) as a LIGGGHTS granular data file (z vertical),
/// box [min, max] in project axes; atom types are `class + 1`.
pub fn write_data(p: &Particles, min_m: &Vec3, max_m: &Vec3, path: &Path) -> Result<(), DemError> {
    use std::fmt::Write as _;
    let n_types = p.class.iter().copied().max().unwrap_or(0) as usize + 1;
    let mut s = String::new();
    let _ = writeln!(s, "LIGGGHTS data file written by dem::liggghts::write_data\n");
    let _ = writeln!(s, "{} atoms\n{} atom types\n", p.len(), n_types.max(3));
    let _ = writeln!(
        s,
        "{} {} xlo xhi\n{} {} ylo yhi\n{} {} zlo zhi\n",
        min_m.x, max_m.x, min_m.z, max_m.z, min_m.y, max_m.y
    );
    let _ = writeln!(s, "Atoms\n");
    for i in 0..p.len() {
        let x = p.position_m[i];
        let d = 2.0 * p.radius_m[i];
        let rho = p.mass_kg[i] / (std::f64::consts::PI / 6.0 * d * d * d);
        // atom-ID atom-type diameter density x y z
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} {}",
            p.id[i] + 1,
            p.class[i] as usize + 1,
            d,
            rho,
            x.x,
            x.z,
            x.y
        );
    }
    std::fs::write(path, s)
        .map_err(|e| DemError::Peer { reason: format!("cannot write {}: {e}", path.display()) })
}

/// One atom of a dump: id, type, position (LIGGGHTS axes), radius, velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DumpAtom {
    /// Atom id.
    pub id: u64,
    /// Atom type.
    pub kind: u32,
    /// Position (LIGGGHTS axes), m.
    pub x_m: Vec3,
    /// Radius, m.
    pub radius_m: f64,
    /// Velocity (LIGGGHTS axes), m/s.
    pub v_m_s: Vec3,
}

/// Reads the last snapshot of a `dump custom ... id type x y z radius vx vy vz` file.
pub fn read_dump(path: &Path) -> Result<Vec<DumpAtom>, DemError> {
    let text = std::fs::read_to_string(path).map_err(|e| DemError::Peer {
        reason: format!("cannot read dump {}: {e}", path.display()),
    })?;
    let start = text.rfind("ITEM: ATOMS").ok_or_else(|| DemError::Peer {
        reason: format!("{}: no ITEM: ATOMS section", path.display()),
    })?;
    let mut atoms = Vec::new();
    for (k, line) in text[start..].lines().skip(1).enumerate() {
        let w: Vec<&str> = line.split_whitespace().collect();
        if w.len() < 9 {
            continue;
        }
        let bad = |what: &str| DemError::Peer {
            reason: format!("{} line {} of the last snapshot: bad {what}", path.display(), k + 1),
        };
        let f =
            |i: usize| -> Result<f64, DemError> { w[i].parse::<f64>().map_err(|_| bad("number")) };
        atoms.push(DumpAtom {
            id: w[0].parse().map_err(|_| bad("id"))?,
            kind: w[1].parse().map_err(|_| bad("type"))?,
            x_m: Vec3::new(f(2)?, f(3)?, f(4)?),
            radius_m: f(5)?,
            v_m_s: Vec3::new(f(6)?, f(7)?, f(8)?),
        });
    }
    atoms.sort_by_key(|a| a.id);
    Ok(atoms)
}

/// LIGGGHTS axes (z vertical) → project axes (y vertical).
pub fn to_project_axes(v: &Vec3) -> Vec3 {
    Vec3::new(v.x, v.z, v.y)
}

/// Dumped atoms as project-axis balls of density `density_kg_m3` (class = type − 1, id − 1).
pub fn dump_to_particles(atoms: &[DumpAtom], density_kg_m3: f64) -> Result<Particles, DemError> {
    let mut p = Particles::new();
    for a in atoms {
        let k = p.push_ball(
            a.id.saturating_sub(1),
            a.kind.saturating_sub(1) as u16,
            to_project_axes(&a.x_m),
            a.radius_m,
            density_kg_m3,
        )?;
        p.velocity_m_s[k] = to_project_axes(&a.v_m_s);
    }
    Ok(p)
}

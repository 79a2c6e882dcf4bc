//! `cosim run`: validate the scene, create the output folder, run the stages the scene needs
//! (bed generation, the coupled run), and write `summary.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use serde_json::json;

use super::Outcome;
use crate::CouplerError;
use crate::progress::{Progress, ProgressMode, ProgressSink};
use crate::scene::{self, LoadedScene, summary::SceneSummary, to_dem};

/// How a stage ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StageStatus {
    /// The stage ran to completion.
    Done,
}

/// One stage of a run, as written into `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct StageReport {
    /// Stage name ("bed", "coupled").
    pub name: String,
    /// How it ended.
    pub status: StageStatus,
    /// Wall time, s.
    pub wall_s: f64,
    /// Steps taken (DEM sub-steps for the bed; coupling steps for the coupled run).
    pub steps: u64,
    /// Simulated time reached, s.
    pub simulated_time_s: f64,
    /// Stage-specific results (files written, final diagnostics) or why it is not available.
    pub detail: serde_json::Value,
}

fn io_err(action: &str, path: &Path) -> impl FnOnce(std::io::Error) -> CouplerError {
    let (action, path) = (action.to_string(), path.to_path_buf());
    move |source| CouplerError::Io { action, path, source }
}

/// `cosim run SCENE [--out DIR]`.
pub(super) fn run(
    arg: &str,
    out: Option<&Path>,
    quiet: bool,
    mode: Option<crate::transport::Mode>,
) -> Result<Outcome, CouplerError> {
    let started = Instant::now();
    let loaded = scene::load(arg)?;
    SceneSummary::of(&loaded).check_memory()?;
    let dir = loaded.output_dir(out);
    let replaced = prepare_output_dir(&dir, out.is_some())?;
    let scene_copy = dir.join("scene.toml");
    std::fs::write(&scene_copy, &loaded.text).map_err(io_err("writing", &scene_copy))?;
    let mut progress =
        Progress::new(if quiet { ProgressMode::Silent } else { ProgressMode::auto() });
    println!(
        "cosim {}: running {} into {}",
        env!("CARGO_PKG_VERSION"),
        loaded.origin,
        dir.display()
    );

    if !replaced.is_empty() {
        println!(
            "cosim: replacing the previous run in {} (removed its {})",
            dir.display(),
            replaced.join(", ")
        );
    }
    let mut stages = Vec::new();
    if loaded.scene.particles.bed.is_some() {
        stages.push(bed_stage(&loaded, &dir, &mut progress)?);
    }
    if loaded.scene.physics.fluid {
        stages.push(coupled_stage(&loaded, &dir, mode, None, &mut progress)?);
    }
    finish(&loaded, &dir, started, &stages)
}

/// The files of a finished or interrupted run that describe the whole run: a new run into the
/// same folder removes them first, so that a new run that fails leaves its own log and no
/// summary or checkpoint of the old one beside it.
const RUN_FILES: [&str; 3] = ["summary.json", crate::checkpoint::FILE_NAME, "run.mcap"];

/// Creates the output folder (after the scene passed every check, so a refused scene touches
/// nothing) and removes a previous run's [`RUN_FILES`]; returns the names removed. A path that
/// is not a folder, or one that cannot be created, is invalid input naming `--out` or
/// `output.dir`.
fn prepare_output_dir(dir: &Path, from_flag: bool) -> Result<Vec<String>, CouplerError> {
    let what = if from_flag { "--out" } else { "output.dir (or the default runs/<name>)" };
    let bad = |detail: String| CouplerError::InvalidInput { what: what.into(), detail };
    if dir.exists() && !dir.is_dir() {
        return Err(bad(format!(
            "{} exists and is not a folder; name a folder (it is created if missing)",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| {
        bad(format!("cannot create the output folder {}: {e}; name another one", dir.display()))
    })?;
    let mut removed = Vec::new();
    for name in RUN_FILES {
        let path = dir.join(name);
        if path.is_file() {
            std::fs::remove_file(&path).map_err(io_err("removing the previous run's", &path))?;
            removed.push(name.to_string());
        }
    }
    Ok(removed)
}

/// `cosim run --resume DIR`: the coupled stage again, from DIR/checkpoint.bin.
pub(super) fn resume(
    dir: &Path,
    quiet: bool,
    mode: Option<crate::transport::Mode>,
) -> Result<Outcome, CouplerError> {
    let started = Instant::now();
    let path = dir.join(crate::checkpoint::FILE_NAME);
    if !path.is_file() {
        return Err(CouplerError::Checkpoint {
            path: path.display().to_string(),
            detail: format!(
                "not found: {} holds no checkpoint (the run wrote none: output.checkpoint_every_wall_s = 0, a side that offers no checkpoints, or it stopped before the first one); start it again with `cosim run`",
                dir.display()
            ),
        });
    }
    let ckpt = crate::checkpoint::Checkpoint::read(&path)?;
    let h = &ckpt.header;
    let loaded = scene::from_text(
        &h.scene_text,
        scene::SceneOrigin::File(dir.join("scene.toml")),
        Path::new(&h.scene_base_dir),
    )?;
    // The saved run's transport unless told otherwise (any of them resumes bitwise).
    use crate::transport::Mode;
    let saved =
        [Mode::InProcess, Mode::Thread, Mode::Process].into_iter().find(|m| m.name() == h.mode);
    let mode = mode.or(saved);
    println!(
        "cosim {}: resuming {} in {} from step {} (t = {} s; checkpoint written by cosim {})",
        env!("CARGO_PKG_VERSION"),
        h.scene,
        dir.display(),
        h.step,
        h.t_s,
        h.cosim_version
    );
    let mut progress =
        Progress::new(if quiet { ProgressMode::Silent } else { ProgressMode::auto() });
    let stages = vec![coupled_stage(&loaded, dir, mode, Some(Box::new(ckpt)), &mut progress)?];
    finish(&loaded, dir, started, &stages)
}

/// Prints the stage lines and writes DIR/summary.json.
fn finish(
    loaded: &LoadedScene,
    dir: &Path,
    started: Instant,
    stages: &[StageReport],
) -> Result<Outcome, CouplerError> {
    let wall_s = started.elapsed().as_secs_f64();
    for s in stages {
        match s.status {
            StageStatus::Done => println!(
                "stage {:<8} done: {} steps, {:.4} s simulated, {:.1} s wall",
                s.name, s.steps, s.simulated_time_s, s.wall_s
            ),
        }
    }
    let summary = json!({
        "cosim_version": env!("CARGO_PKG_VERSION"),
        "scene": loaded.scene.name,
        "origin": loaded.origin.to_string(),
        "output_dir": dir.display().to_string(),
        "wall_s": wall_s,
        "threads": rayon::current_num_threads(),
        "stages": stages,
        "scene_summary": SceneSummary::of(loaded),
    });
    let path = dir.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|e| CouplerError::Encode {
        message: "summary.json".into(),
        detail: e.to_string(),
    })?;
    std::fs::write(&path, text + "\n").map_err(io_err("writing", &path))?;
    println!("wrote {} ({wall_s:.1} s wall)", path.display());
    Ok(Outcome::Ok)
}

/// Bed generation: seeded random insertion, dry settling under full gravity, saved as
/// DIR/bed.csv (the `dem::bed` file format).
pub(super) fn bed_stage(
    l: &LoadedScene,
    dir: &Path,
    progress: &mut dyn ProgressSink,
) -> Result<StageReport, CouplerError> {
    let t0 = Instant::now();
    let s = &l.scene;
    let Some(bed) = s.particles.bed.as_ref() else {
        return Err(CouplerError::InvalidInput {
            what: "scene".into(),
            detail: "the bed stage needs [particles.bed]".into(),
        });
    };
    let world = to_dem::world(s, true)?;
    let law = to_dem::contact_law(s)?;
    let spec = to_dem::bed_spec(bed);
    let params = to_dem::settle_params(s, bed);
    let mut p = dem::bed::insert_random(&spec, &world)?;
    progress.note(&format!(
        "[bed] inserted {} particles at random (seed {}); settling under gravity until \
         settled (the bar's end, {} s, is the limit settle.max_time_s)",
        p.len(),
        bed.seed,
        bed.settle.max_time_s
    ));
    progress.begin("bed settling", bed.settle.max_time_s);
    let report = dem::bed::settle(&mut p, &world, &law, &params, &mut |sp| {
        progress.update(sp.time_s, sp.steps)
    })?;
    progress.end(report.time_s, report.steps);
    let g = world.gravity.vector();
    let up = if g.norm() > 0.0 { -g.normalize() } else { nalgebra::Vector3::y() };
    let stats = dem::bed::stats(&p, &world, &up)?;
    let path: PathBuf = dir.join("bed.csv");
    dem::bed::save(&p, &path)?;
    Ok(StageReport {
        name: "bed".into(),
        status: StageStatus::Done,
        wall_s: t0.elapsed().as_secs_f64(),
        steps: report.steps,
        simulated_time_s: report.time_s,
        detail: json!({
            "file": path.display().to_string(),
            "particles": p.len(),
            "dt_s": report.dt_s,
            "ke_j_per_kg": report.ke_j_per_kg,
            "contacts": report.contacts,
            "max_overlap_ratio": report.max_overlap_ratio,
            "mean_height_m": stats.mean_height_m,
            "top_m": stats.top_m,
            "mean_coordination": stats.mean_coordination,
        }),
    })
}

/// The coupled fluid–DEM run.
fn coupled_stage(
    l: &LoadedScene,
    dir: &Path,
    mode: Option<crate::transport::Mode>,
    resume: Option<Box<crate::checkpoint::Checkpoint>>,
    progress: &mut dyn ProgressSink,
) -> Result<StageReport, CouplerError> {
    // The particles start from DIR/bed.csv when the scene generated a bed.
    let opts = crate::driver::RunOptions {
        out_dir: dir.to_path_buf(),
        mode,
        handover: crate::exchange::Handover::Overwrite,
        write_summary: false,
        resume,
    };
    let s = crate::driver::run(l, &opts, progress)?;
    Ok(StageReport {
        name: "coupled".into(),
        status: StageStatus::Done,
        wall_s: s.wall_s,
        steps: s.steps,
        simulated_time_s: s.t_end_s,
        detail: serde_json::to_value(&s).unwrap_or_else(|e| json!({ "error": e.to_string() })),
    })
}

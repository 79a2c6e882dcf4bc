//! The `cosim` command line: argument parsing (clap), the subcommands, and the one place where
//! outcomes become exit codes ([`exit`]).

mod bench;
mod diff;
pub mod exit;
mod inspect;
mod replay;
mod run;
mod scenes;
mod sweep;
mod verify;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

pub use exit::{Outcome, exit_code};

/// cosim — two-way coupled fluid–particle simulation (resolved LES + soft-sphere DEM).
///
/// Scenes are TOML files in SI units; five are built in (`cosim scenes`). Exit status: 0 ok,
/// 1 a check or comparison failed, 2 invalid input or usage, 3 a backend failed at run time.
#[derive(Debug, Parser)]
#[command(name = "cosim", version, propagate_version = true, max_term_width = 100)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands of `cosim`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scene: validate it, create the output folder, run its stages, write summary.json.
    ///
    /// Stages, in order: bed generation (for a scene with `[particles.bed]`: seeded random
    /// insertion and dry DEM settling under gravity, saved as DIR/bed.csv), then the coupled
    /// fluid–DEM run (scenes with `physics.fluid = true`). A stage the build cannot run yet is
    /// reported as "not available" in the output and in summary.json. Progress goes to stderr:
    /// a bar on a terminal, a line every 5 s otherwise.
    Run {
        /// Embedded scene name (see `cosim scenes`) or path to a scene file.
        #[arg(default_value = crate::scene::embedded::DEFAULT, value_name = "NAME|FILE")]
        scene: String,
        /// Output folder (default: the scene's `output.dir`, else runs/<name>).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// No progress display (the summary lines are still printed).
        #[arg(long)]
        quiet: bool,
        /// How the two sides run (default: the scene's `transport.mode`, else thread):
        /// `thread` (each side on a thread of this process), `process` (each side in its own
        /// `cosim worker` child, speaking coupler/PROTOCOL.md over stdin/stdout) or
        /// `in-process` (both on the driver's thread).
        #[arg(long, value_enum, value_name = "MODE")]
        mode: Option<ModeArg>,
        /// Continue the run in DIR from its checkpoint (DIR/checkpoint.bin, written every
        /// `output.checkpoint_every_wall_s` and at the end), bitwise as if it had not stopped.
        /// The scene is the one saved in the checkpoint; the outputs continue in DIR and the
        /// log goes to a new segment, DIR/run-partN-from-step-S.mcap.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "out"])]
        resume: Option<PathBuf>,
    },
    /// Benchmarks that compare configurations in one run (ratios, not absolute times).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Print the JSON Schema of a process-protocol frame (see coupler/PROTOCOL.md).
    Protocol,
    /// Serve one side of a coupled run over stdin/stdout (process mode; see PROTOCOL.md).
    ///
    /// Started by `cosim run` in process mode, not by hand: it reads the `hello` frame (scene,
    /// particles), builds the built-in backend of SIDE, and answers requests until `shutdown`.
    /// Nothing but protocol frames goes to stdout; diagnostics go to stderr.
    Worker {
        /// The side to serve.
        #[arg(value_enum)]
        side: SideArg,
    },
    /// List the embedded scenes with a one-line description each.
    Scenes,
    /// Show, check or document scene files.
    #[command(subcommand)]
    Scene(SceneCommand),
    /// Run verification cases and compare them with their references.
    ///
    /// Runs the named cases (all registered cases when none is named) and prints one line per
    /// check: case, metric, value, reference, tolerance, pass. Exit status 1 if any check fails,
    /// 2 for an unknown case name (the message lists the known cases).
    Verify {
        /// Case names (default: all; `--list` shows them).
        #[arg(value_name = "CASE")]
        cases: Vec<String>,
        /// Print the checks as a JSON array of objects {case, metric, value, reference,
        /// tolerance, unit, pass, wall_s} on stdout instead of a table.
        #[arg(long)]
        json: bool,
        /// Problem size: `test` (reduced, seconds, as `cargo test` runs them) or `full` (the
        /// sizes of the verification plan).
        #[arg(long, value_enum, default_value_t = SizeArg::Full)]
        size: SizeArg,
        /// List the registered cases with their descriptions and exit.
        #[arg(long)]
        list: bool,
    },
    /// Summarise a coupling log: scene, steps, channels, diagnostics, first fault.
    ///
    /// Also reads a log whose writer was killed (no summary section, cut inside a chunk): it is
    /// summarised up to the cut and reported as truncated. Exit status 2 for a missing file, a
    /// file that is not MCAP, or an MCAP file without cosim channels.
    Inspect {
        /// The .mcap log.
        #[arg(value_name = "LOG")]
        log: PathBuf,
        /// Print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Compare two coupling logs step by step, per channel and field.
    ///
    /// Compares step control, kinematics, occupancy, loads, diagnostics scalars and faults
    /// (not wall-clock stage timings, not the visualisation channels); particles are matched by
    /// id, occupancy entries by (particle, cell). The report names the first difference: step,
    /// channel, field, particle id or cell, both values and |A-B|. Exit status 0 when equal
    /// within the tolerance, 1 when they differ, 2 for bad input.
    Diff {
        /// First log.
        #[arg(value_name = "A")]
        a: PathBuf,
        /// Second log.
        #[arg(value_name = "B")]
        b: PathBuf,
        /// Print the report as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Absolute tolerance, in each field's unit: values are equal when
        /// |a-b| <= abs + rel*max(|a|,|b|). Default 0 (with rel 0: bit-exact).
        #[arg(long, value_name = "X", default_value_t = 0.0, allow_negative_numbers = true)]
        abs_tol: f64,
        /// Relative tolerance (dimensionless), see --abs-tol. Default 0.
        #[arg(long, value_name = "Y", default_value_t = 0.0, allow_negative_numbers = true)]
        rel_tol: f64,
        /// Compare only these channels (repeatable): a topic such as /dem/kinematics, or one of
        /// step, kinematics, occupancy, loads, fluid-diagnostics, dem-diagnostics, fault.
        #[arg(long = "channel", value_name = "CHANNEL")]
        channels: Vec<String>,
        /// Compare the steps (and channels) both logs have; steps on one side only are listed
        /// but do not make the logs different.
        #[arg(long)]
        common_steps: bool,
    },
    /// Replay one side of a coupling log with a fresh backend and compare with the log.
    ///
    /// Feeds the recorded inputs of the DEM side (step control, loads) or of the fluid side
    /// (step control; kinematics and occupancy into the exchange), step by step, to a backend
    /// built from the scene and particles attached to the log, and compares its outputs with
    /// the recorded ones as `cosim diff` does (labels `log` and `replay`). `--scene` replaces
    /// the attached scene (to see what a changed parameter does); the particles still come from
    /// the log. The log must record every step (policy "all" or "exchange"); a truncated log
    /// is replayed up to its last complete step. Exit status 0 when the replay reproduces the
    /// log, 1 when it differs (the report names the first step, particle or cell, field and
    /// size), 2 for bad input, 3 when the backend fails.
    Replay {
        /// The .mcap log written by `cosim run`.
        #[arg(value_name = "LOG")]
        log: PathBuf,
        /// The side to replay.
        #[arg(long, value_enum, value_name = "SIDE")]
        drive: DriveArg,
        /// A scene file (or embedded scene name) replacing the scene attached to the log.
        #[arg(long, value_name = "FILE")]
        scene: Option<PathBuf>,
        /// Print the comparison report as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// The replayed backend: `in-process` (this build's adapter, the default), `worker`
        /// (`cosim worker SIDE` as a child process) or a command speaking PROTOCOL.md, e.g.
        /// "python3 my_dem.py" (split at whitespace).
        #[arg(long, value_name = "BACKEND")]
        backend: Option<String>,
        /// Absolute tolerance, as in `cosim diff`. Default 0 (with rel 0: bit-exact).
        #[arg(long, value_name = "X", default_value_t = 0.0, allow_negative_numbers = true)]
        abs_tol: f64,
        /// Relative tolerance, as in `cosim diff`. Default 0.
        #[arg(long, value_name = "Y", default_value_t = 0.0, allow_negative_numbers = true)]
        rel_tol: f64,
    },
}

/// `cosim scene …`
#[derive(Debug, Subcommand)]
pub enum SceneCommand {
    /// Print an embedded scene's TOML (to copy and edit: `cosim scene show NAME > my.toml`).
    Show {
        /// Embedded scene name (see `cosim scenes`).
        name: String,
    },
    /// Validate a scene; print `ok` and a summary, or every problem found (exit status 2).
    ///
    /// The summary gives the cells, the particles per size class, the solid fraction, the
    /// oscillation amplitude (and its Shields-number derivation), the contact time and DEM
    /// step, the estimated fluid step and DEM sub-steps per fluid step, and estimated memory.
    Check {
        /// Path to a scene file, or an embedded scene name.
        #[arg(value_name = "FILE|NAME")]
        scene: String,
    },
    /// Print the scene-file reference (every key, type, default and meaning) as Markdown.
    Reference,
    /// Print the JSON Schema of scene files (for editors with TOML schema support).
    Schema,
}

/// Problem size of `cosim verify`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SizeArg {
    /// Reduced sizes (seconds per case).
    Test,
    /// The sizes of the verification plan.
    Full,
}

/// `cosim bench …`
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Process mode and recording against thread mode without recording, on the quick
    /// sheet-flow scene (bed generated once; the repeats are interleaved; medians compared).
    /// Targets: process ≤ 1.10×, recording every exchange ≤ 1.05×.
    Transport {
        /// Coupling steps per run (of 1 ms).
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
        steps: u64,
        /// Runs of each case.
        #[arg(long, default_value_t = 3, value_parser = at_least_one)]
        repeats: usize,
        /// Print the results as JSON.
        #[arg(long)]
        json: bool,
        /// Chunk compression of the recording case: "zstd", "zstd:LEVEL", "lz4" or "none"
        /// (default: the scene's `recording.compression`).
        #[arg(long, value_name = "C", value_parser = parse_compression)]
        compression: Option<crate::record::LogCompression>,
        /// Run only these cases beside the baseline `thread`: comma-separated among
        /// `record`, `process` (default: both).
        #[arg(long, value_name = "LIST", value_delimiter = ',')]
        cases: Vec<TransportCaseArg>,
    },
    /// Speed against error: run each case over a ladder of settings and record, per run, the
    /// settings, the error against the case's reference, the wall time and the threads.
    ///
    /// Writes DIR/<case>.csv (one row per run), DIR/<case>.png (|error| against wall time,
    /// log-log, the Pareto front joined) and DIR/sweep.json (machine, rows, fronts; re-running
    /// a case into the same folder replaces only that case). Cases: restitution, occupancy,
    /// projection, stokes-layer, sheet-flow-quick, tencate-re4.1 (default: all). `--size full`
    /// took 25 min on 2 loaded cores; progress goes to stderr.
    Sweep {
        /// Case names (default: all).
        #[arg(value_name = "CASE")]
        cases: Vec<String>,
        /// Ladder size: `test` (tiny ladders, seconds) or `full` (the ladders, bounded).
        #[arg(long, value_enum, default_value_t = SizeArg::Full)]
        size: SizeArg,
        /// Print every row as JSON on stdout (one array) instead of the table.
        #[arg(long)]
        json: bool,
        /// Output folder.
        #[arg(long, value_name = "DIR", default_value = "runs/sweep")]
        out: PathBuf,
    },
}

/// A case of `cosim bench transport` besides the baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportCaseArg {
    /// Thread mode recording every exchange.
    Record,
    /// Process mode (`cosim worker` children).
    Process,
}

fn parse_compression(text: &str) -> Result<crate::record::LogCompression, String> {
    text.parse()
}

/// `cosim run --mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Each side on its own thread.
    Thread,
    /// Each side in its own child process.
    Process,
    /// Both sides on the driver's thread.
    InProcess,
}

/// `cosim replay --drive`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DriveArg {
    /// Replay the DEM side.
    Dem,
    /// Replay the fluid side.
    Fluid,
}

/// `cosim worker SIDE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SideArg {
    /// The fluid (LES) side.
    Fluid,
    /// The DEM side.
    Dem,
}

/// A count of at least 1 (`--repeats`).
fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        Ok(_) => Err("must be at least 1".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// Runs `cosim` with the process arguments and returns its exit code.
pub fn main() -> ExitCode {
    // `println!` panics when stdout's reader has gone (`cosim … | head`); end quietly instead,
    // as a Unix tool killed by SIGPIPE does. Other stdout failures get a message and exit 3.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let p = info.payload();
        let msg = p
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| p.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.starts_with("failed printing to stdout") {
            // `exit` runs no destructor: the child sides' groups go first.
            crate::transport::process::kill_all_children();
            if msg.contains("Broken pipe") {
                std::process::exit(i32::from(exit::BROKEN_PIPE));
            }
            // Any other failure (a full disk behind `> FILE`) is an I/O fault to report.
            let reason = msg.trim_start_matches("failed printing to stdout: ");
            eprintln!("error: writing to standard output: {reason}");
            std::process::exit(i32::from(exit::RUNTIME));
        }
        default_hook(info)
    }));
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { exit::USAGE } else { exit::OK };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = dispatch(cli);
    if let Err(e) = &result {
        eprintln!("error: {e}");
    }
    ExitCode::from(exit_code(&result))
}

/// Runs one parsed command.
pub fn dispatch(cli: Cli) -> Result<Outcome, crate::CouplerError> {
    match cli.command {
        Command::Run { scene, out, quiet, mode, resume } => {
            let mode = mode.map(|m| match m {
                ModeArg::Thread => crate::transport::Mode::Thread,
                ModeArg::Process => crate::transport::Mode::Process,
                ModeArg::InProcess => crate::transport::Mode::InProcess,
            });
            match resume {
                Some(dir) => run::resume(&dir, quiet, mode),
                None => run::run(&scene, out.as_deref(), quiet, mode),
            }
        }
        Command::Bench(BenchCommand::Transport { steps, repeats, json, compression, cases }) => {
            let record = cases.is_empty() || cases.contains(&TransportCaseArg::Record);
            let process = cases.is_empty() || cases.contains(&TransportCaseArg::Process);
            let options = bench::TransportOptions { steps, repeats, compression, record, process };
            bench::transport(&options, json)
        }
        Command::Bench(BenchCommand::Sweep { cases, size, json, out }) => {
            sweep::sweep(&cases, size, json, &out)
        }
        Command::Protocol => {
            println!("{}", crate::transport::wire::frame_schema());
            Ok(Outcome::Ok)
        }
        Command::Worker { side } => {
            let side = match side {
                SideArg::Fluid => crate::schema::Side::Fluid,
                SideArg::Dem => crate::schema::Side::Dem,
            };
            let stdin = std::io::stdin().lock();
            let stdout = std::io::BufWriter::with_capacity(1 << 20, std::io::stdout().lock());
            crate::transport::worker::serve(side, stdin, stdout).map(|()| Outcome::Ok)
        }
        Command::Scenes => scenes::list(),
        Command::Scene(SceneCommand::Show { name }) => scenes::show(&name),
        Command::Scene(SceneCommand::Check { scene }) => scenes::check(&scene),
        Command::Scene(SceneCommand::Reference) => scenes::reference(),
        Command::Scene(SceneCommand::Schema) => scenes::schema(),
        Command::Verify { cases, json, size, list } => verify::verify(&cases, json, size, list),
        Command::Inspect { log, json } => inspect::run(&log, json),
        Command::Diff { a, b, json, abs_tol, rel_tol, channels, common_steps } => {
            diff::run(diff::DiffArgs {
                a: &a,
                b: &b,
                json,
                abs_tol,
                rel_tol,
                channels: &channels,
                common_steps,
            })
        }
        Command::Replay { log, drive, scene, json, backend, abs_tol, rel_tol } => {
            replay::run(replay::ReplayArgs {
                log: &log,
                drive: match drive {
                    DriveArg::Dem => crate::replay::Drive::Dem,
                    DriveArg::Fluid => crate::replay::Drive::Fluid,
                },
                scene: scene.as_deref(),
                json,
                abs_tol,
                rel_tol,
                backend: backend.as_deref(),
            })
        }
    }
}

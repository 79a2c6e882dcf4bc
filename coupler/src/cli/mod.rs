//! The `cosim` command line: argument parsing (clap), the subcommands, and the one place where
//! outcomes become exit codes ([`exit`]).

pub mod exit;
mod run;
mod scenes;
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

/// Runs `cosim` with the process arguments and returns its exit code.
pub fn main() -> ExitCode {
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
        Command::Run { scene, out, quiet } => run::run(&scene, out.as_deref(), quiet),
        Command::Scenes => scenes::list(),
        Command::Scene(SceneCommand::Show { name }) => scenes::show(&name),
        Command::Scene(SceneCommand::Check { scene }) => scenes::check(&scene),
        Command::Scene(SceneCommand::Reference) => scenes::reference(),
        Command::Scene(SceneCommand::Schema) => scenes::schema(),
        Command::Verify { cases, json, size, list } => verify::verify(&cases, json, size, list),
    }
}

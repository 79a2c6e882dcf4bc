//! The `cosim` program: run, check and verify fluid–DEM co-simulations (see `cosim --help`).

fn main() -> std::process::ExitCode {
    coupler::cli::main()
}

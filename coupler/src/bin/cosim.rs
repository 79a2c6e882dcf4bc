//! The `cosim` program: run, check and verify fluid–DEM co-simulations (see `cosim --help`).

/// Field arrays at staggered page offsets: no 4K aliasing in the fluid's passes (see
/// `fluid::alloc`).
#[global_allocator]
static ALLOC: fluid::StaggeredAlloc = fluid::StaggeredAlloc::new();

fn main() -> std::process::ExitCode {
    coupler::cli::main()
}

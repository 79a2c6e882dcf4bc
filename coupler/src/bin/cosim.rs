//! The `cosim` program: run, check and inspect fluid–DEM co-simulations.

fn main() {
    println!("cosim {}", env!("CARGO_PKG_VERSION"));
}

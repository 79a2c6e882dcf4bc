//! Temporary development harness: runs the coupler's fluid verification modules without the coupler crate.
#![allow(missing_docs, dead_code)]
#[derive(Debug, Clone, PartialEq)]
pub struct Check { pub case: String, pub metric: String, pub value: f64, pub reference: f64, pub tolerance: f64, pub unit: String, pub pass: bool, pub wall_s: f64 }
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size { Test, Full }
#[derive(Debug)]
pub enum CouplerError { Fluid(fluid::FluidError) }
impl From<fluid::FluidError> for CouplerError { fn from(e: fluid::FluidError) -> Self { Self::Fluid(e) } }
#[path = "/work/main/coupler/src/verify/taylor_green.rs"] mod taylor_green;
#[path = "/work/main/coupler/src/verify/stokes_layer.rs"] mod stokes_layer;
#[path = "/work/main/coupler/src/verify/channel.rs"] mod channel;
#[path = "/work/main/coupler/src/verify/projection.rs"] mod projection;
#[path = "/work/main/coupler/src/verify/sgs.rs"] mod sgs;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let size = if args.iter().any(|a| a == "full") { Size::Full } else { Size::Test };
    for case in &args[1..] {
        let t = std::time::Instant::now();
        let r = match case.as_str() {
            "taylor-green" => taylor_green::run(size),
            "stokes-layer" => stokes_layer::run(size),
            "channel" => channel::run(size),
            "projection" => projection::run(size),
            "sgs" => sgs::run(size),
            _ => continue,
        };
        match r {
            Ok(checks) => for c in checks { println!("{} {}: {:.6e} (ref {:e} tol {:e} {}) wall {:.2}s", if c.pass {"PASS"} else {"FAIL"}, c.metric, c.value, c.reference, c.tolerance, c.unit, c.wall_s) },
            Err(e) => println!("ERROR {e:?}"),
        }
        println!("{case}: {:.2} s", t.elapsed().as_secs_f64());
    }
}

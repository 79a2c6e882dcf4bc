//! Profiling driver for the seed-bed benchmark: runs `STEPS` sub-steps of the settled bed of
//! `N` particles (900, 9000 or 90 000; the same beds as `cargo bench -p dem`) after a 200-step
//! warm-up, on the current rayon pool (`RAYON_NUM_THREADS=1` for one thread), and prints a
//! checksum of the final state (to compare results across thread counts and code changes).
//!
//! `cargo run --release -p dem --example seed_bed_steps -- N STEPS`; under callgrind, the
//! instruction count of the timed part is the difference of two runs with different STEPS.

#[path = "../benches/setup/mod.rs"]
mod setup;

use std::time::Instant;

use dem::{ContactLaw, Dem, DemError};
use setup::{DT, bed_of_size, params};

fn main() -> Result<(), DemError> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |k: usize, d: usize| args.get(k).and_then(|s| s.parse().ok()).unwrap_or(d);
    let n = arg(1, 9000);
    let steps = arg(2, 100);
    let warm = arg(3, 200);
    let (mut p, w) = bed_of_size(n)?;
    let mut dem = Dem::new(w, ContactLaw::default(), params())?;
    if warm > 0 {
        dem.advance(&mut p, &[], &[], DT * warm as f64, warm)?;
    }
    let t0 = Instant::now();
    let rep = dem.advance(&mut p, &[], &[], DT * steps as f64, steps)?;
    let s = t0.elapsed().as_secs_f64();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for i in 0..p.len() {
        for v in
            p.position_m[i].iter().chain(p.velocity_m_s[i].iter()).chain(p.omega_rad_s[i].iter())
        {
            h = (h ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3);
        }
    }
    println!(
        "N {} steps {steps}: {:.3} s, {:.2} M particle-steps/s, rebuilds {}, contacts {}, pairs/N {:.2}, checksum {h:016x}",
        p.len(),
        s,
        p.len() as f64 * steps as f64 / s / 1e6,
        rep.rebuilds,
        rep.contacts,
        p.contacts.pair_count() as f64 / p.len() as f64
    );
    Ok(())
}

//! Cost of the run outputs at the full seed-scene size (900 particles, a 64 × 48 × 32 grid):
//! prints the wall time of each writer. A measurement, not a check (nothing asserts on time):
//! `cargo test --release -p tests --test output_cost -- --ignored --nocapture`.

mod output_common;

use std::time::Instant;

use coupler::output::{
    CentroidSeries, Domain, FilterAxes, FluidFields, Particles, SizeClasses, SnapshotOptions,
    StressFilter, VtkSeries, write_side_view,
};
use fluid::{Boundaries, FluidState, Grid};
use output_common::scratch;

#[test]
#[ignore = "measurement; run with --ignored --nocapture"]
fn writers_cost_at_seed_scene_size() {
    let grid = Grid::new([64, 48, 32], 1.25e-3, [0.0; 3]).expect("grid");
    let b = Boundaries::sheet_flow();
    let mut st = FluidState::at_rest(&grid, 1000.0);
    st.velocity_m_s.set_from(&grid, |a, p| {
        (a as usize as f64 + 1.0) * (300.0 * p[0]).sin() * (200.0 * p[2]).cos()
    });
    let classes = SizeClasses::new(&[0.005, 0.010, 0.015]).expect("classes");
    let n = 900;
    let (mut pos, mut d, mut cls) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        let c = if i < 770 {
            0
        } else if i < 873 {
            1
        } else {
            2
        };
        let f = i as f64;
        pos.extend_from_slice(&[
            (f * 0.618_034).fract() * 0.08,
            (f * 0.414_214).fract() * 0.04,
            (f * 0.732_051).fract() * 0.04,
        ]);
        d.push(classes.diameters_m[c]);
        cls.push(c);
    }
    let p = Particles { positions_m: &pos, diameters_m: &d, classes: &cls, velocities_m_s: None };
    let dir = scratch("cost");
    let time = |label: &str, reps: u32, f: &mut dyn FnMut()| {
        let t0 = Instant::now();
        for _ in 0..reps {
            f();
        }
        println!(
            "{label}: {:.2} ms per call (mean of {reps})",
            t0.elapsed().as_secs_f64() * 1e3 / reps as f64
        );
    };
    let mut series = CentroidSeries::new(classes.clone(), 10_000);
    let mut t = 0.0;
    time("CentroidSeries::push (900 particles)", 1000, &mut || {
        t += 1e-3;
        series.push(t, &p).expect("push");
    });
    time("CentroidSeries::write_csv (1000 samples)", 5, &mut || {
        series.write_csv(&dir.join("c.csv")).expect("csv")
    });
    time("CentroidSeries::write_png 900×600", 5, &mut || {
        series.write_png(&dir.join("c.png"), "centroids", 900, 600).expect("png")
    });
    let domain = Domain::from_grid(&grid);
    time("write_side_view 1000 px wide", 5, &mut || {
        write_side_view(&dir, 1.0, &p, &classes, &domain, &SnapshotOptions::default())
            .expect("snapshot");
    });
    let mut f = StressFilter::new(&grid, &b, 0.01, FilterAxes::Horizontal).expect("filter");
    time("StressFilter::compute (98 304 cells, 7-cell window)", 5, &mut || {
        f.compute(&st.velocity_m_s.c, &st.density_kg_m3).expect("compute")
    });
    time("StressFilter::write_maps (CSV + 3 PNG)", 3, &mut || {
        f.write_maps(&dir, 1.0, 1000).expect("maps");
    });
    let mut vtk = VtkSeries::new(&dir.join("vtk")).expect("vtk");
    let mut tv = 0.0;
    time("VtkSeries::write_fluid (98 304 cells)", 5, &mut || {
        tv += 1.0;
        vtk.write_fluid(tv, &grid, &b, &FluidFields::from_state(&st, None)).expect("vti");
    });
    let mut tp = 0.0;
    time("VtkSeries::write_particles (900)", 5, &mut || {
        tp += 1.0;
        vtk.write_particles(tp, &p, 3).expect("vtp");
    });
}

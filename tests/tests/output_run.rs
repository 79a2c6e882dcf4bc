//! The bundled run outputs: over a short synthetic run (grains rising by class, a sheared
//! fluid), `RunOutputs` classifies the particles by volume-equivalent diameter, writes the
//! snapshots and stress maps on their time cadence, the VTK series on its step cadence, and the
//! centroid CSV/PNG at the end; the CSV's last row equals the centroids of the last sample.

mod output_common;

use coupler::output::{FluidFields, OutputOptions, RunOutputs};
use fluid::{Axis, Boundaries, FluidState, Grid};
use output_common::{Png, scratch};

#[test]
fn run_outputs_write_every_figure_on_cadence() {
    let grid = Grid::new([16, 8, 8], 2.5e-3, [0.0; 3]).expect("grid");
    let b = Boundaries::sheet_flow();
    let mut st = FluidState::at_rest(&grid, 1000.0);
    st.velocity_m_s.set_from(&grid, |a, p| {
        if a == Axis::X { 20.0 * p[1] + 0.01 * (400.0 * p[2]).sin() } else { 0.0 }
    });
    let vol = |d: f64| std::f64::consts::FRAC_PI_6 * d * d * d;
    let volumes = [vol(0.005), vol(0.0051), vol(0.010), vol(0.015)];
    let dir = scratch("run");
    let opts = OutputOptions {
        centroid_every_steps: 1,
        vtk_every_steps: 5,
        snapshot_every_s: 0.5,
        stress_every_s: 1.0,
        filter_width_m: 7.5e-3,
        ..Default::default()
    };
    let mut out =
        RunOutputs::new(&dir, &grid, &b, &[0.005, 0.010, 0.015], &volumes, opts).expect("outputs");
    assert_eq!(out.classes_of_particles(), &[0, 0, 1, 2]);
    let mut pos = [0.005, 0.004, 0.01, 0.015, 0.004, 0.01, 0.025, 0.006, 0.01, 0.032, 0.008, 0.01];
    for step in 0..=10u64 {
        let t = 0.1 * step as f64;
        pos[10] = 0.008 + 0.001 * t; // the coarse grain rises
        let fields = FluidFields::from_state(&st, None);
        out.observe(step, t, &pos, None, Some(&fields)).expect("observe");
    }
    let files = out.finish().expect("finish");
    let names: Vec<String> = files
        .iter()
        .filter_map(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .collect();
    println!("{names:?}");
    for want in [
        "snapshot_t0000.0000s.png",
        "snapshot_t0000.5000s.png",
        "snapshot_t0001.0000s.png",
        "tau_xy_t0000.0000s.png",
        "tau_xy_t0001.0000s.png",
        "centroids.csv",
        "centroids.png",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} written");
    }
    assert_eq!(names.iter().filter(|n| n.starts_with("snapshot_")).count(), 3);
    let vtk: Vec<_> = std::fs::read_dir(dir.join("vtk"))
        .expect("vtk dir")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(vtk.len(), 2 + 3 + 3, "two .pvd plus steps 0, 5, 10 of each kind: {vtk:?}");
    let csv = std::fs::read_to_string(dir.join("figures/centroids.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 1 + 11);
    let last: Vec<f64> =
        csv.lines().last().expect("row").split(',').map(|v| v.parse().expect("number")).collect();
    assert_eq!(last[0], 1.0);
    for (got, want) in last[1..].iter().zip([0.004, 0.006, 0.009]) {
        assert!(
            (got - want).abs() < 1e-15,
            "centroid {got} vs {want} (one grain per class at that height)"
        );
    }
    let img = Png::read(&dir.join("figures/centroids.png"));
    assert_eq!((img.width, img.height), (1000, 650));
}

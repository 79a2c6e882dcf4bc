//! Additional stress of the box-filtered field (Fig. 3 output), τ_ij = ⟨ρu_iu_j⟩/⟨ρ⟩ − ũ_iũ_j
//! with ũ_i = ⟨ρu_i⟩/⟨ρ⟩: exactly 0 (to 1e-12 of u²) for a uniform velocity, even with a
//! non-uniform density; for single Fourier modes it equals the analytic discrete box-filter
//! result with gain G(k) = sin((2h+1)kΔ/2)/((2h+1) sin(kΔ/2)) (derived in the module doc of
//! coupler::output::stress) to 1e-12 relative (rounding only: the filter is exact on a mode).
//! The map PNG decodes and shows both ends of the diverging scale.

mod output_common;

use coupler::output::plot::diverging;
use coupler::output::stress::{NAMES, XX, XY, YY};
use coupler::output::{FilterAxes, StressFilter};
use fluid::{Axis, Boundaries, FaceField, Grid};
use output_common::{Png, scratch};

const DX: f64 = 1e-3;

fn gain(k: f64, w: usize) -> f64 {
    ((w as f64) * k * DX / 2.0).sin() / (w as f64 * (k * DX / 2.0).sin())
}

#[test]
fn uniform_velocity_gives_zero_stress_whatever_the_density() {
    let grid = Grid::new([12, 10, 8], DX, [0.0; 3]).expect("grid");
    let b = Boundaries::sheet_flow();
    let mut f = StressFilter::new(&grid, &b, 5e-3, FilterAxes::All).expect("filter");
    assert_eq!(f.half_widths(), [2, 2, 2]);
    let mut vel = FaceField::zeros(&grid);
    vel.set_from(&grid, |a, _| if a == Axis::X { 0.7 } else { 0.0 });
    // Density varies (a bed of heavier mixture below, noise-like pattern).
    let mut rho = vec![1000.0; grid.len()];
    for k in 0..8 {
        for j in 0..10 {
            for i in 0..12 {
                rho[grid.index(i, j, k)] =
                    1000.0 + 318.0 * (((i * 7 + j * 3 + k * 5) % 11) as f64 / 10.0);
            }
        }
    }
    f.compute(&vel.c, &rho).expect("compute");
    let mut worst = 0.0f64;
    for k in 0..8 {
        for j in 0..10 {
            for i in 0..12 {
                for m in 0..6 {
                    worst = worst.max(f.tau(m, i, j, k).abs());
                }
                assert!((f.u_tilde(0, i, j, k) - 0.7).abs() < 1e-12);
            }
        }
    }
    println!("max |τ| for uniform u = 0.7 m/s: {worst:e} m²/s²");
    assert!(worst < 1e-12 * 0.49, "max |τ| {worst}");
}

#[test]
fn sinusoidal_modes_match_the_analytic_box_filter() {
    let grid = Grid::new([16, 6, 16], DX, [0.0; 3]).expect("grid");
    let b = Boundaries::periodic();
    let mut f = StressFilter::new(&grid, &b, 5e-3, FilterAxes::Horizontal).expect("filter");
    assert_eq!(f.half_widths(), [2, 0, 2]);
    let k = 2.0 * std::f64::consts::PI * 2.0 / (16.0 * DX);
    let (g1, g2) = (gain(k, 5), gain(2.0 * k, 5));
    let (u0, v0, a, bb) = (0.3, -0.1, 0.05, 0.02);
    // Case 1: u = U0 + a sin kz, v = V0 + b cos kz (both exact at cell centres).
    let mut vel = FaceField::zeros(&grid);
    vel.set_from(&grid, |ax, p| match ax {
        Axis::X => u0 + a * (k * p[2]).sin(),
        Axis::Y => v0 + bb * (k * p[2]).cos(),
        Axis::Z => 0.0,
    });
    let rho = vec![1000.0; grid.len()];
    f.compute(&vel.c, &rho).expect("compute");
    let mut worst = 0.0f64;
    for kk in 0..16 {
        let z = (kk as f64 + 0.5) * DX;
        let (s, c) = ((k * z).sin(), (k * z).cos());
        let xx = a * a / 2.0 * (1.0 - g2 * (2.0 * k * z).cos()) - a * a * g1 * g1 * s * s;
        let yy = bb * bb / 2.0 * (1.0 + g2 * (2.0 * k * z).cos()) - bb * bb * g1 * g1 * c * c;
        let xy = a * bb / 2.0 * (2.0 * k * z).sin() * (g2 - g1 * g1);
        for (i, j) in [(0, 0), (7, 3), (15, 5)] {
            for (m, want) in [(XX, xx), (YY, yy), (XY, xy)] {
                let got = f.tau(m, i, j, kk);
                worst = worst.max((got - want).abs() / (a * a));
                assert!(
                    (got - want).abs() < 1e-12 * a * a,
                    "τ_{} at k={kk}: {got} vs {want}",
                    NAMES[m]
                );
            }
        }
    }
    println!("case 1 (modes in z): G(k) = {g1}, G(2k) = {g2}, worst relative error {worst:e}");
    // τ_xx is not trivially 0 here: it is about a²(1 − G²)/2 on average.
    assert!(f.slice(XX).iter().all(|v| (v - a * a / 2.0 * (1.0 - g1 * g1)).abs() < 1e-12 * a * a));

    // Case 2: u = a sin kx (at x-faces: the cell mean has amplitude a cos(kΔ/2)), v = b cos kx:
    // a spanwise-uniform τ_xy(x) that changes sign; checked on the slice and drawn.
    vel.set_from(&grid, |ax, p| match ax {
        Axis::X => a * (k * p[0]).sin(),
        Axis::Y => bb * (k * p[0]).cos(),
        Axis::Z => 0.0,
    });
    f.compute(&vel.c, &rho).expect("compute");
    let ac = a * (k * DX / 2.0).cos();
    for i in 0..16 {
        let x = (i as f64 + 0.5) * DX;
        let want = ac * bb / 2.0 * (2.0 * k * x).sin() * (g2 - g1 * g1);
        let got = f.slice(XY)[i + 16 * 3];
        assert!((got - want).abs() < 1e-12 * a * a, "slice τ_xy at i={i}: {got} vs {want}");
    }
    let dir = scratch("stress");
    let files = f.write_maps(&dir, 2.5, 900).expect("maps");
    println!("wrote {files:?}");
    let csv = std::fs::read_to_string(&files[0]).expect("csv");
    assert_eq!(csv.lines().count(), 1 + 16 * 6, "header + one row per x–y cell");
    assert!(csv.starts_with("i,j,x_m,y_m,rho_hat_kg_m3,tau_xx_m2_s2,"));
    let row: Vec<f64> = csv
        .lines()
        .nth(1 + 5 + 16 * 2)
        .expect("row")
        .split(',')
        .map(|v| v.parse().expect("number"))
        .collect();
    assert_eq!((row[0], row[1]), (5.0, 2.0));
    assert_eq!(
        row[5 + XY].to_bits(),
        f.slice(XY)[5 + 16 * 2].to_bits(),
        "CSV holds the slice values"
    );
    let img = Png::read(&files[1]);
    assert!(files[1].to_string_lossy().contains("tau_xy_t0002.5000s.png"));
    assert_eq!(img.width, 900);
    let (red, _) = img.find(diverging(1.0), 0, 900);
    let (blue, _) = img.find(diverging(-1.0), 0, 900);
    println!("pure red px {red}, pure blue px {blue}");
    assert!(red > 500 && blue > 500, "both signs shown: red {red}, blue {blue}");
}

#[test]
fn too_wide_filter_is_an_error() {
    let grid = Grid::new([4, 4, 4], DX, [0.0; 3]).expect("grid");
    let e = StressFilter::new(&grid, &Boundaries::periodic(), 9e-3, FilterAxes::Horizontal)
        .expect_err("9 cells > 4");
    assert!(e.to_string().contains("narrower"), "{e}");
}

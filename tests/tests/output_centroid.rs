//! Concentration centroid of each size class (Fig. 2 output): on a hand-made arrangement the
//! volume-weighted mean height Σ V_p y_p / Σ V_p (V_p = π d_p³/6) is exact to rounding
//! (tolerance 1e-15 m); the CSV round-trips bit-exactly; the PNG decodes and shows each class
//! line in its colour, the higher class higher in the picture.

mod output_common;

use coupler::output::centroid::centroids;
use coupler::output::plot::class_colour;
use coupler::output::{CentroidSeries, Particles, SizeClasses};
use output_common::{Png, scratch};

#[test]
fn volume_weighted_centroid_of_hand_made_arrangement() {
    // Class 0: two 5 mm grains at 1 and 3 cm. Class 1: a 10 mm grain at 5 cm and a 20 mm one
    // at 8 cm (volumes 1 : 8). Class 2: empty.
    let pos = [0.0, 0.01, 0.0, 0.02, 0.03, 0.01, 0.0, 0.05, 0.0, 0.03, 0.08, 0.02];
    let d = [0.005, 0.005, 0.010, 0.020];
    let cls = [0, 0, 1, 1];
    let p = Particles { positions_m: &pos, diameters_m: &d, classes: &cls, velocities_m_s: None };
    let (mut sums, mut out) = ([0.0; 6], [0.0; 3]);
    centroids(&p, 3, &mut sums, &mut out).expect("valid input");
    println!("centroids {out:?}");
    assert!((out[0] - 0.02).abs() < 1e-15, "class 0 {}", out[0]);
    let expect = (0.05 + 8.0 * 0.08) / 9.0; // the number mean would be 0.065
    assert!((out[1] - expect).abs() < 1e-15, "class 1 {} vs {expect}", out[1]);
    assert!(out[2].is_nan(), "empty class gives NaN");
    // Bad input is an error, not a panic.
    let bad = Particles { positions_m: &pos[..11], ..p };
    assert!(centroids(&bad, 3, &mut sums, &mut out).is_err());
    let bad_class = [0, 0, 1, 3];
    let bad = Particles { classes: &bad_class, ..p };
    let err = centroids(&bad, 3, &mut sums, &mut out).expect_err("class 3 of 3");
    assert!(err.to_string().contains("class 3"), "{err}");
}

fn rising_series() -> CentroidSeries {
    let classes = SizeClasses::new(&[0.005, 0.010, 0.015]).expect("valid classes");
    let mut s = CentroidSeries::new(classes, 64);
    for step in 0..=20 {
        let t = 0.5 * step as f64;
        // class 0 stays at 1 cm, class 1 at 2 cm, class 2 rises from 3 to 6 cm.
        let y2 = 0.03 + 0.03 * t / 10.0 + 1e-3 / 3.0;
        let pos = [0.0, 0.01, 0.0, 0.0, 0.02, 0.0, 0.0, y2, 0.0];
        let p = Particles {
            positions_m: &pos,
            diameters_m: &[0.005, 0.010, 0.015],
            classes: &[0, 1, 2],
            velocities_m_s: None,
        };
        s.push(t, &p).expect("in order");
    }
    s
}

#[test]
fn csv_round_trips_bit_exactly() {
    let s = rising_series();
    let dir = scratch("centroid_csv");
    let path = dir.join("centroids.csv");
    s.write_csv(&path).expect("write");
    let text = std::fs::read_to_string(&path).expect("read");
    assert!(
        text.starts_with("t_s,ybar_m_d5.0mm,ybar_m_d10.0mm,ybar_m_d15.0mm\n"),
        "{}",
        &text[..80]
    );
    let back = CentroidSeries::read_csv(&path).expect("parse");
    assert_eq!(back.len(), s.len());
    assert_eq!(back.classes(), s.classes());
    for i in 0..s.len() {
        assert_eq!(back.times_s()[i].to_bits(), s.times_s()[i].to_bits());
        for (a, b) in back.sample(i).iter().zip(s.sample(i)) {
            assert_eq!(a.to_bits(), b.to_bits(), "sample {i}");
        }
    }
    // Out-of-order samples are refused.
    let mut s2 = rising_series();
    let p = Particles {
        positions_m: &[0.0; 3],
        diameters_m: &[0.005],
        classes: &[0],
        velocities_m_s: None,
    };
    assert!(s2.push(1.0, &p).is_err());
}

#[test]
fn png_shows_each_class_line_in_its_colour() {
    let s = rising_series();
    let dir = scratch("centroid_png");
    let path = dir.join("centroids.png");
    s.write_png(&path, "mean height of each size class", 900, 600).expect("plot");
    let img = Png::read(&path);
    assert_eq!((img.width, img.height), (900, 600));
    // Left 40 % of the picture: away from the legend (upper right).
    let rows: Vec<(usize, f64)> = (0..3).map(|c| img.find(class_colour(c), 0, 360)).collect();
    println!("class pixels (count, mean row): {rows:?}");
    for (c, (n, _)) in rows.iter().enumerate() {
        assert!(*n > 100, "class {c} line has {n} pixels of its colour");
    }
    // Higher centroid = smaller row (y down): class 2 above class 1 above class 0.
    assert!(rows[2].1 < rows[1].1 && rows[1].1 < rows[0].1, "{rows:?}");
    // The legend (top right corner, above every line of classes 0 and 1) holds every class
    // colour too.
    for c in 0..3 {
        let (n, row) = img.find_rect(class_colour(c), 650, 900, 0, 160);
        assert!(n > 20, "legend swatch of class {c}: {n} px at row {row}");
    }
}

//! Side-view snapshot (Fig. 1 output): the PNG decodes at the requested width with the
//! domain's aspect ratio; each particle's centre pixel has its class colour; where two discs
//! overlap the nearer one (smaller z, viewer at −z) is on top; a disc crossing the periodic
//! x edge appears on both sides; the file name carries the time.

mod output_common;

use coupler::output::plot::class_colour;
use coupler::output::{Domain, Particles, SizeClasses, SnapshotOptions, write_side_view};
use output_common::{Png, scratch};

#[test]
fn side_view_draws_discs_by_class_back_to_front() {
    let classes = SizeClasses::new(&[0.005, 0.010, 0.015]).expect("classes");
    let domain = Domain { lo_m: [0.0, 0.0, 0.0], hi_m: [0.08, 0.04, 0.04] };
    #[rustfmt::skip]
    let pos = [
        0.010, 0.010, 0.020, // class 0, alone
        0.040, 0.020, 0.010, // class 0, in front (z small) of …
        0.040, 0.020, 0.030, // … class 1 at the same x, y
        0.0785, 0.030, 0.020, // class 2, crossing the right edge (x periodic)
    ];
    let d = [0.005, 0.005, 0.010, 0.015];
    let cls = [0, 0, 1, 2];
    let p = Particles { positions_m: &pos, diameters_m: &d, classes: &cls, velocities_m_s: None };
    let dir = scratch("snapshot");
    let snap = write_side_view(&dir, 12.5, &p, &classes, &domain, &SnapshotOptions::default())
        .expect("write");
    assert_eq!(snap.path.file_name().and_then(|n| n.to_str()), Some("snapshot_t0012.5000s.png"));
    let img = Png::read(&snap.path);
    let f = snap.frame;
    println!("frame {f:?}, image {}×{}", img.width, img.height);
    assert_eq!(img.width, 1000);
    let aspect = (f.px_x.1 - f.px_x.0) as f64 / (f.px_y.1 - f.px_y.0) as f64;
    assert!((aspect - 2.0).abs() < 0.02, "plot aspect {aspect}, domain 8 cm × 4 cm");
    let px = |x_m: f64, y_m: f64| {
        let (x, y) = f.to_px(x_m * 100.0, y_m * 100.0);
        (x as u32, y as u32)
    };
    let (x, y) = px(0.010, 0.010);
    assert_eq!(img.at(x, y), class_colour(0), "lone class-0 grain");
    let (x, y) = px(0.040, 0.020);
    assert_eq!(img.at(x, y), class_colour(0), "nearer class-0 grain covers the class-1 grain");
    let (x, y) = px(0.040 + 0.004, 0.020); // inside the 5 mm radius of class 1, outside class 0
    assert_eq!(img.at(x, y), class_colour(1), "class-1 grain shows around the smaller one");
    let (x, y) = px(0.0785 - 0.003, 0.030);
    assert_eq!(img.at(x, y), class_colour(2), "class-2 grain at the right edge");
    let (x, y) = px(0.003, 0.030); // its periodic image reaches 0.0785 + 0.0075 − 0.08 = 6.5 mm
    assert_eq!(img.at(x, y), class_colour(2), "periodic image at the left edge");
    let (x, y) = px(0.060, 0.010);
    assert_eq!(img.at(x, y), [255, 255, 255], "empty fluid is white");
    // Bad input is an error, not a panic.
    let bad = Particles { classes: &[0, 0, 1, 5], ..p };
    assert!(
        write_side_view(&dir, 1.0, &bad, &classes, &domain, &SnapshotOptions::default()).is_err()
    );
}

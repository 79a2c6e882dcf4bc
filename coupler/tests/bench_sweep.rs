//! `cosim bench sweep --size test` on the two cheapest cases (restitution, occupancy): each
//! CSV holds one row per run of the test ladder (restitution: k_n = 1e3 N/m at C = 20 and 50;
//! occupancy: D/Δ = 4, exact and n = 1, 2, 4) with finite errors, the finer setting more
//! accurate (the spring–dashpot error falls with C, the sampled volume error with n), and each
//! PNG decodes as a PNG. No assertion on timings.

use std::path::Path;
use std::process::Command;

/// Data rows of a sweep CSV as (header, rows of fields).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("sweep CSV exists");
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<String> =
        lines.next().expect("header").split(',').map(str::to_string).collect();
    let rows = lines.map(|l| l.split(',').map(str::to_string).collect()).collect();
    (header, rows)
}

fn column(header: &[String], rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let k = header.iter().position(|h| h == name).unwrap_or_else(|| panic!("column {name}"));
    rows.iter().map(|r| r[k].parse::<f64>().expect("number")).collect()
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).expect("PNG exists");
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().expect("valid PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("buffer size")];
    let info = reader.next_frame(&mut buf).expect("valid PNG data");
    assert!(info.width >= 700 && info.height >= 500, "{}×{}", info.width, info.height);
    // Not blank: some pixels are the red of the Pareto front.
    let red = buf.chunks(3).filter(|p| p[0] > 180 && p[1] < 80 && p[2] < 80).count();
    assert!(red > 20, "{}: only {red} red pixels", path.display());
}

#[test]
fn test_size_sweep_writes_csv_rows_and_png_plots() {
    let dir = std::env::temp_dir().join(format!("cosim-bench-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["bench", "sweep", "restitution", "occupancy", "--size", "test", "--json", "--out"])
        .arg(&dir)
        .output()
        .expect("cosim runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stderr}");
    assert_eq!(out.status.code(), Some(0), "{stderr}");

    let rows: serde_json::Value = serde_json::from_str(&stdout).expect("--json prints JSON");
    assert_eq!(rows.as_array().expect("array").len(), 2 + 4, "{stdout}");

    let (h, r) = read_csv(&dir.join("restitution.csv"));
    assert_eq!(r.len(), 2, "restitution test ladder: C = 20, 50");
    assert_eq!(column(&h, &r, "substeps_per_contact"), vec![20.0, 50.0]);
    let e = column(&h, &r, "restitution_rel_error");
    let t = column(&h, &r, "contact_time_rel_error");
    assert!(e.iter().chain(&t).all(|x| x.is_finite() && *x >= 0.0), "{e:?} {t:?}");
    // The verify case's bound at C = 50 (0.5 %), and second order: C = 20 is worse.
    assert!(e[1] < 0.005 && e[0] > e[1], "{e:?}");
    assert!(column(&h, &r, "threads").iter().all(|&n| n >= 1.0));
    assert!(column(&h, &r, "wall_s").iter().all(|w| w.is_finite() && *w >= 0.0));
    assert_png(&dir.join("restitution.png"));

    let (h, r) = read_csv(&dir.join("occupancy.csv"));
    assert_eq!(r.len(), 4, "occupancy test ladder: exact, n = 1, 2, 4");
    let v = column(&h, &r, "volume_rel_error");
    let j = column(&h, &r, "volume_jump_rel");
    assert!(v.iter().chain(&j).all(|x| x.is_finite()), "{v:?} {j:?}");
    // Exact integration at round-off; sampling converges with n.
    assert!(v[0] < 1e-12 && v[1] > v[2] && v[2] > v[3], "{v:?}");
    assert_png(&dir.join("occupancy.png"));

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sweep.json")).expect("sweep.json"))
            .expect("sweep.json is JSON");
    assert_eq!(json["cases"].as_array().expect("cases").len(), 2);
    assert!(json["cases"][0]["machine"]["nproc"].as_u64().expect("nproc") >= 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_case_is_refused_with_the_known_names() {
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["bench", "sweep", "no-such-case", "--size", "test", "--out"])
        .arg(std::env::temp_dir().join("cosim-bench-sweep-unknown"))
        .output()
        .expect("cosim runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no-such-case") && stderr.contains("tencate-re4.1"), "{stderr}");
}

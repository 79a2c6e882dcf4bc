//! Every embedded scene passes `cosim scene check` (exit 0, `ok` and a summary), `cosim scenes`
//! lists each with its description, and `cosim scene show` prints exactly the embedded text.

use std::process::Command;

fn cosim(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cosim")).args(args).output().expect("cosim runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn every_embedded_scene_checks_ok() {
    let names = coupler::scene::embedded::names();
    assert!(names.len() >= 5, "at least the five scenes of the issue: {names:?}");
    for name in names {
        let (code, stdout, stderr) = cosim(&["scene", "check", name]);
        println!("{stdout}");
        assert_eq!(code, 0, "{name}: {stderr}");
        assert!(stdout.starts_with(&format!("ok: {name}")), "{name}: {stdout}");
        for part in ["domain:", "memory:", "physics on:"] {
            assert!(stdout.contains(part), "{name}: summary lacks {part}: {stdout}");
        }
    }
}

#[test]
fn scenes_lists_names_and_descriptions() {
    let (code, stdout, _) = cosim(&["scenes"]);
    assert_eq!(code, 0);
    for s in coupler::scene::embedded::all() {
        let d = s.description();
        assert!(!d.is_empty(), "{} has no description", s.name);
        assert!(stdout.lines().any(|l| l.starts_with(s.name) && l.contains(&d)), "{stdout}");
    }
}

#[test]
fn show_prints_the_embedded_text_and_a_copy_checks_ok() {
    for s in coupler::scene::embedded::all() {
        let (code, stdout, _) = cosim(&["scene", "show", s.name]);
        assert_eq!(code, 0);
        assert_eq!(stdout, s.text, "{}", s.name);
        // A user's copy in another folder is as valid as the embedded one.
        let dir = std::env::temp_dir().join(format!("cosim-show-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(format!("{}.toml", s.name));
        std::fs::write(&path, &stdout).expect("write copy");
        let (code, out, err) = cosim(&["scene", "check", path.to_str().expect("utf-8 path")]);
        assert_eq!(code, 0, "{out}{err}");
    }
    let (code, _, stderr) = cosim(&["scene", "show", "no-such-scene"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("sheet-flow"), "lists the known scenes: {stderr}");
}

/// The seed scene's oscillation comes from θ = 0.27 (DESIGN §2: U ≈ 0.6 m/s, A ≈ 0.47 m), and
/// d1 = 5 mm is resolved by 4 cells.
#[test]
fn sheet_flow_derived_numbers() {
    let l = coupler::scene::load("sheet-flow").expect("valid");
    let o = l.derived.oscillation.as_ref().expect("oscillatory");
    let sh = o.shields.expect("derived from a Shields number");
    assert!((sh.mean_diameter_m - 0.00991).abs() < 5e-5, "volume-weighted d_m: {sh:?}");
    assert!((o.velocity_amplitude_m_s - 0.59).abs() < 0.02, "{o:?}");
    assert!((sh.excursion_m - 0.47).abs() < 0.02, "{sh:?}");
    assert!((l.scene.domain.cell_size_m - 0.00125).abs() < 1e-12);
    let counts: Vec<u64> = l.derived.classes.iter().map(|c| c.count).collect();
    assert_eq!(counts, vec![770, 103, 27]);
}

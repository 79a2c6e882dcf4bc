//! `cosim --help` and every subcommand's help list what the command does and its options;
//! usage errors exit with status 2.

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
fn top_level_help_lists_every_command_and_the_exit_codes() {
    let (code, out, _) = cosim(&["--help"]);
    assert_eq!(code, 0);
    for cmd in ["run", "scenes", "scene", "verify"] {
        assert!(out.lines().any(|l| l.trim_start().starts_with(cmd)), "no {cmd} in:\n{out}");
    }
    for word in ["0 ok", "1 a check", "2 invalid", "3 a backend"] {
        assert!(out.contains(word), "exit codes not documented ({word}):\n{out}");
    }
}

#[test]
fn subcommand_help_names_the_options() {
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["run", "--help"],
            &["NAME|FILE", "--out", "summary.json", "bed.csv", "sheet-flow-quick"],
        ),
        (&["scenes", "--help"], &["embedded scenes"]),
        (&["scene", "--help"], &["show", "check", "reference", "schema"]),
        (&["scene", "check", "--help"], &["FILE|NAME", "sub-steps", "memory", "exit status 2"]),
        (&["scene", "show", "--help"], &["NAME"]),
        (&["verify", "--help"], &["--json", "--size", "test", "full", "--list", "CASE"]),
    ];
    for (args, words) in cases {
        let (code, out, err) = cosim(args);
        assert_eq!(code, 0, "{args:?}: {err}");
        for w in *words {
            assert!(out.contains(w), "{args:?} help lacks {w:?}:\n{out}");
        }
    }
}

#[test]
fn usage_errors_exit_2() {
    for args in [&["bogus"][..], &["run", "--no-such-flag"], &["verify", "--size", "huge"], &[]] {
        let (code, _, err) = cosim(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let (code, _, err) = cosim(&["verify", "no-such-case"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("known cases"), "{err}");
}

#[test]
fn version_prints() {
    let (code, out, _) = cosim(&["--version"]);
    assert_eq!(code, 0);
    assert!(out.contains(env!("CARGO_PKG_VERSION")), "{out}");
}

#[test]
fn protocol_schema_is_json_without_rustdoc_syntax() {
    // The frame schema's descriptions come from doc comments: they are read by people writing
    // a backend in another language, so no intra-doc link (`[`Type`]`, `crate::…`) may leak.
    let (code, out, err) = cosim(&["protocol"]);
    assert_eq!(code, 0, "{err}");
    let schema: serde_json::Value = serde_json::from_str(&out).expect("JSON Schema on stdout");
    assert!(schema.is_object());
    for leak in ["[`", "crate::", "super::"] {
        assert!(!out.contains(leak), "the schema holds {leak:?}");
    }
}

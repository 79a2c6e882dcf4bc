//! The README stays true: it opens with the two fresh-machine commands, its scene-file
//! reference is exactly what `cosim scene reference` generates from the scene types, and every
//! workspace dependency has a "why" line.

use std::process::Command;

fn read(rel: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn readme_starts_with_the_two_commands() {
    let readme = read("README.md");
    let block = readme.split("```").nth(1).expect("a code block");
    let lines: Vec<&str> = block.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    assert_eq!(
        lines,
        ["cargo run --release -p coupler --bin cosim -- run", "cargo test --release --workspace"]
    );
}

#[test]
fn readme_scene_reference_is_generated() {
    let readme = read("README.md");
    let begin = "<!-- scene-reference:begin -->\n";
    let end = "<!-- scene-reference:end -->";
    let start = readme.find(begin).expect("begin marker") + begin.len();
    let stop = readme.find(end).expect("end marker");
    let out = Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(["scene", "reference"])
        .output()
        .expect("cosim runs");
    assert_eq!(out.status.code(), Some(0));
    let generated = String::from_utf8_lossy(&out.stdout);
    assert!(
        readme[start..stop] == *generated,
        "README scene reference is stale: regenerate it with `cosim scene reference`"
    );
}

#[test]
fn every_workspace_dependency_has_a_why_line() {
    let manifest: toml::Table = read("Cargo.toml").parse().expect("Cargo.toml parses");
    let deps = manifest["workspace"]["dependencies"].as_table().expect("[workspace.dependencies]");
    let readme = read("README.md");
    for (name, spec) in deps {
        if spec.get("path").is_some() {
            continue;
        }
        assert!(
            readme.lines().any(|l| l.starts_with('|') && l.contains(&format!("`{name}`"))),
            "README has no \"why\" line for dependency `{name}`"
        );
    }
}

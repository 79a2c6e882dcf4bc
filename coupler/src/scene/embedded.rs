//! The scenes built into `cosim` (coupler/scenes/*.toml, embedded at compile time).

/// An embedded scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmbeddedScene {
    /// Name used on the command line.
    pub name: &'static str,
    /// The TOML text.
    pub text: &'static str,
}

impl EmbeddedScene {
    /// The scene's `description` line (empty if the text has none).
    pub fn description(&self) -> String {
        toml::from_str::<toml::Table>(self.text)
            .ok()
            .and_then(|t| t.get("description").and_then(|d| d.as_str()).map(str::to_string))
            .unwrap_or_default()
    }
}

/// The scene `cosim run` runs when given none.
pub const DEFAULT: &str = "sheet-flow-quick";

const ALL: &[EmbeddedScene] = &[
    EmbeddedScene { name: "sheet-flow", text: include_str!("../../scenes/sheet-flow.toml") },
    EmbeddedScene {
        name: "sheet-flow-quick",
        text: include_str!("../../scenes/sheet-flow-quick.toml"),
    },
    EmbeddedScene { name: "tencate-re1.5", text: include_str!("../../scenes/tencate-re1.5.toml") },
    EmbeddedScene { name: "tencate-re4.1", text: include_str!("../../scenes/tencate-re4.1.toml") },
    EmbeddedScene { name: "bed-dry", text: include_str!("../../scenes/bed-dry.toml") },
];

/// All embedded scenes, in listing order.
pub fn all() -> &'static [EmbeddedScene] {
    ALL
}

/// The embedded scene of this name.
pub fn get(name: &str) -> Option<EmbeddedScene> {
    ALL.iter().find(|s| s.name == name).copied()
}

/// The names of all embedded scenes.
pub fn names() -> Vec<&'static str> {
    ALL.iter().map(|s| s.name).collect()
}

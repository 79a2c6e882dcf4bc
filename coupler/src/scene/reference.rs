//! The scene-file reference (every key, its type, default and meaning) generated as Markdown
//! from the scene's JSON Schema, so the README and `cosim scene reference` cannot drift from
//! the types.

use std::fmt::Write as _;

use serde_json::Value;

use super::scene_schema;

/// Markdown reference of every scene key, one table per TOML table.
pub fn markdown() -> String {
    let schema = scene_schema();
    let mut out = String::new();
    table(&schema, &schema, "", &mut out);
    out
}

fn resolve<'a>(root: &'a Value, mut s: &'a Value) -> &'a Value {
    for _ in 0..32 {
        match s.get("$ref").and_then(Value::as_str) {
            Some(r) => match root.pointer(r.trim_start_matches('#')) {
                Some(t) => s = t,
                None => return s,
            },
            None => return s,
        }
    }
    s
}

/// The object schema behind `s`, if it is a table, an optional table or an array of tables.
fn object_of<'a>(root: &'a Value, s: &'a Value) -> Option<(&'a Value, bool)> {
    let s = resolve(root, s);
    if s.get("properties").is_some() {
        return Some((s, false));
    }
    if let Some(alts) = s.get("anyOf").and_then(Value::as_array) {
        for a in alts {
            if let Some(o) = object_of(root, a) {
                return Some(o);
            }
        }
    }
    if let Some(items) = s.get("items") {
        let items = resolve(root, items);
        if items.get("properties").is_some() {
            return Some((items, true));
        }
    }
    None
}

fn type_name(root: &Value, s: &Value) -> String {
    let s = resolve(root, s);
    if let Some(alts) = s.get("anyOf").or_else(|| s.get("oneOf")).and_then(Value::as_array) {
        let consts: Vec<String> = alts
            .iter()
            .filter_map(|a| resolve(root, a).get("const").and_then(Value::as_str))
            .map(|c| format!("`\"{c}\"`"))
            .collect();
        if !consts.is_empty() {
            return consts.join(" \\| ");
        }
        let parts: Vec<String> = alts
            .iter()
            .filter(|a| a.get("type").and_then(Value::as_str) != Some("null"))
            .map(|a| type_name(root, a))
            .collect();
        return parts.join(" or ");
    }
    if let Some(en) = s.get("enum").and_then(Value::as_array) {
        return en
            .iter()
            .filter_map(Value::as_str)
            .map(|c| format!("`\"{c}\"`"))
            .collect::<Vec<_>>()
            .join(" \\| ");
    }
    let t: Vec<&str> = match s.get("type") {
        Some(Value::String(t)) => vec![t.as_str()],
        Some(Value::Array(ts)) => ts.iter().filter_map(Value::as_str).collect(),
        _ => vec![],
    };
    let t: Vec<&str> = t.into_iter().filter(|x| *x != "null").collect();
    match t.first().copied() {
        Some("array") => {
            let item = s.get("items").map(|i| type_name(root, i)).unwrap_or_default();
            match s.get("maxItems").and_then(Value::as_u64) {
                Some(n) if s.get("minItems").and_then(Value::as_u64) == Some(n) => {
                    format!("[{item}; {n}]")
                }
                _ => format!("array of {item}"),
            }
        }
        Some("object") => "table".to_string(),
        Some("number") => "float".to_string(),
        Some(x) => x.to_string(),
        None => "value".to_string(),
    }
}

fn table(root: &Value, s: &Value, path: &str, out: &mut String) {
    let s = resolve(root, s);
    let Some(props) = s.get("properties").and_then(Value::as_object) else { return };
    let required: Vec<&str> = s
        .get("required")
        .and_then(Value::as_array)
        .map(|r| r.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let title = if path.is_empty() { "top level".to_string() } else { format!("`[{path}]`") };
    let _ = writeln!(out, "#### {title}\n");
    if let Some(d) = s.get("description").and_then(Value::as_str) {
        let _ = writeln!(out, "{}\n", d.replace('\n', " "));
    }
    let _ = writeln!(out, "| key | type | default | meaning |\n|---|---|---|---|");
    let mut nested = Vec::new();
    for (k, p) in props {
        let sub = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
        let desc = p
            .get("description")
            .or_else(|| resolve(root, p).get("description"))
            .and_then(Value::as_str)
            .unwrap_or("")
            .replace('\n', " ");
        let (ty, deflt) = match object_of(root, p) {
            Some((o, is_array)) => {
                nested.push((o, if is_array { format!("[{sub}]") } else { sub.clone() }));
                let ty = if is_array { "array of tables" } else { "table" };
                (
                    ty.to_string(),
                    if required.contains(&k.as_str()) { "required" } else { "optional" },
                )
            }
            None => (
                type_name(root, p),
                if required.contains(&k.as_str()) { "required" } else { "none" },
            ),
        };
        let deflt = match p.get("default") {
            Some(d) if !d.is_object() && !d.is_null() => format!("`{d}`"),
            _ => deflt.to_string(),
        };
        let _ = writeln!(out, "| `{k}` | {ty} | {deflt} | {desc} |");
    }
    let _ = writeln!(out);
    for (o, sub) in nested {
        table(root, o, &sub, out);
    }
}

//! Reading a scene's TOML text: syntax errors with line and column, then one pass over the
//! parsed tree against the scene's JSON Schema that reports every unknown key (with the allowed
//! keys), wrong type and bad choice at once, then serde deserialization into [`Scene`].

use std::ops::Range;

use serde_json::Value;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::{Scene, SceneProblem};

/// Byte offset → 1-based (line, column in characters).
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

fn problem_at(
    text: &str,
    span: Option<Range<usize>>,
    field: &str,
    message: String,
) -> SceneProblem {
    let loc = span.map(|s| line_column(text, s.start));
    SceneProblem {
        field: field.to_string(),
        message,
        line: loc.map(|l| l.0),
        column: loc.map(|l| l.1),
    }
}

/// The JSON Schema of a scene file, generated from the [`Scene`] type.
pub fn scene_schema() -> Value {
    schemars::schema_for!(Scene).to_value()
}

/// Parses and type-checks a scene's text. On failure, returns every problem found.
pub(crate) fn parse_scene(text: &str) -> Result<Scene, Vec<SceneProblem>> {
    if text.trim().is_empty() {
        return Err(vec![SceneProblem::new(
            "",
            "the scene file is empty; start from an embedded scene, e.g. \
             `cosim scene show sheet-flow-quick > my-scene.toml`",
        )]);
    }
    let (root, errors) = DeTable::parse_recoverable(text);
    // Later syntax errors mostly cascade from the first: report the first, count the rest.
    if let Some(first) = errors.iter().min_by_key(|e| e.span().map_or(usize::MAX, |s| s.start)) {
        let more = match errors.len() - 1 {
            0 => String::new(),
            n => format!(" ({n} further syntax errors may follow from this one)"),
        };
        return Err(vec![problem_at(
            text,
            first.span(),
            "<toml syntax>",
            format!("TOML syntax error: {}{more}", first.message().trim()),
        )]);
    }
    let schema = scene_schema();
    let mut walker = Walker { root: &schema, text, out: Vec::new() };
    walker.object(&schema, root.get_ref(), root.span(), "");
    if !walker.out.is_empty() {
        return Err(walker.out);
    }
    toml::from_str::<Scene>(text).map_err(|e| {
        let field = e
            .span()
            .and_then(|span| path_at(root.get_ref(), span.start, ""))
            .unwrap_or_else(|| "<scene>".to_string());
        vec![problem_at(text, e.span(), &field, e.message().trim().to_string())]
    })
}

/// The dotted path (`recording.compression`, `particles.list[3].radius_m`) of the innermost
/// value whose span holds byte `offset`, for errors that serde reports by position only.
fn path_at(table: &DeTable<'_>, offset: usize, prefix: &str) -> Option<String> {
    table.iter().find_map(|(key, v)| {
        let path = join(prefix, key.get_ref());
        value_path_at(v, offset, path)
    })
}

fn value_path_at(v: &Spanned<DeValue<'_>>, offset: usize, path: String) -> Option<String> {
    let inner = match v.get_ref() {
        DeValue::Table(t) => path_at(t, offset, &path),
        DeValue::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, item)| value_path_at(item, offset, format!("{path}[{i}]"))),
        _ => None,
    };
    inner.or_else(|| v.span().contains(&offset).then_some(path))
}

/// Span of the value at a dotted path such as `particles.list[3].position_m`, if present.
pub(crate) fn locate(text: &str, path: &str) -> Option<Range<usize>> {
    let root = DeTable::parse(text).ok()?;
    let mut span = root.span();
    let mut current: Option<&DeValue<'_>> = None;
    let mut table: Option<&DeTable<'_>> = Some(root.get_ref());
    for seg in path.split('.').filter(|s| !s.is_empty()) {
        let (key, indices) = match seg.find('[') {
            Some(i) => (&seg[..i], &seg[i..]),
            None => (seg, ""),
        };
        let t = match (table, current) {
            (Some(t), _) => t,
            (None, Some(DeValue::Table(t))) => t,
            _ => return Some(span),
        };
        let Some(v) = t.get(key) else { return Some(span) };
        span = v.span();
        let mut value = v.get_ref();
        for idx in indices.split(['[', ']']).filter(|s| !s.is_empty()) {
            let Ok(i) = idx.parse::<usize>() else { return Some(span) };
            match value {
                DeValue::Array(a) => match a.get(i) {
                    Some(item) => {
                        span = item.span();
                        value = item.get_ref();
                    }
                    None => return Some(span),
                },
                _ => return Some(span),
            }
        }
        current = Some(value);
        table = None;
    }
    Some(span)
}

/// Edit distance, for "did you mean".
fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let cost = usize::from(ca != *cb);
            cur[j + 1] = (prev[j] + cost).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() { key.to_string() } else { format!("{path}.{key}") }
}

fn kind(v: &DeValue<'_>) -> String {
    match v {
        DeValue::String(s) => format!("the string \"{s}\""),
        DeValue::Integer(i) => format!("the integer {i}"),
        DeValue::Float(f) => format!("the float {f}"),
        DeValue::Boolean(b) => format!("the boolean {b}"),
        DeValue::Datetime(d) => format!("the date-time {d}"),
        DeValue::Array(_) => "an array".to_string(),
        DeValue::Table(_) => "a table".to_string(),
    }
}

fn type_word(t: &str) -> &'static str {
    match t {
        "number" => "a number",
        "integer" => "an integer",
        "string" => "a string",
        "boolean" => "a boolean (true or false)",
        "array" => "an array",
        "object" => "a table",
        _ => "a value",
    }
}

/// First sentence of a schema description, for context in messages.
fn hint(schema: &Value) -> String {
    schema
        .get("description")
        .and_then(Value::as_str)
        .map(|d| {
            let d = d.replace('\n', " ");
            let first = d.split(". ").next().unwrap_or(&d).trim_end_matches('.').to_string();
            format!(" ({first})")
        })
        .unwrap_or_default()
}

struct Walker<'s> {
    root: &'s Value,
    text: &'s str,
    out: Vec<SceneProblem>,
}

impl<'s> Walker<'s> {
    fn resolve(&self, mut s: &'s Value) -> &'s Value {
        for _ in 0..32 {
            match s.get("$ref").and_then(Value::as_str) {
                Some(r) => match self.root.pointer(r.trim_start_matches('#')) {
                    Some(t) => s = t,
                    None => return s,
                },
                None => return s,
            }
        }
        s
    }

    fn push(&mut self, span: Range<usize>, field: &str, message: String) {
        self.out.push(problem_at(self.text, Some(span), field, message));
    }

    fn value(&mut self, schema: &'s Value, v: &Spanned<DeValue<'_>>, path: &str) {
        let s = self.resolve(schema);
        let alts = s.get("anyOf").or_else(|| s.get("oneOf")).and_then(Value::as_array);
        if let Some(alts) = alts {
            let alts: Vec<&Value> = alts
                .iter()
                .map(|a| self.resolve(a))
                .filter(|a| a.get("type").and_then(Value::as_str) != Some("null"))
                .collect();
            let consts: Vec<&str> =
                alts.iter().filter_map(|a| a.get("const").and_then(Value::as_str)).collect();
            if !alts.is_empty() && consts.len() == alts.len() {
                self.choice(&consts, v, path, s);
                return;
            }
            let mut best: Option<Vec<SceneProblem>> = None;
            for a in alts {
                let mut w = Walker { root: self.root, text: self.text, out: Vec::new() };
                w.value(a, v, path);
                if w.out.is_empty() {
                    return;
                }
                if best.as_ref().is_none_or(|b| w.out.len() < b.len()) {
                    best = Some(w.out);
                }
            }
            self.out.extend(best.unwrap_or_default());
            return;
        }
        if let Some(en) = s.get("enum").and_then(Value::as_array) {
            let names: Vec<&str> = en.iter().filter_map(Value::as_str).collect();
            self.choice(&names, v, path, s);
            return;
        }
        let types: Vec<&str> = match s.get("type") {
            Some(Value::String(t)) => vec![t.as_str()],
            Some(Value::Array(ts)) => ts.iter().filter_map(Value::as_str).collect(),
            _ => vec![],
        };
        let types: Vec<&str> = types.into_iter().filter(|t| *t != "null").collect();
        if !types.is_empty() {
            let ok = match v.get_ref() {
                DeValue::String(_) => types.contains(&"string"),
                DeValue::Integer(_) => types.contains(&"integer") || types.contains(&"number"),
                DeValue::Float(_) => types.contains(&"number"),
                DeValue::Boolean(_) => types.contains(&"boolean"),
                DeValue::Datetime(_) => false,
                DeValue::Array(_) => types.contains(&"array"),
                DeValue::Table(_) => types.contains(&"object"),
            };
            if !ok {
                let want = types.iter().map(|t| type_word(t)).collect::<Vec<_>>().join(" or ");
                let extra = if matches!(v.get_ref(), DeValue::Float(_)) && types == ["integer"] {
                    " (write it without a decimal point)"
                } else {
                    ""
                };
                self.push(
                    v.span(),
                    path,
                    format!("must be {want}, found {}{extra}{}", kind(v.get_ref()), hint(s)),
                );
                return;
            }
        }
        match v.get_ref() {
            DeValue::Table(t) => self.object(s, t, v.span(), path),
            DeValue::Array(a) => {
                let n = a.len() as u64;
                let min = s.get("minItems").and_then(Value::as_u64);
                let max = s.get("maxItems").and_then(Value::as_u64);
                if min == max && min.is_some_and(|m| m != n) {
                    self.push(
                        v.span(),
                        path,
                        format!(
                            "must have exactly {} elements, found {n}{}",
                            min.unwrap_or(0),
                            hint(s)
                        ),
                    );
                } else if min.is_some_and(|m| n < m) || max.is_some_and(|m| n > m) {
                    self.push(v.span(), path, format!("has {n} elements{}", hint(s)));
                }
                if let Some(items) = s.get("items") {
                    for (i, item) in a.iter().enumerate() {
                        self.value(items, item, &format!("{path}[{i}]"));
                    }
                }
            }
            DeValue::Integer(i) => {
                let parsed = i128::from_str_radix(i.as_str().replace('_', "").as_str(), i.radix());
                let Ok(x) = parsed else {
                    self.push(v.span(), path, format!("is not a valid integer: {i}"));
                    return;
                };
                let format = s.get("format").and_then(Value::as_str).unwrap_or("");
                let max = match format {
                    "uint8" => Some(u8::MAX as i128),
                    "uint16" => Some(u16::MAX as i128),
                    "uint32" => Some(u32::MAX as i128),
                    "uint64" | "uint" => Some(u64::MAX as i128),
                    _ => None,
                };
                let min = s.get("minimum").and_then(Value::as_f64);
                if types.contains(&"integer")
                    && (min.is_some_and(|m| (x as f64) < m) || max.is_some_and(|m| x > m))
                {
                    self.push(
                        v.span(),
                        path,
                        format!(
                            "= {x} is out of range [{}, {}]{}",
                            min.unwrap_or(f64::NEG_INFINITY),
                            max.unwrap_or(i128::MAX),
                            hint(s)
                        ),
                    );
                }
            }
            DeValue::Float(f) => {
                let x: f64 = f.as_str().replace('_', "").parse().unwrap_or(f64::NAN);
                if !x.is_finite() {
                    self.push(v.span(), path, format!("= {f} must be a finite number{}", hint(s)));
                }
            }
            _ => {}
        }
    }

    fn choice(&mut self, allowed: &[&str], v: &Spanned<DeValue<'_>>, path: &str, s: &Value) {
        let list = allowed.iter().map(|a| format!("\"{a}\"")).collect::<Vec<_>>().join(", ");
        match v.get_ref() {
            DeValue::String(x) if allowed.contains(&x.as_ref()) => {}
            DeValue::String(x) => {
                let near = allowed.iter().min_by_key(|a| levenshtein(a, x)).copied();
                let dym = near
                    .filter(|n| levenshtein(n, x) <= 3)
                    .map(|n| format!(" (did you mean \"{n}\"?)"))
                    .unwrap_or_default();
                self.push(
                    v.span(),
                    path,
                    format!("= \"{x}\" is not one of {list}{dym}{}", hint(s)),
                );
            }
            other => self.push(
                v.span(),
                path,
                format!("must be one of the strings {list}, found {}", kind(other)),
            ),
        }
    }

    fn object(&mut self, schema: &'s Value, t: &DeTable<'_>, span: Range<usize>, path: &str) {
        static EMPTY: std::sync::LazyLock<serde_json::Map<String, Value>> =
            std::sync::LazyLock::new(serde_json::Map::new);
        let s = self.resolve(schema);
        let props = s.get("properties").and_then(Value::as_object).unwrap_or(&EMPTY);
        let closed = s.get("additionalProperties") == Some(&Value::Bool(false));
        for (k, v) in t.iter() {
            let key: &str = k.get_ref();
            let field = join(path, key);
            match props.get(key) {
                Some(sub) => self.value(sub, v, &field),
                None if closed => {
                    let allowed = props.keys().map(String::as_str).collect::<Vec<_>>();
                    let near = allowed
                        .iter()
                        .min_by_key(|a| levenshtein(a, key))
                        .filter(|a| levenshtein(a, key) <= 3 || a.starts_with(key))
                        .map(|a| format!(" (did you mean `{}`?)", join(path, a)))
                        .unwrap_or_default();
                    let table = if path.is_empty() {
                        "at the top level".to_string()
                    } else {
                        format!("in [{path}]")
                    };
                    self.push(
                        k.span(),
                        &field,
                        format!(
                            "unknown key `{key}`{near}; allowed keys {table}: {}",
                            allowed.join(", ")
                        ),
                    );
                }
                None => {}
            }
        }
        if let Some(req) = s.get("required").and_then(Value::as_array) {
            for r in req.iter().filter_map(Value::as_str) {
                if !t.contains_key(r) {
                    let sub = props.get(r).map(|p| hint(self.resolve(p))).unwrap_or_default();
                    let table =
                        if path.is_empty() { "the scene".to_string() } else { format!("[{path}]") };
                    self.push(
                        span.clone(),
                        &join(path, r),
                        format!("missing required key `{r}` in {table}{sub}"),
                    );
                }
            }
        }
    }
}

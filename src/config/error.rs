//! Input errors: each names the file, the line (when known), the key and what is allowed.

use std::fmt;
use std::path::{Path, PathBuf};

/// A rejected input. `main` prints it and exits with code 2.
#[derive(Debug, Clone, PartialEq)]
pub struct InputError {
    /// The input file (or the packing file it points to).
    pub file: PathBuf,
    /// 1-based line, when the key can be located.
    pub line: Option<usize>,
    /// Dotted key path, e.g. `material.mu` or `stage[2].pressure`.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl InputError {
    /// An error on `key` of `file`. The line is looked up in `file` when it can be read and
    /// holds the key (or its table); otherwise it stays unknown. Errors found after parsing
    /// (e.g. those that need the packing: `md.dt` above the stability limit, a malformed
    /// `particles.file`) thus still name the line of their key.
    pub fn new(file: &Path, key: impl Into<String>, message: impl Into<String>) -> Self {
        let mut e = Self::unlocated(file, key, message);
        if !e.key.is_empty() {
            if let Ok(text) = std::fs::read_to_string(file) {
                e.line = locate(&text, &e.key);
            }
        }
        e
    }

    /// An error on `key` of `file` whose line is left unknown (the caller locates it in the
    /// text it parsed).
    pub(crate) fn unlocated(
        file: &Path,
        key: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            file: file.to_path_buf(),
            line: None,
            key: key.into(),
            message: message.into(),
        }
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if self.key.is_empty() {
            write!(f, ": {}", self.message)
        } else {
            write!(f, ": key `{}`: {}", self.key, self.message)
        }
    }
}

impl std::error::Error for InputError {}

/// Finds the line of a dotted key path (`a.b`, `stage[1].kind`) in a TOML text. Returns the
/// line of the deepest part of the path that exists, so a missing key points at its table.
pub fn locate(text: &str, key: &str) -> Option<usize> {
    use toml_edit::{Item, TableLike, Value};
    let doc = toml_edit::Document::parse(text).ok()?;
    let mut table: &dyn TableLike = doc.as_table();
    let mut best: Option<usize> = None;
    for part in key.split('.') {
        let (name, index) = match part.find('[') {
            Some(p) => (
                &part[..p],
                part[p + 1..part.len().saturating_sub(1)]
                    .parse::<usize>()
                    .ok(),
            ),
            None => (part, None),
        };
        let Some((k, item)) = table.get_key_value(name) else {
            break;
        };
        best = k.span().map(|s| s.start).or(best);
        match (index, item) {
            (Some(i), Item::ArrayOfTables(a)) => match a.get(i) {
                Some(t) => {
                    best = t.span().map(|s| s.start).or(best);
                    table = t;
                }
                None => break,
            },
            (Some(i), Item::Value(Value::Array(a))) => {
                best = a.get(i).and_then(|v| v.span()).map(|s| s.start).or(best);
                break;
            }
            (_, item) => match item.as_table_like() {
                Some(t) => table = t,
                None => break,
            },
        }
    }
    best.map(|off| line_of(text, off))
}

/// 1-based line of a byte offset.
pub fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())]
        .bytes()
        .filter(|&b| b == b'\n')
        .count()
        + 1
}

pub(super) fn serde_error(path: &Path, text: &str, e: &toml::de::Error) -> InputError {
    let msg = e.message().trim().to_string();
    let (line, key) = match e.span() {
        Some(span) => {
            let line = line_of(text, span.start);
            (Some(line), key_at(text, span.start, &msg))
        }
        None => (None, String::new()),
    };
    let message = if let Some(field) = between(&msg, "unknown field `", "`") {
        unknown_key_message(field, &msg)
    } else if between(&msg, "missing field `", "`").is_some() {
        format!("is required: {}", required_hint(&key))
    } else if msg.starts_with("invalid type")
        || msg.starts_with("invalid value")
        || msg.starts_with("invalid length")
    {
        plain_expected(&msg)
    } else {
        msg
    };
    InputError {
        file: path.to_path_buf(),
        line,
        key,
        message,
    }
}

/// "unknown field `x`, expected one of `a`, `b`" → the allowed keys and, for a likely typo,
/// the key that was probably meant.
fn unknown_key_message(field: &str, msg: &str) -> String {
    let allowed: Vec<&str> = match msg.split_once(", expected ") {
        Some((_, list)) => list.split('`').skip(1).step_by(2).collect(),
        None => Vec::new(),
    };
    let mut out = format!("unknown key `{field}`");
    let close = allowed
        .iter()
        .map(|a| (edit_distance(field, a), *a))
        .filter(|(d, a)| *d <= 2.max(a.len() / 4) && *d < a.len())
        .min_by_key(|x| x.0);
    if let Some((_, a)) = close {
        out.push_str(&format!(" (did you mean `{a}`?)"));
    }
    if allowed.is_empty() {
        out.push_str("; see docs/input.md for the keys of this table");
    } else {
        let list: Vec<String> = allowed.iter().map(|a| format!("`{a}`")).collect();
        out.push_str(&format!("; allowed keys here: {}", list.join(", ")));
    }
    out
}

/// Levenshtein distance (for "did you mean").
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for j in 0..b.len() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != b[j]))
                .min(row[j] + 1)
                .min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// What a required key holds, for "missing field" errors (`key` is its dotted path).
fn required_hint(key: &str) -> String {
    let last = key.rsplit('.').next().unwrap_or(key);
    let last = last.split('[').next().unwrap_or(last);
    match last {
        "version" => "the format version of the input file; allowed: 1".into(),
        "method" => "the method; allowed: \"md\", \"cd\"".into(),
        "particles" => "a [particles] table: `count`, `d_min`, `d_max`, `density`, `solid_fraction` to generate a packing, or `file` to read one".into(),
        "material" => "a [material] table with `kn`, `mu` and `restitution` or `gamma_n` (or, with `normal = \"hertz\"`, `young`, `poisson`, `restitution` and `mu`)".into(),
        "kn" => "the normal stiffness kn, N/m; allowed: a number > 0".into(),
        "mu" => "the friction coefficient; allowed: a number >= 0".into(),
        "stage" => "at least one [[stage]] table; allowed kinds: \"compaction\", \"relaxation\", \"run\", \"triaxial\", \"wet\"".into(),
        "kind" => "the stage kind; allowed: \"compaction\", \"relaxation\", \"run\", \"triaxial\", \"wet\"".into(),
        _ => "see docs/input.md".into(),
    }
}

/// Rewrites serde's "expected f64" and the like in words.
fn plain_expected(msg: &str) -> String {
    let Some((head, expected)) = msg.rsplit_once(", expected ") else {
        return msg.to_string();
    };
    let words = match expected.trim() {
        "f64" | "f32" => "a number (e.g. 1.0e3, without quotes)".to_string(),
        "u64" | "u32" | "usize" => "a non-negative integer (e.g. 100, without quotes)".to_string(),
        "a boolean" => "true or false (without quotes)".to_string(),
        "a string" => "a quoted string (e.g. \"md\")".to_string(),
        "a sequence" => "an array (e.g. [1.0, 1.0, 1.0])".to_string(),
        e if e.starts_with("an array of length") => {
            format!("{e} (e.g. [1.0, 1.0, 1.0])")
        }
        e => e.to_string(),
    };
    format!("{head}; allowed: {words}")
}

fn between<'a>(s: &'a str, a: &str, b: &str) -> Option<&'a str> {
    let i = s.find(a)? + a.len();
    let j = s[i..].find(b)? + i;
    Some(&s[i..j])
}

/// The dotted key at a byte offset: the table header in force there plus the key on the line.
fn key_at(text: &str, offset: usize, msg: &str) -> String {
    let upto = &text[..offset.min(text.len())];
    let line_start = upto.rfind('\n').map(|p| p + 1).unwrap_or(0);
    let line_end = text[line_start..]
        .find('\n')
        .map(|p| p + line_start)
        .unwrap_or(text.len());
    let line = text[line_start..line_end].trim();
    let mut header = String::new();
    let mut stage_index: i64 = -1;
    for l in text[..line_start].lines() {
        let l = l.trim();
        if l.starts_with("[[") {
            let name = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            if name == "stage" {
                stage_index += 1;
                header = format!("stage[{stage_index}]");
            } else {
                header = name;
            }
        } else if l.starts_with('[') {
            header = l.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        }
    }
    let field =
        between(msg, "unknown field `", "`").or_else(|| between(msg, "missing field `", "`"));
    let here = if line.starts_with('[') {
        let l = line.trim_matches(|c| c == '[' || c == ']').trim();
        if line.starts_with("[[") && l == "stage" {
            format!("stage[{}]", stage_index + 1)
        } else {
            l.to_string()
        }
    } else {
        let k = line.split('=').next().unwrap_or("").trim().to_string();
        if header.is_empty() {
            k
        } else {
            format!("{header}.{k}")
        }
    };
    match field {
        Some(f) if line.starts_with('[') || line.is_empty() => {
            if here.is_empty() {
                f.to_string()
            } else {
                format!("{here}.{f}")
            }
        }
        Some(f) if !line.contains(f) => {
            if header.is_empty() {
                f.to_string()
            } else {
                format!("{header}.{f}")
            }
        }
        _ => here,
    }
}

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

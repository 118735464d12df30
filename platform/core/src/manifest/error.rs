//! Located errors: file, line, column, field and reason.

use crate::suggest::did_you_mean;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use super::sweep::*;

/// One problem in a manifest, located.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestError {
    /// The file.
    pub file: PathBuf,
    /// 1-based line (0 when the problem has no place, e.g. an unreadable file).
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// Dotted path of the field, e.g. `env[1].horizon`.
    pub field: String,
    /// What is wrong and what is allowed.
    pub reason: String,
}

impl fmt::Display for ManifestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let place = if self.line > 0 {
            format!("{}:{}:{}", self.file.display(), self.line, self.column)
        } else {
            self.file.display().to_string()
        };
        if self.field.is_empty() {
            write!(f, "{place}: {}", self.reason)
        } else {
            write!(f, "{place}: {}: {}", self.field, self.reason)
        }
    }
}

/// Every problem found in a manifest.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestErrors(pub Vec<ManifestError>);

impl fmt::Display for ManifestErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for e in &self.0 {
            writeln!(f, "error: {e}")?;
        }
        write!(
            f,
            "{} error{} in the manifest",
            self.0.len(),
            if self.0.len() == 1 { "" } else { "s" }
        )
    }
}

impl std::error::Error for ManifestErrors {}

/// Collects located errors while validation goes on.
pub(super) struct Report<'a> {
    pub(super) file: &'a Path,
    pub(super) text: &'a str,
    pub(super) errors: Vec<ManifestError>,
}

impl Report<'_> {
    pub(super) fn at(
        &mut self,
        span: Option<Range<usize>>,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) {
        let (field, mut reason) = (field.into(), reason.into());
        let (line, column) = match span {
            Some(s) if s == COMMAND_LINE => {
                if !field.starts_with("--set") {
                    reason.push_str(" (set by --set on the command line)");
                }
                (0, 0)
            }
            Some(s) => line_col(self.text, s.start),
            None => (0, 0),
        };
        self.errors.push(ManifestError {
            file: self.file.to_path_buf(),
            line,
            column,
            field,
            reason,
        });
    }
    /// Records a serde/toml error, turning "unknown field" lists into a suggestion.
    pub(super) fn toml(&mut self, field: &str, err: &toml::de::Error) {
        self.at(err.span(), field, improve_message(err.message()));
    }
}

pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// `unknown field `horizn`, expected one of `a`, `b`` → `unknown field `horizn`; did you mean
/// `horizon`? (allowed: a, b)`.
pub(super) fn improve_message(msg: &str) -> String {
    let msg = msg.trim();
    if let Some(rest) = msg.strip_prefix("unknown field `") {
        if let Some((field, tail)) = rest.split_once('`') {
            let allowed: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
            return format!(
                "unknown field `{field}`{} (allowed: {})",
                did_you_mean(field, allowed.iter().copied()),
                allowed.join(", ")
            );
        }
    }
    msg.to_string()
}

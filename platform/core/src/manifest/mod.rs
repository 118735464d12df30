//! Experiment manifests: TOML in, a validated list of fully resolved runs out.
//!
//! Parsing is strict (serde with `deny_unknown_fields`) and validation reports every error it
//! can find at once, each with file, line, column, field and reason, plus the allowed values or
//! the closest valid name. See `experiments/README.md` for the format.
//!
//! `raw` is what serde reads (spans kept), `error` the located errors, `resolve` turns
//! the entries into runs (labels, the sweep grid of `sweep` with the `--set` overrides,
//! seeds), `entries` resolves one `[[env]]` or `[[method]]` entry with its `scene` and
//! `data`, and `spec` is the typed result the runner reads.

mod data;
mod entries;
mod error;
mod raw;
mod resolve;
mod scene;
mod spec;
mod sweep;

pub use error::{ManifestError, ManifestErrors};
pub use scene::CHECKS;
pub use spec::{
    DataSpec, EnvSpec, Expert, InitialStates, LeaderboardSpec, Manifest, MethodSpec, Phase, RunSpec,
};
pub use sweep::Override;

use crate::registry::Registry;
use serde::Deserialize;
use std::path::Path;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use self::{error::*, raw::*, resolve::*};

/// Reads and validates the manifest at `path`; on failure returns every error found.
pub fn load(path: &Path, registry: &Registry) -> Result<Manifest, ManifestErrors> {
    load_with(path, registry, &[])
}

/// [`load`] with command-line overrides applied to every run they address.
pub fn load_with(
    path: &Path,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Manifest, ManifestErrors> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        ManifestErrors(vec![ManifestError {
            file: path.to_path_buf(),
            line: 0,
            column: 0,
            field: String::new(),
            reason: format!("cannot read the manifest: {e}"),
        }])
    })?;
    parse_with(path, &text, registry, overrides)
}

/// Validates manifest `text` (as if read from `path`, which also anchors relative paths).
pub fn parse(path: &Path, text: &str, registry: &Registry) -> Result<Manifest, ManifestErrors> {
    parse_with(path, text, registry, &[])
}

/// [`parse`] with command-line overrides.
pub fn parse_with(
    path: &Path,
    text: &str,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Manifest, ManifestErrors> {
    let mut report = Report {
        file: path,
        text,
        errors: Vec::new(),
    };
    let root = match DeTable::parse(text) {
        Ok(root) => root,
        Err(e) => {
            report.at(
                e.span(),
                "",
                format!("not valid TOML: {}", e.message().trim()),
            );
            return Err(ManifestErrors(report.errors));
        }
    };
    let root_span = root.span();
    let mut table = root.into_inner();
    let envs_raw = take_array(&mut table, "env", &mut report);
    let methods_raw = take_array(&mut table, "method", &mut report);
    let header: Option<RawHeader> = deserialize(
        Spanned::new(root_span, DeValue::Table(table)),
        "",
        &mut report,
    );
    let envs: Vec<RawEnv> = envs_raw
        .into_iter()
        .enumerate()
        .filter_map(|(i, v)| deserialize(v, &format!("env[{i}]"), &mut report))
        .collect();
    let methods: Vec<RawMethod> = methods_raw
        .into_iter()
        .enumerate()
        .filter_map(|(i, v)| deserialize(v, &format!("method[{i}]"), &mut report))
        .collect();
    let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    // A header that does not parse still lets the entries be checked, under a placeholder name.
    let header_ok = header.is_some();
    let header = header.unwrap_or(RawHeader {
        name: Spanned::new(0..0, "unnamed".into()),
        description: String::new(),
        seeds: None,
        iterate_every: None,
        leaderboard: None,
        sweep: Vec::new(),
    });
    let checked = check(
        header,
        envs,
        methods,
        overrides,
        registry,
        &base,
        &mut report,
    )
    .filter(|_| header_ok);
    match checked {
        Some(mut m) if report.errors.is_empty() => {
            m.path = path.to_path_buf();
            m.text = text.to_string();
            Ok(m)
        }
        _ => {
            report.errors.sort_by_key(|e| (e.line, e.column));
            Err(ManifestErrors(report.errors))
        }
    }
}

fn take_array<'i>(
    table: &mut DeTable<'i>,
    key: &str,
    report: &mut Report,
) -> Vec<Spanned<DeValue<'i>>> {
    let Some(v) = table.remove(key) else {
        return Vec::new();
    };
    let span = v.span();
    match v.into_inner() {
        DeValue::Array(items) => items.into_iter().collect(),
        _ => {
            report.at(Some(span), key, format!("expected `[[{key}]]` tables"));
            Vec::new()
        }
    }
}

/// Deserializes one table; an unknown key is reported and dropped, and deserialization retried,
/// so that every unknown key of the table is reported, not just the first.
fn deserialize<T: for<'de> Deserialize<'de>>(
    v: Spanned<DeValue<'_>>,
    field: &str,
    report: &mut Report,
) -> Option<T> {
    use serde::de::IntoDeserializer;
    let mut v = v;
    for _ in 0..64 {
        match T::deserialize(v.clone().into_deserializer()) {
            Ok(t) => return Some(t),
            Err(e) => {
                report.toml(field, &e);
                let unknown = e
                    .message()
                    .strip_prefix("unknown field `")
                    .and_then(|r| r.split_once('`'))
                    .map(|(k, _)| k.to_string());
                let removed = match (unknown, v.get_mut()) {
                    (Some(key), DeValue::Table(t)) => t.remove(key.as_str()).is_some(),
                    _ => false,
                };
                if !removed {
                    return None;
                }
            }
        }
    }
    None
}

/// The `[leaderboard]` metric and direction of a stored manifest text (`loss`, lower is better,
/// when it has none); `None` if the text no longer parses.
pub fn leaderboard_of(manifest_text: &str) -> Option<(String, bool)> {
    let value: toml::Table = toml::from_str(manifest_text).ok()?;
    let Some(board) = value.get("leaderboard").and_then(|v| v.as_table()) else {
        return Some(("loss".into(), true));
    };
    let metric = board.get("metric")?.as_str()?.to_string();
    let lower = board
        .get("lower_is_better")
        .and_then(|v| v.as_bool())
        .unwrap_or(true);
    Some((metric, lower))
}

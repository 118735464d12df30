//! The file format: what serde reads from a manifest, spans kept for located errors.

use serde::Deserialize;
use std::collections::BTreeMap;
use toml::Spanned;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawHeader {
    pub(super) name: Spanned<String>,
    #[serde(default)]
    pub(super) description: String,
    pub(super) seeds: Option<Spanned<Vec<u64>>>,
    pub(super) iterate_every: Option<Spanned<i64>>,
    pub(super) leaderboard: Option<RawLeaderboard>,
    #[serde(default)]
    pub(super) sweep: Vec<RawSweep>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLeaderboard {
    pub(super) metric: Spanned<String>,
    #[serde(default = "yes")]
    pub(super) lower_is_better: bool,
}

pub(super) fn yes() -> bool {
    true
}

/// A `[[sweep]]` table: a grid axis (`target`, `setting`, `values`) or, with
/// `kind = "random"`, `count` points drawn (seeded by `seed`) from the `settings` list.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSweep {
    pub(super) kind: Option<Spanned<String>>,
    pub(super) target: Option<Spanned<String>>,
    pub(super) setting: Option<Spanned<String>>,
    pub(super) values: Option<Spanned<Vec<toml::Value>>>,
    pub(super) count: Option<Spanned<i64>>,
    pub(super) seed: Option<Spanned<i64>>,
    #[serde(default)]
    pub(super) settings: Vec<RawDraw>,
}

/// One setting of a random sweep and the distribution it is drawn from (exactly one of
/// `uniform`, `log_uniform`, `choice`).
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDraw {
    pub(super) target: Spanned<String>,
    pub(super) setting: Spanned<String>,
    pub(super) uniform: Option<Spanned<Vec<toml::Value>>>,
    pub(super) log_uniform: Option<Spanned<Vec<toml::Value>>>,
    pub(super) choice: Option<Spanned<Vec<toml::Value>>>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawEnv {
    pub(super) name: Spanned<String>,
    pub(super) label: Option<Spanned<String>>,
    #[serde(default)]
    pub(super) params: BTreeMap<String, Spanned<toml::Value>>,
    #[serde(default)]
    pub(super) learn: Vec<Spanned<String>>,
    pub(super) x0: Option<Spanned<toml::Value>>,
    pub(super) horizon: Option<Spanned<toml::Value>>,
    pub(super) dt: Option<Spanned<toml::Value>>,
    pub(super) integrator: Option<Spanned<toml::Value>>,
    #[serde(default)]
    pub(super) options: BTreeMap<String, Spanned<toml::Value>>,
    pub(super) bounds: Option<Spanned<RawBounds>>,
    pub(super) data: Option<RawData>,
    #[serde(default)]
    pub(super) scene: Vec<RawSceneObject>,
    #[serde(default)]
    pub(super) checks: Vec<Spanned<String>>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBounds {
    pub(super) lower: Vec<f64>,
    pub(super) upper: Vec<f64>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawData {
    pub(super) source: Spanned<String>,
    pub(super) x0: Option<Spanned<toml::Value>>,
    pub(super) horizon: Option<Spanned<i64>>,
    pub(super) noise: Option<Spanned<f64>>,
    #[serde(default)]
    pub(super) noise_controls: bool,
    pub(super) seed: Option<Spanned<i64>>,
    pub(super) goal: Option<Spanned<toml::Value>>,
    pub(super) tolerance: Option<Spanned<f64>>,
    #[serde(default)]
    pub(super) phases: Vec<RawPhase>,
    pub(super) inputs: Option<Spanned<Vec<f64>>>,
    pub(super) path: Option<Spanned<String>>,
    #[serde(default)]
    pub(super) expert: BTreeMap<String, Spanned<toml::Value>>,
}

/// One entry of `[env.data] phases`: a fixed-end stretch with its own parameters.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPhase {
    pub(super) steps: Spanned<i64>,
    pub(super) goal: Spanned<toml::Value>,
    #[serde(default)]
    pub(super) params: BTreeMap<String, Spanned<toml::Value>>,
}

/// One `scene` entry of an `[[env]]`.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSceneObject {
    pub(super) name: Spanned<String>,
    pub(super) role: Spanned<String>,
    pub(super) shape: Spanned<String>,
    pub(super) center: Spanned<Vec<f64>>,
    pub(super) size: Spanned<Vec<f64>>,
    pub(super) rotation: Option<Spanned<Vec<f64>>>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMethod {
    pub(super) name: Spanned<String>,
    pub(super) label: Option<Spanned<String>>,
    #[serde(default)]
    pub(super) settings: BTreeMap<String, Spanned<toml::Value>>,
}

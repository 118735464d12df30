//! The resolved form: typed values the runner reads, and the run identity they hash to.

use crate::plugin::{BuiltEnv, Method};
use crate::scene::SceneObject;
use crate::settings::Settings;
use oclab_oc::{Discretization, Integrator};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;

/// How data are produced for an environment.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "source", rename_all = "snake_case")]
pub enum DataSpec {
    /// Optimal trajectories of the environment at its true parameters, one per initial state,
    /// with Gaussian noise of standard deviation `noise` added to the states.
    Optimal {
        /// Initial states.
        x0: InitialStates,
        /// Horizon of each demonstration.
        horizon: usize,
        /// State noise standard deviation.
        noise: f64,
        /// Whether the noise is added to the controls too (`noise_controls = true`).
        #[serde(skip_serializing_if = "std::ops::Not::not")]
        noise_controls: bool,
        /// Seed of the noise, when fixed for every run (`seed = …`); else the run's seed.
        #[serde(skip_serializing_if = "Option::is_none")]
        seed: Option<u64>,
        /// The final state every demonstration is pinned to (`goal = […]`: fixed-end solves).
        #[serde(skip_serializing_if = "Option::is_none")]
        goal: Option<Vec<f64>>,
        /// The solver's PMP-residual tolerance (`tolerance = …`; default the engine's).
        #[serde(skip_serializing_if = "Option::is_none")]
        tolerance: Option<f64>,
        /// Multi-phase demonstrations (`phases = […]`): consecutive fixed-end stretches, each
        /// with its own parameters; empty for one phase over `horizon`.
        #[serde(skip_serializing_if = "Vec::is_empty")]
        phases: Vec<Phase>,
        /// The environment that demonstrates, when not the learner's own (`expert = { … }`).
        #[serde(skip_serializing_if = "Option::is_none")]
        expert: Option<Expert>,
    },
    /// Rollouts under controls drawn uniformly from `[lo, hi]` (seeded by the run's seed, or by
    /// `seed` when given).
    RandomInputs {
        /// Initial states.
        x0: InitialStates,
        /// Horizon of each rollout.
        horizon: usize,
        /// State noise standard deviation.
        noise: f64,
        /// Whether the noise is added to the controls too (`noise_controls = true`).
        #[serde(skip_serializing_if = "std::ops::Not::not")]
        noise_controls: bool,
        /// Seed of the inputs and noise, when fixed for every run (`seed = …`: one data set
        /// shared by all the manifest's seeds, as the reference's scripts record theirs once);
        /// else the run's seed.
        #[serde(skip_serializing_if = "Option::is_none")]
        seed: Option<u64>,
        /// `[lo, hi]` of the uniform input distribution.
        inputs: [f64; 2],
        /// The environment that is rolled out, when not the learner's own (`expert = { … }`).
        #[serde(skip_serializing_if = "Option::is_none")]
        expert: Option<Expert>,
    },
    /// The `/demonstrations` channel of an oclab MCAP file.
    Mcap {
        /// Path to the file (absolute, resolved against the manifest's folder).
        path: PathBuf,
        /// SHA-256 of its content when the manifest was read (part of the run key).
        sha256: String,
    },
}

/// One phase of a multi-phase demonstration: `steps` controls ending at `goal`, under the
/// env's θ* with `params` overriding it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Phase {
    /// Number of controls of the phase.
    pub steps: usize,
    /// The state the phase ends at.
    pub goal: Vec<f64>,
    /// Parameters that differ from the env's θ* in this phase (e.g. the phase's cost weights).
    pub params: BTreeMap<String, f64>,
}

/// The initial states of generated data: given, or drawn with the data.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum InitialStates {
    /// These states, one trajectory each.
    Given(Vec<Vec<f64>>),
    /// `count` states drawn from N(0, normal² I) (every component), with the data's random stream:
    /// the reference's SysID scripts draw theirs with `np.random.randn`.
    Normal {
        /// Standard deviation of every component.
        normal: f64,
        /// How many trajectories.
        count: usize,
    },
}

/// The environment that produces the data when it is not the learner's: the same plugin built
/// with other options — e.g. the environment's true weighted cost (or physics) while the
/// learner's model has a neural one. Its θ* is its plugin's defaults with the env's `params`
/// for the names it shares.
#[derive(Clone, Serialize)]
pub struct Expert {
    /// The expert's options: the env's, overridden by the `expert` table.
    pub options: Settings,
    /// The built expert (not part of the run key).
    #[serde(skip)]
    pub built: BuiltEnv,
}

impl PartialEq for Expert {
    fn eq(&self, other: &Self) -> bool {
        self.options == other.options
    }
}

impl fmt::Debug for Expert {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Expert")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

impl Expert {
    /// The expert's θ in its model's order, taking the values of `params` (the env's θ*) for
    /// the names it shares.
    pub fn param_vector(&self, params: &BTreeMap<String, f64>) -> Vec<f64> {
        self.built
            .params
            .iter()
            .map(|p| params.get(&p.name).copied().unwrap_or(p.default))
            .collect()
    }
}

/// One environment entry with every value resolved.
#[derive(Clone, Serialize)]
pub struct EnvSpec {
    /// Label (unique in the manifest).
    pub label: String,
    /// Plugin name.
    pub plugin: String,
    /// Plugin options.
    pub options: Settings,
    /// Full parameter vector θ* (true values).
    pub params: BTreeMap<String, f64>,
    /// Names of learned parameters.
    pub learn: Vec<String>,
    /// Their indices in θ order (what the names resolve to).
    #[serde(skip)]
    pub learn_indices: Vec<usize>,
    /// Initial states of the task.
    pub x0: Vec<Vec<f64>>,
    /// Horizon T.
    pub horizon: usize,
    /// Time step.
    pub dt: f64,
    /// Integration rule (serialized by its name, `euler` or `rk4`).
    #[serde(serialize_with = "integrator_name")]
    pub integrator: Integrator,
    /// Control bounds (lower, upper).
    pub bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Data for the methods, if any.
    pub data: Option<DataSpec>,
    /// Obstacles, gates and waypoints around the system (`scene = [...]`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub scene: Vec<SceneObject>,
    /// Physics checks run on the final trajectories (`"dynamics"`, `"collision"`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub checks: Vec<String>,
    /// The built environment (not part of the run key).
    #[serde(skip)]
    pub built: BuiltEnv,
}

fn integrator_name<S: serde::Serializer>(i: &Integrator, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(i.name())
}

impl EnvSpec {
    /// The parameter vector in the model's θ order.
    pub fn param_vector(&self) -> Vec<f64> {
        let values = self.built.params.iter();
        values
            .map(|p| self.params.get(&p.name).copied().unwrap_or(p.default))
            .collect()
    }
    /// The discretization of the task.
    pub fn discretization(&self) -> Discretization {
        Discretization {
            dt: self.dt,
            integrator: self.integrator,
        }
    }
}

/// One method entry with its settings resolved.
#[derive(Clone, Serialize)]
pub struct MethodSpec {
    /// Label (unique in the manifest).
    pub label: String,
    /// Plugin name.
    pub plugin: String,
    /// Resolved settings (defaults filled in).
    pub settings: Settings,
    /// The plugin (not part of the run key).
    #[serde(skip)]
    pub method: Arc<dyn Method>,
}

/// How the leaderboard ranks runs.
#[derive(Clone, Debug, Serialize)]
pub struct LeaderboardSpec {
    /// Metric name (its final value per run is ranked).
    pub metric: String,
    /// Whether smaller is better.
    pub lower_is_better: bool,
}

/// One run: an environment, a method, a seed and a point of the sweep grid.
#[derive(Clone, Serialize)]
pub struct RunSpec {
    /// Experiment name.
    pub experiment: String,
    /// The environment entry (with sweep values applied).
    pub env: EnvSpec,
    /// The method entry (with sweep values applied).
    pub method: MethodSpec,
    /// Seed.
    pub seed: u64,
    /// The sweep values of this run, `target.setting = value`.
    pub sweep: Vec<String>,
    /// The `--set` overrides applied to this run, `target.setting = value` (absent when none,
    /// so runs without overrides keep their keys).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<String>,
    /// MCAP logging stride for iterates.
    pub iterate_every: usize,
}

impl RunSpec {
    /// The stable run key: SHA-256 of the resolved settings and the code version.
    pub fn key(&self, code_version: &str) -> String {
        let json = serde_json::to_string(self).expect("run specs serialize");
        crate::identity::run_key(&json, code_version)
    }
    /// The resolved settings as JSON (stored with the run).
    pub fn settings_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("run specs serialize")
    }
}

/// A validated manifest.
pub struct Manifest {
    /// Where it was read from.
    pub path: PathBuf,
    /// Its text (stored with the experiment).
    pub text: String,
    /// Experiment name.
    pub name: String,
    /// Free description.
    pub description: String,
    /// Seeds (non-empty, distinct).
    pub seeds: Vec<u64>,
    /// Leaderboard ranking.
    pub leaderboard: LeaderboardSpec,
    /// Every run the manifest asks for, in a deterministic order.
    pub runs: Vec<RunSpec>,
}

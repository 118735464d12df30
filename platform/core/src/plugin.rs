//! The two plugin kinds: environments (differentiable systems) and methods (what is run on
//! them). A method sees only the [`Task`] — a model behind `dyn DynModel`, its parameters,
//! initial states and data — never which robot it drives.

use crate::context::{MethodError, RunContext};
use crate::scene::{Geometry, PhysicsChecks};
use crate::settings::{SettingSpec, Settings};
use oclab_oc::{Discretization, DynModel, DynObservation, OcResult, Problem, TimeWarp, Trajectory};
use std::collections::BTreeMap;
use std::sync::Arc;

/// One named parameter θ_i of an environment.
#[derive(Clone, Debug)]
pub struct ParamSpec {
    /// Name, as in the model's [`oclab_oc::ModelInfo::params`].
    pub name: String,
    /// The true (reference) value.
    pub default: f64,
    /// What it is, with its unit.
    pub help: String,
    /// A physical size that must stay positive (a mass, a length, an inertia): a manifest
    /// value or a learned one ≤ 0 is refused.
    pub positive: bool,
}

impl ParamSpec {
    /// Builds a spec from string slices.
    pub fn new(name: &str, default: f64, help: &str) -> Self {
        Self {
            name: name.into(),
            default,
            help: help.into(),
            positive: false,
        }
    }
    /// The same, marked as a physical size that must stay positive.
    pub fn positive(mut self) -> Self {
        self.positive = true;
        self
    }
}

/// An environment instance built from its options: the model and its reference set-up, plus
/// what experiments need around it (geometry, physics checks, observation maps).
#[derive(Clone)]
pub struct BuiltEnv {
    /// The differentiable system.
    pub model: Arc<dyn DynModel>,
    /// Its parameters in θ order, with true values (same order as `model.info().params`).
    pub params: Vec<ParamSpec>,
    /// Reference initial state.
    pub x0: Vec<f64>,
    /// Reference horizon T.
    pub horizon: usize,
    /// Reference time step.
    pub dt: f64,
    /// How to draw (and collide) the bodies, if the environment describes them.
    pub geometry: Option<Arc<dyn Geometry>>,
    /// Physics-engine cross-checks, if the environment offers them.
    pub physics: Option<Arc<dyn PhysicsChecks>>,
    /// Named observation maps `y = g(x)` (for sparse demonstrations).
    pub observations: BTreeMap<String, Arc<dyn DynObservation>>,
    /// A good constant initial control guess for cold solves, from the parameters (e.g. hover
    /// thrust); zeros when `None`.
    pub initial_guess: Option<InitialGuess>,
    /// The time warp the model is re-timed by (option `time_warp`), whose coefficients
    /// `beta1 …` are the last entries of θ.
    pub time_warp: Option<TimeWarp>,
}

/// A constant control guess as a function of θ (hover thrust depends on mass and gravity).
pub type InitialGuess = Arc<dyn Fn(&[f64]) -> Vec<f64> + Send + Sync>;

impl BuiltEnv {
    /// An environment with no geometry, physics checks or observation maps (add them with the
    /// `with_*` methods).
    pub fn new(
        model: Arc<dyn DynModel>,
        params: Vec<ParamSpec>,
        x0: Vec<f64>,
        horizon: usize,
        dt: f64,
    ) -> Self {
        Self {
            model,
            params,
            x0,
            horizon,
            dt,
            geometry: None,
            physics: None,
            observations: BTreeMap::new(),
            initial_guess: None,
            time_warp: None,
        }
    }
    /// Adds the geometry.
    pub fn with_geometry(mut self, geometry: Arc<dyn Geometry>) -> Self {
        self.geometry = Some(geometry);
        self
    }
    /// Adds physics checks.
    pub fn with_physics(mut self, physics: Arc<dyn PhysicsChecks>) -> Self {
        self.physics = Some(physics);
        self
    }
    /// Sets the initial control guess of cold solves.
    pub fn with_initial_guess(
        mut self,
        guess: impl Fn(&[f64]) -> Vec<f64> + Send + Sync + 'static,
    ) -> Self {
        self.initial_guess = Some(Arc::new(guess));
        self
    }
    /// The initial control sequence of a cold solve over `horizon` steps with parameters `params`.
    pub fn cold_start(
        &self,
        params: &[f64],
        horizon: usize,
    ) -> Option<Vec<nalgebra::DVector<f64>>> {
        let guess = self.initial_guess.as_ref()?;
        Some(vec![nalgebra::DVector::from_vec(guess(params)); horizon])
    }
    /// Adds an observation map.
    pub fn with_observation(mut self, name: &str, obs: Arc<dyn DynObservation>) -> Self {
        self.observations.insert(name.to_string(), obs);
        self
    }
}

/// An environment plugin: a named family of systems (e.g. `pendulum`).
pub trait Environment: Send + Sync {
    /// Registry name, e.g. `cartpole`.
    fn name(&self) -> &'static str;
    /// One line for `oclab plugins`.
    fn summary(&self) -> &'static str;
    /// Options of the family (e.g. a URDF path), set under `options` in a manifest.
    fn options(&self) -> Vec<SettingSpec> {
        Vec::new()
    }
    /// Builds the system for resolved options; the error says what is wrong with them.
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String>;
}

/// A demonstration or recorded trajectory given to a method.
#[derive(Clone, Debug)]
pub struct Demo {
    /// The trajectory (states may carry noise).
    pub traj: Trajectory,
    /// Its cost under the true parameters, when it came from a solve.
    pub cost: Option<f64>,
    /// The phases of a multi-phase demonstration, in time order (empty: one phase under the
    /// task's θ*).
    pub phases: Vec<DemoPhase>,
}

/// Where a phase of a demonstration starts and the true parameters it was made with.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoPhase {
    /// Index of its first control.
    pub start: usize,
    /// Its true θ (the task's θ* with the phase's overrides).
    pub params: Vec<f64>,
}

/// Everything a method run is given: the system, its true parameters, what is learned, the
/// initial states of the task and the data.
#[derive(Clone)]
pub struct Task {
    /// Experiment name.
    pub experiment: String,
    /// Environment label (the plugin name unless the manifest renamed it).
    pub env_label: String,
    /// The environment.
    pub env: BuiltEnv,
    /// True parameter vector θ* (defaults with manifest overrides).
    pub params: Vec<f64>,
    /// Indices into θ of the parameters to learn.
    pub learn: Vec<usize>,
    /// Initial states of the task (at least one).
    pub x0: Vec<Vec<f64>>,
    /// Horizon T.
    pub horizon: usize,
    /// Time step and integrator.
    pub disc: Discretization,
    /// Optional control bounds (lower, upper).
    pub bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Demonstrations or recorded trajectories (empty when the manifest asks for none).
    pub data: Vec<Demo>,
}

impl Task {
    /// The model.
    pub fn model(&self) -> &dyn DynModel {
        self.env.model.as_ref()
    }
    /// The optimal-control problem from `x0` with parameters `params` over the task's horizon.
    pub fn problem(&self, x0: &[f64], params: &[f64]) -> OcResult<Problem<'_>> {
        self.problem_over(x0, params, self.horizon)
    }
    /// The same over another horizon (a demonstration's own length, say).
    pub fn problem_over(
        &self,
        x0: &[f64],
        params: &[f64],
        horizon: usize,
    ) -> OcResult<Problem<'_>> {
        let p = Problem::new(
            self.model(),
            self.disc,
            params.to_vec(),
            x0.to_vec(),
            horizon,
        )?;
        match &self.bounds {
            Some((lo, hi)) => p.with_bounds(lo.clone(), hi.clone()),
            None => Ok(p),
        }
    }
    /// θ* with the learned entries replaced by `learned` (in `learn` order).
    pub fn with_learned(&self, learned: &[f64]) -> Vec<f64> {
        let mut theta = self.params.clone();
        for (&i, &v) in self.learn.iter().zip(learned) {
            theta[i] = v;
        }
        theta
    }
    /// True values θ*_i of the learned parameters.
    pub fn learned_truth(&self) -> Vec<f64> {
        self.learn.iter().map(|&i| self.params[i]).collect()
    }
    /// Names of the learned parameters.
    pub fn learned_names(&self) -> Vec<String> {
        self.learn
            .iter()
            .map(|&i| self.env.params[i].name.clone())
            .collect()
    }
}

/// A method plugin: an algorithm run on a task (e.g. `oc.ddp`, `pdp.ioc`).
pub trait Method: Send + Sync {
    /// Registry name, e.g. `pdp.ioc`.
    fn name(&self) -> &'static str;
    /// One line for `oclab plugins`.
    fn summary(&self) -> &'static str;
    /// Longer help: what it does, how it is set up, choices made where the thesis is silent.
    fn help(&self) -> &'static str {
        ""
    }
    /// Its settings, set under `settings` in a manifest's `[[method]]`.
    fn settings(&self) -> Vec<SettingSpec>;
    /// Whether the environment must provide data (`[env.data]`).
    fn needs_data(&self) -> bool {
        false
    }
    /// Whether the environment must declare parameters to learn (`learn = [...]`).
    fn needs_learned_params(&self) -> bool {
        false
    }
    /// Runs on `task`, logging through `ctx`. Long loops check [`RunContext::check_cancel`].
    fn run(
        &self,
        task: &Task,
        settings: &Settings,
        ctx: &mut RunContext,
    ) -> Result<(), MethodError>;
}

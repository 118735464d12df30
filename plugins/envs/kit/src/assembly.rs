//! How an environment plugin is assembled: its model with its reference set-up and parameter
//! docs, its geometry, its rapier physics checks and its observation maps ([`Parts`]), with
//! the weighted-feature (`cost = "features"`) and neural (`cost = "neural"`) cost families next
//! to its own weighted-distance cost, the neural dynamics and the time warp the options ask for
//! ([`assemble`]).

use crate::features::{Family, FeatureModel, FeatureSet, ParamMap, Remapped};
use crate::neural_cost::NeuralCostModel;
use crate::neural_dynamics::NeuralDynamicsModel;
use crate::observations::StateComponents;
use crate::physics::{RapierChecks, RapierModel};
use oclab_core::scene::{Geometry, PhysicsChecks};
use oclab_core::{BuiltEnv, ParamSpec, SettingSpec, SettingValue, Settings};
use oclab_oc::{Model, Observation, TimeWarp, Warped};
use std::sync::Arc;

/// The options every environment has: which dynamics and which cost family (the feature sets
/// of [`Family`]).
pub fn cost_options() -> Vec<SettingSpec> {
    cost_options_with(
        Family::NAMES,
        "with cost = \"features\": `distance` (the weighted distances as features) or `poly` (q², q per coordinate and ‖u‖², thesis ch. 4–5)",
    )
}

/// [`cost_options`] with the feature sets `feature_sets`, described by `help`.
pub fn cost_options_with(
    feature_sets: &'static [&'static str],
    help: &'static str,
) -> Vec<SettingSpec> {
    vec![
        SettingSpec::choice(
            "cost",
            &["weights", "features", "neural"],
            "cost family: the environment's weighted distances (`weights`, parameters w*), a weighted feature sum c = ωᵀφ(x,u), h = ω_fᵀφ_f(x) (`features`, parameters w_<feature>, wf_<feature>), or a neural objective c = V(x) + w_u‖u‖², h = V(x) with V an n–n–1 tanh network (`neural`, thesis eq. 3.33; parameters nn_w1_<i>_<j>, nn_b1_<i>, nn_w2_<i>, nn_b2, nn_wu; the network starts at zero: learn it from init = \"independent\")",
        ),
        SettingSpec::choice(
            "dynamics",
            &["physical", "neural"],
            "the model's dynamics: its physics (`physical`), or a network mapping (x_t, u_t) directly to x_{t+1}, (n+m)–2(n+m)–n with tanh on the hidden layer (`neural`, thesis Fig. 3.3d; parameters nd_w1_<i>_<j>, nd_b1_<i>, nd_w2_<i>_<j>, nd_b2_<i>, all 0 by default: learn them with `learn = [\"nd_*\"]` from random values; the integrator does not apply)",
        ),
        SettingSpec::choice("features", feature_sets, help),
        SettingSpec::int(
            "time_warp",
            0,
            "degree s of a polynomial time warp t = β1 τ + … + βs τ^s (thesis ch. 4): the model runs on the demonstration's time axis τ, its dynamics and running cost multiplied by dw/dτ, and θ gains beta1 … betas (beta1 = 1, the others 0: no re-timing); each step is `substeps` RK4 steps with the control held and the running cost integrated along them (the integrator does not apply). 0: no warp",
        )
        .at_least(0.0),
        SettingSpec::int(
            "substeps",
            4,
            "with a time warp: RK4 steps per step of dt (the thesis's code: 4)",
        )
        .at_least(1.0),
    ]
}

/// The time warp the options ask for, and the RK4 steps per step.
fn time_warp(options: &Settings) -> Result<Option<(TimeWarp, usize)>, String> {
    let int = |name: &str, default: i64| match options.0.get(name) {
        Some(SettingValue::Int(v)) => *v,
        _ => default,
    };
    let degree = int("time_warp", 0);
    if degree <= 0 {
        return Ok(None);
    }
    if option(options, "dynamics", "physical") != "physical" {
        return Err("option `time_warp` re-times continuous dynamics; with `dynamics = \"neural\"` (a discrete map) it cannot apply: leave one of them out".into());
    }
    let warp = TimeWarp {
        degree: degree as usize,
    };
    Ok(Some((warp, int("substeps", 4).max(1) as usize)))
}

/// How [`assemble`] makes a model the environment's system: re-timed by the options' warp, or
/// never (neural dynamics, a discrete map, which [`time_warp`] refuses to warp). Two types
/// rather than a branch, so that no `Warped` code is compiled for a model that is never warped:
/// a quarter of each environment crate's build.
trait Retime {
    /// `model`, re-timed by `warp` if there is one and this kind of model can be.
    fn system<W: Model + 'static>(
        model: W,
        warp: Option<(TimeWarp, usize)>,
    ) -> Arc<dyn oclab_oc::DynModel>;
}

/// Continuous dynamics: re-timed when the options ask for a warp.
struct Warpable;

impl Retime for Warpable {
    fn system<W: Model + 'static>(
        model: W,
        warp: Option<(TimeWarp, usize)>,
    ) -> Arc<dyn oclab_oc::DynModel> {
        match warp {
            Some((warp, substeps)) => Arc::new(Warped::new(model, warp, substeps)),
            None => Arc::new(model),
        }
    }
}

/// A discrete map (neural dynamics): never re-timed.
struct Unwarpable;

impl Retime for Unwarpable {
    fn system<W: Model + 'static>(
        model: W,
        _: Option<(TimeWarp, usize)>,
    ) -> Arc<dyn oclab_oc::DynModel> {
        Arc::new(model)
    }
}

/// A text option, or `default` when the options do not carry it (e.g. built from no options).
pub fn option<'a>(options: &'a Settings, name: &str, default: &'a str) -> &'a str {
    match options.0.get(name) {
        Some(SettingValue::Text(v)) => v,
        _ => default,
    }
}

/// A feature set of [`Family`] by name, made by `make`.
pub fn family<F>(make: impl FnOnce(Family) -> F) -> impl FnOnce(&str) -> Result<F, String> {
    move |name| {
        Family::parse(name).map(make).ok_or_else(|| {
            format!(
                "unknown feature set `{name}` (allowed: {})",
                Family::NAMES.join(", ")
            )
        })
    }
}

/// A constant control guess from the model's own θ.
pub type Guess = fn(&[f64]) -> Vec<f64>;

/// What an environment is made of, for its model's own θ; `O` is its observation maps' type.
pub struct Parts<O> {
    /// θ's parameters, documented.
    pub params: Vec<ParamSpec>,
    /// The reference initial state.
    pub x0: Vec<f64>,
    /// The reference horizon (steps).
    pub horizon: usize,
    /// The step \[s\].
    pub dt: f64,
    /// The bodies, for recordings and collision checks.
    pub geometry: Arc<dyn Geometry>,
    /// The model rebuilt in rapier.
    pub system: Arc<dyn RapierModel>,
    /// Indices of the physical parameters (kept by the feature model).
    pub physical: Vec<usize>,
    /// The observation maps, by name.
    pub observations: Vec<(&'static str, O)>,
    /// A constant control guess for cold solves from the model's own θ (e.g. hover thrust).
    pub initial_guess: Option<Guess>,
}

/// Builds the environment: `model`, or its dynamics replaced by a [`NeuralDynamicsModel`]
/// (`dynamics = "neural"`, network parameters after the model's), with the cost family the
/// options ask for (`with_cost`).
pub fn assemble<M, F, O>(
    model: M,
    mut parts: Parts<O>,
    options: &Settings,
    features: impl FnOnce(&str) -> Result<F, String>,
) -> Result<BuiltEnv, String>
where
    M: Model + 'static,
    F: FeatureSet + 'static,
    O: Observation + 'static,
{
    match option(options, "dynamics", "physical") {
        "neural" => {
            let model = NeuralDynamicsModel::new(model);
            let first = parts.params.len();
            parts.params.extend(
                model
                    .network_specs()
                    .iter()
                    .map(|(name, help)| ParamSpec::new(name, 0.0, help)),
            );
            // The cost families keep the network: the dynamics read it.
            parts.physical.extend(first..parts.params.len());
            with_cost::<_, _, _, Unwarpable>(model, parts, options, features)
        }
        _ => with_cost::<_, _, _, Warpable>(model, parts, options, features),
    }
}

/// `model` with its own cost, or wrapped in a [`FeatureModel`] or a [`NeuralCostModel`] as the
/// options ask; geometry, physics and observations read θ accordingly.
fn with_cost<M, F, O, R: Retime>(
    model: M,
    parts: Parts<O>,
    options: &Settings,
    features: impl FnOnce(&str) -> Result<F, String>,
) -> Result<BuiltEnv, String>
where
    M: Model + 'static,
    F: FeatureSet + 'static,
    O: Observation + 'static,
{
    let physics: Arc<dyn PhysicsChecks> = Arc::new(RapierChecks::new(
        parts.system.clone(),
        parts.geometry.clone(),
    ));
    let defaults: Vec<f64> = parts.params.iter().map(|p| p.default).collect();
    let warp = time_warp(options)?;
    let mut env = match option(options, "cost", "weights") {
        "features" => {
            let fm = FeatureModel::new(
                model,
                &defaults,
                &parts.physical,
                features(option(options, "features", Family::NAMES[0]))?,
            );
            let set = fm.features();
            let mut weights: Vec<ParamSpec> = set
                .stage_specs()
                .iter()
                .map(|f| {
                    ParamSpec::new(
                        &format!("w_{}", f.name),
                        f.default,
                        &format!("weight of the stage feature {}", f.formula),
                    )
                })
                .collect();
            weights.extend(set.terminal_specs().iter().map(|f| {
                ParamSpec::new(
                    &format!("wf_{}", f.name),
                    f.default,
                    &format!("weight of the final feature {}", f.formula),
                )
            }));
            let map = fm.param_map().clone();
            remapped(R::system(fm, warp), weights, map, parts, physics)
        }
        "neural" => {
            let nm = NeuralCostModel::new(model, &defaults, &parts.physical);
            let network = nm
                .network_specs()
                .iter()
                .map(|(name, default, help)| ParamSpec::new(name, *default, help))
                .collect();
            let map = nm.param_map().clone();
            remapped(R::system(nm, warp), network, map, parts, physics)
        }
        _ => {
            let mut env = BuiltEnv::new(
                R::system(model, warp),
                parts.params,
                parts.x0,
                parts.horizon,
                parts.dt,
            )
            .with_geometry(parts.geometry)
            .with_physics(physics);
            for (name, obs) in parts.observations {
                env = env.with_observation(name, Arc::new(obs));
            }
            if let Some(guess) = parts.initial_guess {
                env = env.with_initial_guess(guess);
            }
            env
        }
    };
    if let Some((warp, _)) = warp {
        env.params.extend(warp.names().iter().enumerate().map(|(i, name)| {
            let help = if i == 0 {
                "time-warp coefficient of τ (robot seconds per demonstration second, with a linear warp)"
            } else {
                "time-warp coefficient of a higher power of τ"
            };
            ParamSpec::new(name, if i == 0 { 1.0 } else { 0.0 }, help)
        }));
        env.time_warp = Some(warp);
    }
    Ok(env)
}

/// An environment whose model wraps the plugin's with another cost family: θ = (the physical
/// parameters, `cost_params`); geometry, physics checks, observations and the initial guess
/// read the physical ones through `map`.
fn remapped<O: Observation + 'static>(
    model: Arc<dyn oclab_oc::DynModel>,
    cost_params: Vec<ParamSpec>,
    map: ParamMap,
    parts: Parts<O>,
    physics: Arc<dyn PhysicsChecks>,
) -> BuiltEnv {
    let mut params: Vec<ParamSpec> = parts
        .physical
        .iter()
        .map(|&i| parts.params[i].clone())
        .collect();
    params.extend(cost_params);
    let mut env = BuiltEnv::new(model, params, parts.x0, parts.horizon, parts.dt)
        .with_geometry(Arc::new(Remapped {
            inner: parts.geometry,
            map: map.clone(),
        }))
        .with_physics(Arc::new(Remapped {
            inner: physics,
            map: map.clone(),
        }));
    for (name, obs) in parts.observations {
        env = env.with_observation(
            name,
            Arc::new(Remapped {
                inner: obs,
                map: map.clone(),
            }),
        );
    }
    if let Some(guess) = parts.initial_guess {
        env = env.with_initial_guess(move |theta: &[f64]| guess(&map.base(theta)));
    }
    env
}

/// Named state components of `model` as an observation (names fixed by this file).
pub fn components(model: &impl Model, names: &[&str]) -> StateComponents {
    StateComponents::new(model.info(), names)
        .unwrap_or_else(|| panic!("plugin bug: {names:?} are not all states"))
}

/// Parameter specs from parallel lists; those named in `sizes` are physical sizes (masses,
/// lengths, inertias) that must stay positive.
pub fn specs(names: &[&str], defaults: &[f64], help: &[&str], sizes: &[&str]) -> Vec<ParamSpec> {
    names
        .iter()
        .zip(defaults)
        .zip(help)
        .map(|((n, d), h)| sized(ParamSpec::new(n, *d, h), sizes.contains(n)))
        .collect()
}

/// `spec`, marked positive when it is a physical size.
pub fn sized(spec: ParamSpec, size: bool) -> ParamSpec {
    if size {
        spec.positive()
    } else {
        spec
    }
}

/// The physical sizes of the rigid bodies (quadrotor, rocket).
pub const RIGID_SIZES: [&str; 5] = ["Jx", "Jy", "Jz", "mass", "l"];

/// The position and pose observations of a rigid body with state `[r, v, q, ω]`.
pub fn rigid_observations(model: &impl Model) -> Vec<(&'static str, StateComponents)> {
    vec![
        ("position", components(model, &["rx", "ry", "rz"])),
        (
            "pose",
            components(model, &["rx", "ry", "rz", "q0", "q1", "q2", "q3"]),
        ),
    ]
}

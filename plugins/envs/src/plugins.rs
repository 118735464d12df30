//! The environment plugins: each wraps a model with its reference set-up and parameter docs,
//! its geometry, its rapier physics checks and its observation maps, and offers the
//! weighted-feature (`cost = "features"`) and neural (`cost = "neural"`) cost families next to
//! its own weighted-distance cost.

use crate::features::{
    ArmFamily, ArmFeatures, CartPoleFeatures, Family, FeatureModel, FeatureSet, ParamMap,
    PendulumFeatures, QuadrotorFeatures, Remapped, RocketFeatures,
};
use crate::geometry::{
    ArmGeometry, CartPoleGeometry, PendulumGeometry, QuadrotorGeometry, RocketGeometry,
    SquatGeometry,
};
use crate::neural_cost::NeuralCostModel;
use crate::neural_dynamics::NeuralDynamicsModel;
use crate::observations::{EndEffector, EnvObservation, StateComponents};
use crate::physics::{RapierChecks, System};
use crate::quadrotor::quaternion_from_axis_angle;
use crate::{CartPole, Pendulum, Quadrotor, Rocket, UrdfArm};
use oclab_core::scene::{Geometry, PhysicsChecks};
use oclab_core::{BuiltEnv, Environment, ParamSpec, Registry, SettingSpec, SettingValue, Settings};
use oclab_oc::{Model, TimeWarp, Warped};
use std::f64::consts::FRAC_PI_2;
use std::path::Path;
use std::sync::Arc;

/// Registers every environment of this crate.
pub fn register(registry: &mut Registry) {
    registry.add_env(PendulumEnv);
    registry.add_env(CartPoleEnv);
    registry.add_env(ArmEnv);
    registry.add_env(QuadrotorEnv);
    registry.add_env(RocketEnv);
    registry.add_env(LqrEnv);
    registry.add_env(SquatEnv);
}

/// The options every environment has: which dynamics and which cost family (the feature sets
/// of [`Family`]).
fn cost_options() -> Vec<SettingSpec> {
    cost_options_with(
        Family::NAMES,
        "with cost = \"features\": `distance` (the weighted distances as features) or `poly` (q², q per coordinate and ‖u‖², thesis ch. 4–5)",
    )
}

/// [`cost_options`] with the feature sets `feature_sets`, described by `help`.
fn cost_options_with(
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

/// `model` as the environment's system, re-timed by `warp` if there is one.
fn system<W: Model + 'static>(
    model: W,
    warp: Option<(TimeWarp, usize)>,
) -> Arc<dyn oclab_oc::DynModel> {
    match warp {
        Some((warp, substeps)) => Arc::new(Warped::new(model, warp, substeps)),
        None => Arc::new(model),
    }
}

/// A text option, or `default` when the options do not carry it (e.g. built from no options).
fn option<'a>(options: &'a Settings, name: &str, default: &'a str) -> &'a str {
    match options.0.get(name) {
        Some(SettingValue::Text(v)) => v,
        _ => default,
    }
}

/// A feature set of [`Family`] by name, made by `make`.
fn family<F>(make: impl FnOnce(Family) -> F) -> impl FnOnce(&str) -> Result<F, String> {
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
type Guess = fn(&[f64]) -> Vec<f64>;

/// What an environment is made of, for its model's own θ.
struct Parts {
    params: Vec<ParamSpec>,
    x0: Vec<f64>,
    horizon: usize,
    dt: f64,
    geometry: Arc<dyn Geometry>,
    system: System,
    /// Indices of the physical parameters (kept by the feature model).
    physical: Vec<usize>,
    observations: Vec<(&'static str, EnvObservation)>,
    /// A constant control guess for cold solves from the model's own θ (e.g. hover thrust).
    initial_guess: Option<Guess>,
}

/// Builds the environment: `model`, or its dynamics replaced by a [`NeuralDynamicsModel`]
/// (`dynamics = "neural"`, network parameters after the model's), with the cost family the
/// options ask for ([`with_cost`]).
fn assemble<M, F>(
    model: M,
    mut parts: Parts,
    options: &Settings,
    features: impl FnOnce(&str) -> Result<F, String>,
) -> Result<BuiltEnv, String>
where
    M: Model + 'static,
    F: FeatureSet + 'static,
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
            with_cost(model, parts, options, features)
        }
        _ => with_cost(model, parts, options, features),
    }
}

/// `model` with its own cost, or wrapped in a [`FeatureModel`] or a [`NeuralCostModel`] as the
/// options ask; geometry, physics and observations read θ accordingly.
fn with_cost<M, F>(
    model: M,
    parts: Parts,
    options: &Settings,
    features: impl FnOnce(&str) -> Result<F, String>,
) -> Result<BuiltEnv, String>
where
    M: Model + 'static,
    F: FeatureSet + 'static,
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
            remapped(system(fm, warp), weights, map, parts, physics)
        }
        "neural" => {
            let nm = NeuralCostModel::new(model, &defaults, &parts.physical);
            let network = nm
                .network_specs()
                .iter()
                .map(|(name, default, help)| ParamSpec::new(name, *default, help))
                .collect();
            let map = nm.param_map().clone();
            remapped(system(nm, warp), network, map, parts, physics)
        }
        _ => {
            let mut env = BuiltEnv::new(
                system(model, warp),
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
fn remapped(
    model: Arc<dyn oclab_oc::DynModel>,
    cost_params: Vec<ParamSpec>,
    map: ParamMap,
    parts: Parts,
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
fn components(model: &impl Model, names: &[&str]) -> EnvObservation {
    let obs = StateComponents::new(model.info(), names)
        .unwrap_or_else(|| panic!("plugin bug: {names:?} are not all states"));
    EnvObservation::State(obs)
}

/// Parameter specs from parallel lists; those named in `sizes` are physical sizes (masses,
/// lengths, inertias) that must stay positive.
fn specs(names: &[&str], defaults: &[f64], help: &[&str], sizes: &[&str]) -> Vec<ParamSpec> {
    names
        .iter()
        .zip(defaults)
        .zip(help)
        .map(|((n, d), h)| sized(ParamSpec::new(n, *d, h), sizes.contains(n)))
        .collect()
}

/// `spec`, marked positive when it is a physical size.
fn sized(spec: ParamSpec, size: bool) -> ParamSpec {
    if size {
        spec.positive()
    } else {
        spec
    }
}

/// `pendulum`: the rod pendulum of the reference code.
struct PendulumEnv;

impl Environment for PendulumEnv {
    fn name(&self) -> &'static str {
        "pendulum"
    }
    fn summary(&self) -> &'static str {
        "inverted pendulum (rod, torque input), swing-up to q = π; states [q, dq]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        cost_options()
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "rod length [m]",
            "rod mass [kg]",
            "viscous damping [N·m·s/rad]",
            "cost weight on (q − π)²",
            "cost weight on dq²",
            "cost weight on u² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let model = Pendulum::new();
        let parts = Parts {
            params: specs(&Pendulum::PARAMS, &Pendulum::DEFAULTS, &help, &["l", "m"]),
            x0: vec![0.0, 0.0],
            horizon: 20,
            dt: 0.1,
            geometry: Arc::new(PendulumGeometry::default()),
            system: System::Pendulum,
            physical: vec![0, 1, 2, 6],
            observations: vec![("angle", components(&model, &["q"]))],
            initial_guess: None,
        };
        assemble(model, parts, options, family(PendulumFeatures))
    }
}

/// `lqr`: the two-state linear system of chapter 2 (E1–E4), in discrete time.
struct LqrEnv;

impl Environment for LqrEnv {
    fn name(&self) -> &'static str {
        "lqr"
    }
    fn summary(&self) -> &'static str {
        "discrete linear system x⁺ = A x + B u with cost q1 x1² + q2 x2² + r u² (thesis ch. 2, E1–E4); states [x1, x2]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        vec![SettingSpec::choice(
            "extra_feature",
            &crate::lqr::ExtraFeature::NAMES,
            "a candidate feature beside [x1², x2², u²] with its own weight (true value 0; thesis E2, Fig. 2.3): `u3` (u³, weight w_u3, irrelevant) or `2u2` (2u², weight w_2u2, dependent on u²)",
        )]
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let extra = crate::lqr::ExtraFeature::parse(option(options, "extra_feature", "none"))
            .ok_or("unknown extra_feature")?;
        let help = [
            "A[1,1]",
            "A[1,2]",
            "A[2,1]",
            "A[2,2]",
            "B[1]",
            "B[2]",
            "cost weight on x1² (ω1)",
            "cost weight on x2² (ω2)",
            "cost weight on u² (ω3)",
        ];
        let mut params = specs(&crate::Lqr::PARAMS, &crate::Lqr::DEFAULTS, &help, &[]);
        if let Some(name) = extra.param() {
            params.push(ParamSpec::new(
                name,
                0.0,
                "weight of the extra candidate feature (irrelevant: true value 0)",
            ));
        }
        // Discrete time: dt only labels the log's time axis (one unit per step).
        Ok(BuiltEnv::new(
            Arc::new(crate::Lqr::with_extra_feature(extra)),
            params,
            crate::Lqr::X0.to_vec(),
            crate::Lqr::HORIZON,
            1.0,
        ))
    }
}

/// `squat`: the planar three-segment human of chapter 2's squat experiments (E13, E14).
struct SquatEnv;

impl Environment for SquatEnv {
    fn name(&self) -> &'static str {
        "squat"
    }
    fn summary(&self) -> &'static str {
        "planar human (ankle, knee, hip; Winter's anthropometrics) with the joint jerk as control and a weighted-feature cost (thesis §2.6, E13–E14); states [q, dq, ddq]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        vec![SettingSpec::choice(
            "features",
            &crate::SquatFeatures::NAMES,
            "the weighted features: `segmentation` = [Σq̈², Σq⃛², Σ(τq̇/m)²] (Table 2.5, E13) or `prediction` = [Σq̈², Σq⃛², shoulder ẍ² + ÿ², Σ(τq̇/m)²] (Table 2.7, E14); τ from the body's inverse dynamics",
        )]
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let features = crate::SquatFeatures::parse(option(options, "features", "segmentation"))
            .ok_or("unknown features")?;
        let squat = crate::Squat::new(features);
        let mut params: Vec<ParamSpec> = features
            .specs()
            .iter()
            .map(|(name, formula, w)| {
                ParamSpec::new(&format!("w_{name}"), *w, &format!("weight of {formula}"))
            })
            .collect();
        params.extend([
            ParamSpec::new(
                "body_mass",
                crate::Squat::NOMINAL_MASS,
                "body mass [kg] (scales every segment's mass)",
            )
            .positive(),
            ParamSpec::new(
                "body_height",
                crate::Squat::NOMINAL_HEIGHT,
                "body height [m] (scales every segment's length)",
            )
            .positive(),
            ParamSpec::new("g", 9.81, "gravity [m/s²]"),
        ]);
        let squat = Arc::new(squat);
        let joints = StateComponents::leading(squat.info(), 3);
        Ok(BuiltEnv::new(
            squat.clone(),
            params,
            crate::Squat::STANDING.to_vec(),
            100,
            0.01,
        )
        .with_geometry(Arc::new(SquatGeometry { squat }))
        .with_observation("joints", Arc::new(EnvObservation::State(joints))))
    }
}

/// `cartpole`: cart on a rail with a pole, force input.
struct CartPoleEnv;

impl Environment for CartPoleEnv {
    fn name(&self) -> &'static str {
        "cartpole"
    }
    fn summary(&self) -> &'static str {
        "cart-pole (force on the cart), swing-up to q = π; states [x, q, dx, dq]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        cost_options()
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "cart mass [kg]",
            "pole mass [kg]",
            "pole length [m]",
            "cost weight on x²",
            "cost weight on (q − π)²",
            "cost weight on dx²",
            "cost weight on dq²",
            "cost weight on u² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let model = CartPole::new();
        let parts = Parts {
            params: specs(
                &CartPole::PARAMS,
                &CartPole::DEFAULTS,
                &help,
                &["mc", "mp", "l"],
            ),
            x0: vec![0.0; 4],
            horizon: 30,
            dt: 0.1,
            geometry: Arc::new(CartPoleGeometry::default()),
            system: System::CartPole,
            physical: vec![0, 1, 2, 8],
            observations: vec![
                ("angle", components(&model, &["q"])),
                ("configuration", components(&model, &["x", "q"])),
            ],
            initial_guess: None,
        };
        assemble(model, parts, options, family(CartPoleFeatures))
    }
}

/// `arm`: a serial revolute chain from a URDF (by default the two-link arm of the thesis).
struct ArmEnv;

impl Environment for ArmEnv {
    fn name(&self) -> &'static str {
        "arm"
    }
    fn summary(&self) -> &'static str {
        "serial revolute arm from a URDF (default: the thesis's two-link arm), joint torques, reach q1 = π/2"
    }
    fn options(&self) -> Vec<SettingSpec> {
        let mut options = vec![
            SettingSpec::text("urdf", "", "URDF of a serial revolute chain (relative to the manifest); empty: plugins/envs/assets/two_link_arm.urdf"),
            SettingSpec::choice("gravity_axis", &["-y", "-z"], "world direction of gravity: -y (arm in a vertical x–y plane, as in the thesis) or -z (ROS convention)"),
            SettingSpec::choice("state_order", &["joints_first", "interleaved"], "state vector order: `joints_first` [q1 … qk, dq1 … dqk] or `interleaved` [q1, dq1, q2, dq2, …] (thesis §2.4's); x0, goals and data follow it"),
            SettingSpec::choice("inertia", &["rod", "appendix_a2"], "the bundled two-link arm's link inertia: `rod` (thin rods, m l²/12 about the centre of mass, the chapter-3 reference code's) or `appendix_a2` (0.5 kg·m², thesis Appendix A.2 as chapter 2 uses it); with `urdf` set, the file's"),
        ];
        options.extend(cost_options_with(
            ArmFamily::NAMES,
            "with cost = \"features\": `distance` (the weighted distances as features), `poly` (q², q per joint and ‖τ‖², thesis ch. 4–5), and chapter 2's for two joints: `torque` = [τ1², τ2², τ1τ2] (eq. 2.66), `torque2` = [τ1², τ2²] (E10's union features), `torque5` … `torque12` (the first 5, 7, 9 or 12 monomials of the candidate pool of eq. 2.68, Table 2.2; true weights 0 beyond the third), `regulation` = [τ1² + τ2², (q1 − π/2)², q2², dq1² + dq2²] (eq. 2.106, E11)",
        ));
        options
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let arm = match (option(options, "urdf", ""), option(options, "inertia", "rod")) {
            ("", "appendix_a2") => UrdfArm::two_link_appendix_a2(),
            ("", _) => UrdfArm::two_link_default(),
            (path, "rod") => UrdfArm::from_file(Path::new(path)).map_err(|e| e.to_string())?,
            (_, inertia) => {
                return Err(format!(
                    "inertia = \"{inertia}\" chooses between the bundled two-link arms: with `urdf` set the inertia is the file's (remove one of the two options)"
                ))
            }
        };
        let arm = match option(options, "gravity_axis", "-y") {
            "-z" => arm.with_gravity_direction(UrdfArm::GRAVITY_ROS),
            _ => arm,
        };
        let k = arm.dof();
        let defaults = arm.defaults().to_vec();
        let names = arm.info().params.clone();
        let help = |name: &str| -> String {
            let (kind, idx) = name.split_at(
                name.find(|c: char| c.is_ascii_digit())
                    .unwrap_or(name.len()),
            );
            match kind {
                "l" => format!("link {idx} length [m] (scales the URDF link)"),
                "m" => format!("link {idx} mass [kg] (scales the URDF inertia)"),
                "wq" => format!("cost weight on (q{idx} − goal)²"),
                "wdq" => format!("cost weight on dq{idx}²"),
                "wu" => "cost weight on ‖τ‖² (fixed in imitation)".into(),
                "g" => "gravity [m/s²] (0: horizontal, as in chapter 3)".into(),
                _ => String::new(),
            }
        };
        // Link lengths l<i> and masses m<i> are physical sizes.
        let size = |n: &str| {
            n.len() > 1
                && matches!(&n[..1], "l" | "m")
                && n[1..].chars().all(|c| c.is_ascii_digit())
        };
        let params = names
            .iter()
            .zip(&defaults)
            .map(|(n, d)| sized(ParamSpec::new(n, *d, &help(n)), size(n)))
            .collect();
        let mut x0 = vec![0.0; 2 * k];
        x0[0] = -FRAC_PI_2;
        let shared = Arc::new(arm.clone());
        let mut physical: Vec<usize> = (0..2 * k).collect();
        physical.push(4 * k + 1);
        let parts = Parts {
            params,
            x0,
            horizon: 35,
            dt: 0.1,
            geometry: Arc::new(ArmGeometry::new(shared.clone())),
            system: System::Arm(shared.clone()),
            physical,
            observations: vec![
                (
                    "joints",
                    EnvObservation::State(StateComponents::leading(arm.info(), k)),
                ),
                (
                    "end_effector",
                    EnvObservation::EndEffector(EndEffector { arm: shared }),
                ),
            ],
            initial_guess: None,
        };
        let env = assemble(arm, parts, options, |name: &str| {
            let family = ArmFamily::parse(name).ok_or_else(|| {
                format!(
                    "unknown feature set `{name}` (allowed: {})",
                    ArmFamily::NAMES.join(", ")
                )
            })?;
            if !family.fits(k) {
                return Err(format!(
                    "the feature set `{name}` is chapter 2's, for the two-link arm: this arm has {k} joints"
                ));
            }
            Ok(ArmFeatures { family, joints: k })
        })?;
        Ok(match option(options, "state_order", "joints_first") {
            "interleaved" => crate::reordered::Order::interleaved(k).apply(env),
            _ => env,
        })
    }
}

/// The physical sizes of the rigid bodies (quadrotor, rocket).
const RIGID_SIZES: [&str; 5] = ["Jx", "Jy", "Jz", "mass", "l"];

/// `quadrotor`: the 6-DoF quadrotor with four rotor thrusts.
struct QuadrotorEnv;

/// The position and pose observations of a rigid body with state `[r, v, q, ω]`.
fn rigid_observations(model: &impl Model) -> Vec<(&'static str, EnvObservation)> {
    vec![
        ("position", components(model, &["rx", "ry", "rz"])),
        (
            "pose",
            components(model, &["rx", "ry", "rz", "q0", "q1", "q2", "q3"]),
        ),
    ]
}

impl Environment for QuadrotorEnv {
    fn name(&self) -> &'static str {
        "quadrotor"
    }
    fn summary(&self) -> &'static str {
        "6-DoF quadrotor (4 rotor thrusts), fly to the origin level; states [r, v, q (scalar first), ω]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        let mut options = cost_options();
        options.extend([
            SettingSpec::list(
                "goal",
                "with cost = \"features\": the landing point r_g = [x, y, z] the features measure ‖r − r_g‖² from (empty: the origin; the thesis's gate course lands at [8, 8, 0])",
            ),
            SettingSpec::float(
                "square_factor",
                1.0,
                "with features = \"poly\": the factor on rx², ry², rz² (the thesis code's ½)",
            ),
        ]);
        options
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "inertia about body x [kg·m²]",
            "inertia about body y [kg·m²]",
            "inertia about body z [kg·m²]",
            "mass [kg]",
            "wing length (rotor to rotor) [m]",
            "yaw torque per unit thrust [m]",
            "cost weight on ‖r‖²",
            "cost weight on ‖v‖²",
            "cost weight on the attitude error tr(I − R_gᵀR)",
            "cost weight on ‖ω‖²",
            "cost weight on ‖T‖² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let mut x0 = vec![0.0; 13];
        x0[..3].copy_from_slice(&[-8.0, -6.0, 9.0]);
        x0[6] = 1.0;
        let model = Quadrotor::new();
        let parts = Parts {
            params: specs(
                &Quadrotor::PARAMS,
                &Quadrotor::DEFAULTS,
                &help,
                &RIGID_SIZES,
            ),
            x0,
            horizon: 35,
            dt: 0.1,
            geometry: Arc::new(QuadrotorGeometry::default()),
            system: System::Quadrotor,
            physical: vec![0, 1, 2, 3, 4, 5, 11],
            observations: rigid_observations(&model),
            // Hover: each rotor carries a quarter of m g.
            initial_guess: Some(|p: &[f64]| vec![p[3] * p[11] / 4.0; 4]),
        };
        let square_factor = match options.0.get("square_factor") {
            Some(SettingValue::Float(s)) => *s,
            Some(SettingValue::Int(s)) => *s as f64,
            _ => 1.0,
        };
        let goal = match options.0.get("goal") {
            Some(SettingValue::FloatList(g)) if !g.is_empty() => g.as_slice(),
            _ => &[0.0; 3],
        };
        let goal: [f64; 3] = goal.try_into().map_err(|_| {
            format!(
                "option `goal` needs three numbers [x, y, z], got {}",
                goal.len()
            )
        })?;
        assemble(
            model,
            parts,
            options,
            family(move |family| QuadrotorFeatures {
                family,
                goal,
                square_factor,
            }),
        )
    }
}

/// `rocket`: 6-DoF powered landing with a gimbaled thrust vector.
struct RocketEnv;

impl Environment for RocketEnv {
    fn name(&self) -> &'static str {
        "rocket"
    }
    fn summary(&self) -> &'static str {
        "6-DoF rocket powered landing (body-frame thrust vector, +x up); states [r, v, q (scalar first), ω]"
    }
    fn options(&self) -> Vec<SettingSpec> {
        cost_options()
    }
    fn build(&self, options: &Settings) -> Result<BuiltEnv, String> {
        let help = [
            "inertia about body x [kg·m²]",
            "inertia about body y [kg·m²]",
            "inertia about body z [kg·m²]",
            "mass [kg]",
            "rocket length (gimbal at −l/2) [m]",
            "cost weight on ‖r‖²",
            "cost weight on ‖v‖²",
            "cost weight on the tilt of the body axis",
            "cost weight on the side thrust Ty² + Tz²",
            "cost weight on ‖ω‖²",
            "cost weight on ‖T‖² (fixed in imitation)",
            "gravity [m/s²]",
        ];
        let mut x0 = vec![0.0; 13];
        x0[..6].copy_from_slice(&[10.0, -8.0, 5.0, -0.5, 0.0, 0.0]);
        x0[6..10].copy_from_slice(&quaternion_from_axis_angle(1.0, [0.0, 1.0, -1.0]));
        let model = Rocket::new();
        let parts = Parts {
            params: specs(&Rocket::PARAMS, &Rocket::DEFAULTS, &help, &RIGID_SIZES),
            x0,
            horizon: 40,
            dt: 0.1,
            geometry: Arc::new(RocketGeometry::default()),
            system: System::Rocket,
            physical: vec![0, 1, 2, 3, 4, 11],
            observations: rigid_observations(&model),
            // Hover: m g along the body axis (the rocket's DDP finds the direct landing from it).
            initial_guess: Some(|p: &[f64]| vec![p[3] * p[11], 0.0, 0.0]),
        };
        assemble(model, parts, options, family(RocketFeatures))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn envs() -> Vec<Box<dyn Environment>> {
        vec![
            Box::new(PendulumEnv),
            Box::new(CartPoleEnv),
            Box::new(ArmEnv),
            Box::new(QuadrotorEnv),
            Box::new(RocketEnv),
        ]
    }

    fn settings(env: &dyn Environment, cost: &str, features: &str) -> Settings {
        let mut s = Settings::defaults(&env.options());
        s.0.insert("cost".into(), SettingValue::Text(cost.into()));
        s.0.insert("features".into(), SettingValue::Text(features.into()));
        s
    }

    #[test]
    fn every_environment_has_geometry_physics_and_observations_in_every_cost_family() {
        let observed = |name: &str| -> Vec<&'static str> {
            match name {
                "pendulum" => vec!["angle"],
                "cartpole" => vec!["angle", "configuration"],
                "arm" => vec!["end_effector", "joints"],
                _ => vec!["pose", "position"],
            }
        };
        for env in envs() {
            for (cost, features) in [
                ("weights", "distance"),
                ("features", "distance"),
                ("features", "poly"),
                ("neural", "distance"),
            ] {
                let built = env.build(&settings(env.as_ref(), cost, features)).unwrap();
                let info = built.model.info();
                assert_eq!(info.r(), built.params.len());
                let theta: Vec<f64> = built.params.iter().map(|p| p.default).collect();
                let names: Vec<&str> = built.observations.keys().map(String::as_str).collect();
                assert_eq!(names, observed(env.name()), "{}", env.name());
                let geometry = built.geometry.as_ref().expect("geometry");
                let bodies = geometry.bodies(&built.x0, None, &theta);
                assert!(!bodies.is_empty(), "{} {cost}", env.name());
                for obs in built.observations.values() {
                    let jac = obs.jacobian(&built.x0, &theta);
                    assert_eq!(jac.y.len(), obs.names().len());
                    assert_eq!(jac.gp.ncols(), theta.len());
                }
                let physics = built.physics.as_ref().expect("physics");
                let u = vec![vec![0.0; info.m()]; 2];
                let states = physics.simulate(&built.x0, &u, &theta, 0.01).unwrap();
                assert_eq!(states.len(), 3);
                let c = physics.clearance(&states, &theta, &[]).unwrap();
                assert_eq!(c.gates_passed, 0);
                if cost == "features" {
                    assert!(info.params.iter().any(|p| p.starts_with("w_")));
                    assert!(info.params.iter().any(|p| p.starts_with("wf_")));
                }
                if cost == "neural" {
                    let n = info.n();
                    let nn = info.params.iter().filter(|p| p.starts_with("nn_")).count();
                    assert_eq!(nn, n * n + 2 * n + 2, "{}", env.name());
                }
                if cost != "weights" {
                    assert!(!info.params.iter().any(|p| p == "wu" || p == "wthrust"));
                }
            }
        }
    }

    #[test]
    fn feature_geometry_reads_the_physical_parameters_through_the_map() {
        let built = PendulumEnv
            .build(&settings(&PendulumEnv, "features", "poly"))
            .unwrap();
        let mut theta: Vec<f64> = built.params.iter().map(|p| p.default).collect();
        theta[0] = 2.0; // l, still first
        let bodies = built.geometry.unwrap().bodies(&[0.0, 0.0], None, &theta);
        match &bodies[0].shape {
            oclab_core::scene::Shape::Capsule { to, .. } => assert_eq!(*to, [0.0, 0.0, -2.0]),
            other => panic!("{other:?}"),
        }
        match PendulumEnv.build(&settings(&PendulumEnv, "features", "nope")) {
            Err(e) => assert!(e.contains("unknown feature set `nope`"), "{e}"),
            Ok(_) => panic!("an unknown feature set must be refused"),
        }
    }
}

//! Weighted-feature costs `c = ωᵀφ(x, u)`, `h = ω_fᵀφ_f(x)` (the cost family of the IOC and
//! correction methods, spec ch. 4–5), written once as a wrapper around any environment's
//! dynamics.
//!
//! [`FeatureModel`] keeps the wrapped model's dynamics and its physical parameters, drops its
//! cost weights and appends one parameter per feature: `w_<name>` for stage features and
//! `wf_<name>` for final ones, learnable like any other parameter. Each environment offers
//! named [`FeatureSet`]s (selected with the env options `cost = "features"` and
//! `features = "<set>"`):
//!
//! * `distance` — the weighted squared distances to the goal of the environment's own cost
//!   (spec ch. 3 §4.5), feature by feature; with its default weights the model's cost equals
//!   the environment's exactly;
//! * `poly` — a polynomial of the coordinates (`q², q` per coordinate, plus `‖u‖²`), the family
//!   of chapters 4 and 5 (e.g. the pendulum's `[q², q, dq², u²]`), whose learned linear terms
//!   can place the minimum anywhere; its final features are squared distances to the goal.
//!
//! Geometry, physics checks and observation maps are written for the wrapped model's θ;
//! [`Remapped`] lets them read a feature model's θ through its [`ParamMap`].

use crate::quadrotor::dcm_body_from_inertial;
use oclab_core::scene::{Body, Clearance, Geometry, PhysicsChecks, SceneObject};
use oclab_oc::{Model, ModelInfo, Observation, Scalar, Stage};
use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::Arc;

/// One feature: its name (the parameter is `w_<name>` or `wf_<name>`), the default weight and
/// its formula (for `oclab plugins`).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureSpec {
    /// Name, e.g. `q_sq`.
    pub name: String,
    /// Default weight.
    pub default: f64,
    /// The formula, e.g. `q²`.
    pub formula: String,
}

impl FeatureSpec {
    /// A feature from string slices.
    pub fn new(name: &str, default: f64, formula: &str) -> Self {
        Self {
            name: name.into(),
            default,
            formula: formula.into(),
        }
    }
}

/// A set of stage features `φ(x, u)` and final features `φ_f(x)`, generic over the scalar so
/// the engine differentiates them exactly.
pub trait FeatureSet: Send + Sync {
    /// The stage features, in the order of [`FeatureSet::stage`].
    fn stage_specs(&self) -> Vec<FeatureSpec>;
    /// The final features, in the order of [`FeatureSet::terminal`].
    fn terminal_specs(&self) -> Vec<FeatureSpec>;
    /// `φ(x, u)`.
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D>;
    /// `φ_f(x)`.
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D>;
}

/// How a feature model's θ maps back to the wrapped model's θ: the kept (physical) entries
/// come first in θ, the others take their default values (the wrapped model's cost weights,
/// which nothing reads any more).
#[derive(Clone, Debug, PartialEq)]
pub struct ParamMap {
    /// Indices into the wrapped θ of the kept parameters, in order.
    pub kept: Vec<usize>,
    /// The wrapped model's default θ.
    pub base_defaults: Vec<f64>,
}

impl ParamMap {
    /// The map of a wrapper around a model with `base` info and default θ `base_defaults` that
    /// keeps the parameters at indices `kept`.
    ///
    /// # Panics
    /// If an index of `kept` is out of range, or `base_defaults` has the wrong length (both
    /// fixed by the environment's code, not by user input).
    pub fn new(base: &ModelInfo, base_defaults: &[f64], kept: &[usize]) -> Self {
        assert_eq!(base.r(), base_defaults.len(), "defaults of the wrapped θ");
        assert!(
            kept.iter().all(|&i| i < base.r()),
            "kept index out of range"
        );
        Self {
            kept: kept.to_vec(),
            base_defaults: base_defaults.to_vec(),
        }
    }
    /// Names of the kept parameters (the first entries of the wrapper's θ).
    pub fn kept_names(&self, base: &ModelInfo) -> Vec<String> {
        self.kept.iter().map(|&i| base.params[i].clone()).collect()
    }
    /// Default values of the kept parameters.
    pub fn kept_defaults(&self) -> Vec<f64> {
        self.kept.iter().map(|&i| self.base_defaults[i]).collect()
    }
    /// The wrapped model's θ for a feature model's θ `p` (missing entries: defaults).
    pub fn base<D: Scalar>(&self, p: &[D]) -> Vec<D> {
        let mut out: Vec<D> = self.base_defaults.iter().map(|&v| D::from(v)).collect();
        for (&i, &v) in self.kept.iter().zip(p) {
            out[i] = v;
        }
        out
    }
}

/// A model whose cost is `c = Σ w_i φ_i(x, u)`, `h = Σ wf_j φ_f,j(x)` and whose dynamics are
/// those of `base`. θ = (kept base parameters, `w_*`, `wf_*`).
pub struct FeatureModel<M, F> {
    base: M,
    features: F,
    info: ModelInfo,
    map: ParamMap,
    n_stage: usize,
}

impl<M: Model, F: FeatureSet> FeatureModel<M, F> {
    /// Wraps `base` (default θ `base_defaults`), keeping the parameters at indices `kept` (the
    /// physical ones: every index the dynamics read must be kept).
    ///
    /// # Panics
    /// If an index of `kept` is out of range, or `base_defaults` has the wrong length (both
    /// fixed by the environment's code, not by user input).
    pub fn new(base: M, base_defaults: &[f64], kept: &[usize], features: F) -> Self {
        let binfo = base.info().clone();
        let map = ParamMap::new(&binfo, base_defaults, kept);
        let stage = features.stage_specs();
        let terminal = features.terminal_specs();
        let mut params = map.kept_names(&binfo);
        params.extend(stage.iter().map(|f| format!("w_{}", f.name)));
        params.extend(terminal.iter().map(|f| format!("wf_{}", f.name)));
        Self {
            info: binfo.with_params(params),
            map,
            n_stage: stage.len(),
            base,
            features,
        }
    }
    /// The map back to the wrapped model's θ.
    pub fn param_map(&self) -> &ParamMap {
        &self.map
    }
    /// The feature set.
    pub fn features(&self) -> &F {
        &self.features
    }
    /// Default θ: the kept entries of `base_defaults`, then the features' default weights.
    pub fn defaults(&self) -> Vec<f64> {
        let mut out = self.map.kept_defaults();
        out.extend(self.features.stage_specs().iter().map(|f| f.default));
        out.extend(self.features.terminal_specs().iter().map(|f| f.default));
        out
    }
    fn weights<'a, D>(&self, p: &'a [D]) -> (&'a [D], &'a [D]) {
        let k = self.map.kept.len();
        p[k..].split_at(self.n_stage)
    }
}

fn dot<D: Scalar>(w: &[D], phi: &[D]) -> D {
    w.iter()
        .zip(phi)
        .fold(D::from(0.0), |s, (&a, &b)| s + a * b)
}

impl<M: Model, F: FeatureSet> Model for FeatureModel<M, F> {
    type Directions = M::Directions;
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        self.base.dynamics(s, x, u, &self.map.base(p), dxdt)
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        dot(self.weights(p).0, &self.features.stage(x, u))
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        dot(self.weights(p).1, &self.features.terminal(x))
    }
    fn discrete_step<D: Scalar>(
        &self,
        s: Stage,
        x: &[D],
        u: &[D],
        p: &[D],
        next: &mut [D],
    ) -> bool {
        self.base.discrete_step(s, x, u, &self.map.base(p), next)
    }
}

/// Geometry, physics checks or an observation map written for a wrapped model's θ, read
/// through a feature model's [`ParamMap`].
#[derive(Clone, Debug)]
pub struct Remapped<T> {
    /// The wrapped-θ implementation.
    pub inner: T,
    /// How to get the wrapped θ.
    pub map: ParamMap,
}

impl<T: Geometry + ?Sized> Geometry for Remapped<Arc<T>> {
    fn bodies(&self, x: &[f64], u: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        self.inner.bodies(x, u, &self.map.base(p))
    }
}

impl<T: PhysicsChecks + ?Sized> PhysicsChecks for Remapped<Arc<T>> {
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        params: &[f64],
        dt: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        self.inner
            .simulate(x0, controls, &self.map.base(params), dt)
    }
    fn clearance(
        &self,
        states: &[Vec<f64>],
        params: &[f64],
        scene: &[SceneObject],
    ) -> Result<Clearance, String> {
        self.inner.clearance(states, &self.map.base(params), scene)
    }
}

impl<T: Observation> Observation for Remapped<T> {
    fn names(&self) -> Vec<String> {
        self.inner.names()
    }
    fn observe<D: Scalar>(&self, x: &[D], p: &[D]) -> Vec<D> {
        self.inner.observe(x, &self.map.base(p))
    }
}

/// The two families every environment offers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// Weighted squared distances to the goal (the environment's own cost, feature by feature).
    Distance,
    /// Polynomial `q², q` per coordinate plus `‖u‖²` (chapters 4–5).
    Poly,
}

impl Family {
    /// The names accepted by the `features` option.
    pub const NAMES: &'static [&'static str] = &["distance", "poly"];

    /// Parses a name of [`Family::NAMES`].
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "distance" => Some(Self::Distance),
            "poly" => Some(Self::Poly),
            _ => None,
        }
    }
}

fn sq<D: Scalar>(v: D) -> D {
    v * v
}

fn sum_sq<D: Scalar>(v: &[D]) -> D {
    v.iter().fold(D::from(0.0), |s, &a| s + a * a)
}

/// `[c_sq, c]` for each of `coords` named `names`, then `u_sq = ‖u‖²`.
fn poly<D: Scalar>(coords: &[D], u: &[D]) -> Vec<D> {
    let mut out: Vec<D> = coords.iter().flat_map(|&c| [c * c, c]).collect();
    out.push(sum_sq(u));
    out
}

fn poly_specs(
    names: &[String],
    sq_defaults: &[f64],
    lin_defaults: &[f64],
    wu: f64,
) -> Vec<FeatureSpec> {
    let mut out = Vec::new();
    for ((n, &a), &b) in names.iter().zip(sq_defaults).zip(lin_defaults) {
        out.push(FeatureSpec::new(&format!("{n}_sq"), a, &format!("{n}²")));
        out.push(FeatureSpec::new(n, b, n));
    }
    out.push(FeatureSpec::new("u_sq", wu, "‖u‖²"));
    out
}

/// Pendulum features (state `[q, dq]`, goal `q = π`).
///
/// * `distance`: `[(q − π)², dq², u²]`, defaults the environment's `[10, 1, 0.001]`;
/// * `poly`: `[q², q, dq², u²]` (spec ch. 5 §3.8.1), defaults `θ* = [0.5, 0.5, 0.5, 0.5]`;
///
/// final features `[(q − π)², dq²]` in both, defaults `[10, 1]` (`distance`) and `[10, 10]`
/// (`poly`, the chapter-5 final cost).
#[derive(Clone, Copy, Debug)]
pub struct PendulumFeatures(pub Family);

impl FeatureSet for PendulumFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.0 {
            Family::Distance => vec![
                FeatureSpec::new("q_err_sq", 10.0, "(q − π)²"),
                FeatureSpec::new("dq_sq", 1.0, "dq²"),
                FeatureSpec::new("u_sq", 0.001, "u²"),
            ],
            Family::Poly => vec![
                FeatureSpec::new("q_sq", 0.5, "q²"),
                FeatureSpec::new("q", 0.5, "q"),
                FeatureSpec::new("dq_sq", 0.5, "dq²"),
                FeatureSpec::new("u_sq", 0.5, "u²"),
            ],
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        let w = if self.0 == Family::Poly { 10.0 } else { 1.0 };
        vec![
            FeatureSpec::new("q_err_sq", 10.0, "(q − π)²"),
            FeatureSpec::new("dq_sq", w, "dq²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.0 {
            Family::Distance => vec![sq(x[0] - PI), sq(x[1]), sq(u[0])],
            Family::Poly => vec![sq(x[0]), x[0], sq(x[1]), sq(u[0])],
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![sq(x[0] - PI), sq(x[1])]
    }
}

/// Cart-pole features (state `[x, q, dx, dq]`, goal `x = 0, q = π`).
///
/// * `distance`: `[x², (q − π)², dx², dq², u²]`, defaults the environment's `[1, 6, 1, 1, 0.1]`;
/// * `poly`: `[x², x, q², q, dx², dx, dq², dq, u²]`, defaults the expansion of `distance`
///   (`6(q − π)² = 6q² − 12πq + const`), so both start from the same optimum;
///
/// final features `[x², (q − π)², dx², dq²]`, defaults `[1, 6, 1, 1]`.
#[derive(Clone, Copy, Debug)]
pub struct CartPoleFeatures(pub Family);

impl FeatureSet for CartPoleFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.0 {
            Family::Distance => vec![
                FeatureSpec::new("x_sq", 1.0, "x²"),
                FeatureSpec::new("q_err_sq", 6.0, "(q − π)²"),
                FeatureSpec::new("dx_sq", 1.0, "dx²"),
                FeatureSpec::new("dq_sq", 1.0, "dq²"),
                FeatureSpec::new("u_sq", 0.1, "u²"),
            ],
            Family::Poly => poly_specs(
                &["x", "q", "dx", "dq"].map(String::from),
                &[1.0, 6.0, 1.0, 1.0],
                &[0.0, -12.0 * PI, 0.0, 0.0],
                0.1,
            ),
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        vec![
            FeatureSpec::new("x_sq", 1.0, "x²"),
            FeatureSpec::new("q_err_sq", 6.0, "(q − π)²"),
            FeatureSpec::new("dx_sq", 1.0, "dx²"),
            FeatureSpec::new("dq_sq", 1.0, "dq²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.0 {
            Family::Distance => vec![sq(x[0]), sq(x[1] - PI), sq(x[2]), sq(x[3]), sq(u[0])],
            Family::Poly => poly(&x[..4], u),
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![sq(x[0]), sq(x[1] - PI), sq(x[2]), sq(x[3])]
    }
}

/// The feature sets of the arm: the two every environment has, and chapter 2's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArmFamily {
    /// `distance` or `poly`.
    Common(Family),
    /// `torque<r>` (r = 2, 3, 5, 7, 9, 12; `torque` is `torque3`): the first r monomials of the
    /// candidate pool of thesis eq. 2.68, `[τ1², τ2², τ1τ2, τ1³, τ2³, τ1τ2², τ1²τ2, τ1⁴, τ2⁴,
    /// τ1³τ2, τ1τ2³, τ1²τ2²]` (Tables 2.1–2.2).
    Torque(usize),
    /// `regulation`: `[τ1² + τ2², (q1 − π/2)², q2², dq1² + dq2²]` (thesis eq. 2.106, E11–E12).
    Regulation,
}

/// `v^k` by products (exact derivatives at v = 0, where `powi` of a dual divides by v).
fn power<D: Scalar>(v: D, k: u32) -> D {
    (0..k).fold(D::from(1.0), |acc, _| acc * v)
}

/// `(name, formula, exponents of τ1 and τ2)` of the pool of eq. 2.68, in its order.
const TORQUE_POOL: [(&str, &str, u32, u32); 12] = [
    ("tau1_sq", "τ1²", 2, 0),
    ("tau2_sq", "τ2²", 0, 2),
    ("tau1_tau2", "τ1τ2", 1, 1),
    ("tau1_cu", "τ1³", 3, 0),
    ("tau2_cu", "τ2³", 0, 3),
    ("tau1_tau2_sq", "τ1τ2²", 1, 2),
    ("tau1_sq_tau2", "τ1²τ2", 2, 1),
    ("tau1_4", "τ1⁴", 4, 0),
    ("tau2_4", "τ2⁴", 0, 4),
    ("tau1_cu_tau2", "τ1³τ2", 3, 1),
    ("tau1_tau2_cu", "τ1τ2³", 1, 3),
    ("tau1_sq_tau2_sq", "τ1²τ2²", 2, 2),
];

impl ArmFamily {
    /// The names accepted by the arm's `features` option.
    pub const NAMES: &'static [&'static str] = &[
        "distance",
        "poly",
        "torque",
        "torque2",
        "torque5",
        "torque7",
        "torque9",
        "torque12",
        "regulation",
    ];

    /// Parses a name of [`ArmFamily::NAMES`].
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "torque" => Some(Self::Torque(3)),
            "regulation" => Some(Self::Regulation),
            _ => match name.strip_prefix("torque") {
                Some(r @ ("2" | "5" | "7" | "9" | "12")) => r.parse().ok().map(Self::Torque),
                _ => Family::parse(name).map(Self::Common),
            },
        }
    }

    /// Whether the set is defined for an arm with `joints` joints (chapter 2's for two).
    pub fn fits(self, joints: usize) -> bool {
        matches!(self, Self::Common(_)) || joints == 2
    }
}

/// Features of a k-joint arm (state `[q1..qk, dq1..dqk]`, goal `q = [π/2, 0, …]`, `dq = 0`).
///
/// * `distance`: `[(q_i − goal_i)²…, dq_i²…, ‖u‖²]`, defaults the environment's
///   `[1…, 0.5…, 0.01]`;
/// * `poly`: `[q1², q1, …, qk², qk, ‖u‖²]` (spec ch. 4 eq. 4.48, ch. 5 §3.8.4), defaults the
///   chapter-5 initial guess `[0.5, 0, …, 0.25]`;
///
/// final features `[(q_i − goal_i)²…, dq_i²…]`, defaults `[1…, 0.5…]` (`distance`) and 100
/// each (`poly`, the chapter-5 final cost). Chapter 2's sets (two joints, [`ArmFamily`]) have
/// no final features (its problems have fixed ends or none); `torque<r>` defaults to the
/// thesis's ω = [0.6, 0.3, 0.1] on the first three and 0 on the rest, `regulation` to
/// ω = [1, 5, 4, 1].
#[derive(Clone, Copy, Debug)]
pub struct ArmFeatures {
    /// Family.
    pub family: ArmFamily,
    /// Number of joints k.
    pub joints: usize,
}

impl ArmFeatures {
    fn goal(i: usize) -> f64 {
        if i == 0 {
            FRAC_PI_2
        } else {
            0.0
        }
    }
}

impl FeatureSet for ArmFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        let k = self.joints;
        match self.family {
            ArmFamily::Common(Family::Distance) => {
                let mut out = self.terminal_specs();
                out.push(FeatureSpec::new("u_sq", 0.01, "‖τ‖²"));
                out
            }
            ArmFamily::Common(Family::Poly) => {
                let names: Vec<String> = (1..=k).map(|i| format!("q{i}")).collect();
                poly_specs(&names, &vec![0.5; k], &vec![0.0; k], 0.25)
            }
            ArmFamily::Torque(r) => TORQUE_POOL[..r]
                .iter()
                .enumerate()
                .map(|(i, (name, formula, _, _))| {
                    let default = [0.6, 0.3, 0.1].get(i).copied().unwrap_or(0.0);
                    FeatureSpec::new(name, default, formula)
                })
                .collect(),
            ArmFamily::Regulation => vec![
                FeatureSpec::new("u_sq", 1.0, "τ1² + τ2²"),
                FeatureSpec::new("q1_err_sq", 5.0, "(q1 − π/2)²"),
                FeatureSpec::new("q2_sq", 4.0, "q2²"),
                FeatureSpec::new("dq_sq", 1.0, "dq1² + dq2²"),
            ],
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        let k = self.joints;
        let (wq, wdq) = match self.family {
            ArmFamily::Common(Family::Distance) => (1.0, 0.5),
            ArmFamily::Common(Family::Poly) => (100.0, 100.0),
            ArmFamily::Torque(_) | ArmFamily::Regulation => return Vec::new(),
        };
        let mut out: Vec<FeatureSpec> = (0..k)
            .map(|i| {
                let formula = match i {
                    0 => "(q1 − π/2)²".to_string(),
                    _ => format!("q{}²", i + 1),
                };
                FeatureSpec::new(&format!("q{}_err_sq", i + 1), wq, &formula)
            })
            .collect();
        out.extend(
            (1..=k).map(|i| FeatureSpec::new(&format!("dq{i}_sq"), wdq, &format!("dq{i}²"))),
        );
        out
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        let k = self.joints;
        match self.family {
            ArmFamily::Common(Family::Distance) => {
                let mut out = self.terminal(x);
                out.push(sum_sq(u));
                out
            }
            ArmFamily::Common(Family::Poly) => poly(&x[..k], u),
            ArmFamily::Torque(r) => TORQUE_POOL[..r]
                .iter()
                .map(|&(_, _, a, b)| power(u[0], a) * power(u[1], b))
                .collect(),
            ArmFamily::Regulation => vec![
                sum_sq(u),
                sq(x[0] - FRAC_PI_2),
                sq(x[1]),
                sq(x[2]) + sq(x[3]),
            ],
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        if !matches!(self.family, ArmFamily::Common(_)) {
            return Vec::new();
        }
        let k = self.joints;
        let mut out: Vec<D> = (0..k).map(|i| sq(x[i] - Self::goal(i))).collect();
        out.extend((0..k).map(|i| sq(x[k + i])));
        out
    }
}

/// `tr(I − C_{B/I}(q))`: the quadrotor's attitude error to the identity goal.
fn attitude_error<D: Scalar>(q: &[D]) -> D {
    let c = dcm_body_from_inertial(q);
    D::from(3.0) - c[0][0] - c[1][1] - c[2][2]
}

/// The rocket's tilt `(e_yᵀC_{I/B}e_x)² + (e_zᵀC_{I/B}e_x)²`.
fn tilt<D: Scalar>(q: &[D]) -> D {
    let c = dcm_body_from_inertial(q);
    c[0][1] * c[0][1] + c[0][2] * c[0][2]
}

fn position_poly_specs() -> Vec<FeatureSpec> {
    poly_specs(
        &["rx", "ry", "rz"].map(String::from),
        &[1.0; 3],
        &[0.0; 3],
        0.1,
    )
}

/// Quadrotor features (state `[r, v, q, ω]`, goal `r_g` at rest, level; `r_g` the origin
/// unless [`QuadrotorFeatures::goal`] moves it).
///
/// * `distance`: `[‖r − r_g‖², ‖v‖², tr(I − C(q)), ‖ω‖², ‖T‖²]`, defaults the environment's
///   `[1, 1, 5, 1, 0.1]`;
/// * `poly`: `[s·rx², rx, s·ry², ry, s·rz², rz, ‖T‖²]` in world coordinates (spec ch. 5 eq. 5.59;
///   `s` = [`QuadrotorFeatures::square_factor`], the thesis code's ½), defaults
///   `[1, 0, 1, 0, 1, 0, 0.1]`;
///
/// final features `[‖r − r_g‖², ‖v‖², tr(I − C(q)), ‖ω‖²]`, defaults `[1, 1, 5, 1]`
/// (`distance`) and `[1, 10, 100, 10]` (`poly`, spec eq. 5.58).
#[derive(Clone, Copy, Debug)]
pub struct QuadrotorFeatures {
    /// The feature family.
    pub family: Family,
    /// The goal position `r_g` [m].
    pub goal: [f64; 3],
    /// The factor `s` on the squares of `poly`.
    pub square_factor: f64,
}

impl QuadrotorFeatures {
    /// `family` with the goal at the origin and `s = 1`.
    pub fn new(family: Family) -> Self {
        Self {
            family,
            goal: [0.0; 3],
            square_factor: 1.0,
        }
    }

    fn goal_distance<D: Scalar>(&self, r: &[D]) -> D {
        r.iter()
            .zip(self.goal)
            .fold(D::from(0.0), |s, (&a, g)| s + sq(a - g))
    }
}

impl FeatureSet for QuadrotorFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.family {
            Family::Distance => {
                let mut out = self.terminal_specs();
                out.push(FeatureSpec::new("u_sq", 0.1, "‖T‖²"));
                out
            }
            Family::Poly => position_poly_specs(),
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        let w = match self.family {
            Family::Distance => [1.0, 1.0, 5.0, 1.0],
            Family::Poly => [1.0, 10.0, 100.0, 10.0],
        };
        vec![
            FeatureSpec::new("r_sq", w[0], "‖r − r_g‖²"),
            FeatureSpec::new("v_sq", w[1], "‖v‖²"),
            FeatureSpec::new("att", w[2], "tr(I − C_{B/I}(q))"),
            FeatureSpec::new("w_sq", w[3], "‖ω‖²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.family {
            Family::Distance => {
                let mut out = self.terminal(x);
                out.push(sum_sq(u));
                out
            }
            Family::Poly => {
                let mut out = poly(&x[..3], u);
                for i in [0, 2, 4] {
                    out[i] *= self.square_factor;
                }
                out
            }
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![
            self.goal_distance(&x[0..3]),
            sum_sq(&x[3..6]),
            attitude_error(&x[6..10]),
            sum_sq(&x[10..13]),
        ]
    }
}

/// Rocket features (state `[r, v, q, ω]`, goal the origin at rest, upright).
///
/// * `distance`: `[‖r‖², ‖v‖², tilt, Ty² + Tz², ‖ω‖², ‖T‖²]`, defaults the environment's
///   `[1, 1, 50, 1, 1, 0.1]`;
/// * `poly`: `[rx², rx, ry², ry, rz², rz, ‖T‖²]`, defaults `[1, 0, 1, 0, 1, 0, 0.1]`;
///
/// final features `[‖r‖², ‖v‖², tilt, ‖ω‖²]`, defaults `[1, 1, 50, 1]`.
#[derive(Clone, Copy, Debug)]
pub struct RocketFeatures(pub Family);

impl FeatureSet for RocketFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        match self.0 {
            Family::Distance => vec![
                FeatureSpec::new("r_sq", 1.0, "‖r‖²"),
                FeatureSpec::new("v_sq", 1.0, "‖v‖²"),
                FeatureSpec::new("tilt", 50.0, "(C_{I/B}e_x)_y² + (C_{I/B}e_x)_z²"),
                FeatureSpec::new("side_sq", 1.0, "Ty² + Tz²"),
                FeatureSpec::new("w_sq", 1.0, "‖ω‖²"),
                FeatureSpec::new("u_sq", 0.1, "‖T‖²"),
            ],
            Family::Poly => position_poly_specs(),
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        vec![
            FeatureSpec::new("r_sq", 1.0, "‖r‖²"),
            FeatureSpec::new("v_sq", 1.0, "‖v‖²"),
            FeatureSpec::new("tilt", 50.0, "(C_{I/B}e_x)_y² + (C_{I/B}e_x)_z²"),
            FeatureSpec::new("w_sq", 1.0, "‖ω‖²"),
        ]
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        match self.0 {
            Family::Distance => vec![
                sum_sq(&x[0..3]),
                sum_sq(&x[3..6]),
                tilt(&x[6..10]),
                sum_sq(&u[1..3]),
                sum_sq(&x[10..13]),
                sum_sq(u),
            ],
            Family::Poly => poly(&x[..3], u),
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        vec![
            sum_sq(&x[0..3]),
            sum_sq(&x[3..6]),
            tilt(&x[6..10]),
            sum_sq(&x[10..13]),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadrotor::quaternion_from_axis_angle;
    use crate::{CartPole, Pendulum, Quadrotor, Rocket, UrdfArm};
    use oclab_oc::finite_diff;
    use oclab_oc::{solve, DdpOptions, Discretization, DynModel, Problem};

    /// Worst relative difference of the stage and final costs of `a` (θ `pa`) and `b` (θ `pb`)
    /// and of their dynamics, over a few states and controls.
    fn cost_gap(
        a: &dyn DynModel,
        pa: &[f64],
        b: &dyn DynModel,
        pb: &[f64],
        xs: &[Vec<f64>],
        u: &[f64],
    ) -> f64 {
        let rel = |x: f64, y: f64| (x - y).abs() / y.abs().max(1.0);
        let mut worst = 0.0_f64;
        for x in xs {
            worst = worst
                .max(rel(
                    a.stage_cost(Stage::default(), x, u, pa),
                    b.stage_cost(Stage::default(), x, u, pb),
                ))
                .max(rel(a.final_cost(x, pa), b.final_cost(x, pb)));
            let (fa, fb) = (
                a.dynamics(Stage::default(), x, u, pa),
                b.dynamics(Stage::default(), x, u, pb),
            );
            assert_eq!(fa, fb, "the wrapper must not change the dynamics");
        }
        worst
    }

    fn rigid(r: [f64; 3], angle: f64) -> Vec<f64> {
        let mut x = r.to_vec();
        x.extend([0.3, -0.2, 0.5]);
        x.extend(quaternion_from_axis_angle(angle, [1.0, -1.0, 0.5]));
        x.extend([0.2, 0.1, -0.4]);
        x
    }

    #[test]
    fn quadrotor_features_measure_from_their_goal_and_scale_their_squares() {
        // The thesis code's gate course: ½ rx² … and a landing point at (8, 8, 0).
        let f = QuadrotorFeatures {
            family: Family::Poly,
            goal: [8.0, 8.0, 0.0],
            square_factor: 0.5,
        };
        let x = rigid([1.0, 2.0, 3.0], 0.4);
        let u = [1.0, 2.0, 0.0, 2.0];
        assert_eq!(f.stage(&x, &u), vec![0.5, 1.0, 2.0, 2.0, 4.5, 3.0, 9.0]);
        let h = f.terminal(&x);
        assert_eq!(h[0], 49.0 + 36.0 + 9.0);
        assert_eq!(
            h[1..],
            QuadrotorFeatures::new(Family::Poly).terminal(&x)[1..]
        );
    }

    #[test]
    fn distance_features_with_default_weights_are_the_environments_costs() {
        let pend = FeatureModel::new(
            Pendulum::new(),
            &Pendulum::DEFAULTS,
            &[0, 1, 2, 6],
            PendulumFeatures(Family::Distance),
        );
        let xs = [vec![0.3, -1.2], vec![2.9, 0.4]];
        let gap = cost_gap(
            &pend,
            &pend.defaults(),
            &Pendulum::new(),
            &Pendulum::DEFAULTS,
            &xs,
            &[0.7],
        );
        assert!(gap < 1e-14, "pendulum {gap:e}");
        let cart = FeatureModel::new(
            CartPole::new(),
            &CartPole::DEFAULTS,
            &[0, 1, 2, 8],
            CartPoleFeatures(Family::Distance),
        );
        let xs = [vec![0.3, -1.2, 0.4, 2.0], vec![-1.0, 2.9, 0.4, -0.3]];
        let gap = cost_gap(
            &cart,
            &cart.defaults(),
            &CartPole::new(),
            &CartPole::DEFAULTS,
            &xs,
            &[1.5],
        );
        assert!(gap < 1e-14, "cart-pole {gap:e}");
        let arm = UrdfArm::three_link_default();
        let mut kept: Vec<usize> = (0..6).collect();
        kept.push(13);
        let fa = FeatureModel::new(
            arm.clone(),
            arm.defaults(),
            &kept,
            ArmFeatures {
                family: ArmFamily::Common(Family::Distance),
                joints: 3,
            },
        );
        let xs = [vec![0.3, -1.2, 0.4, 2.0, 0.1, -0.5]];
        let gap = cost_gap(
            &fa,
            &fa.defaults(),
            &arm,
            arm.defaults(),
            &xs,
            &[1.5, -0.5, 0.2],
        );
        assert!(gap < 1e-14, "arm {gap:e}");
        let quad = FeatureModel::new(
            Quadrotor::new(),
            &Quadrotor::DEFAULTS,
            &[0, 1, 2, 3, 4, 5, 11],
            QuadrotorFeatures::new(Family::Distance),
        );
        let xs = [rigid([1.0, -2.0, 3.0], 0.7), rigid([-8.0, -6.0, 9.0], 2.5)];
        let u = [2.0, 2.5, 3.0, 1.5];
        let gap = cost_gap(
            &quad,
            &quad.defaults(),
            &Quadrotor::new(),
            &Quadrotor::DEFAULTS,
            &xs,
            &u,
        );
        assert!(gap < 1e-14, "quadrotor {gap:e}");
        let rocket = FeatureModel::new(
            Rocket::new(),
            &Rocket::DEFAULTS,
            &[0, 1, 2, 3, 4, 11],
            RocketFeatures(Family::Distance),
        );
        let gap = cost_gap(
            &rocket,
            &rocket.defaults(),
            &Rocket::new(),
            &Rocket::DEFAULTS,
            &xs,
            &u[..3],
        );
        assert!(gap < 1e-14, "rocket {gap:e}");
        // Names: kept physical parameters, then w_*, then wf_*.
        assert_eq!(
            Model::info(&rocket).params,
            [
                "Jx",
                "Jy",
                "Jz",
                "mass",
                "l",
                "g",
                "w_r_sq",
                "w_v_sq",
                "w_tilt",
                "w_side_sq",
                "w_w_sq",
                "w_u_sq",
                "wf_r_sq",
                "wf_v_sq",
                "wf_tilt",
                "wf_w_sq"
            ]
        );
        // The map back fills the dropped cost weights with their defaults.
        let mut theta = rocket.defaults();
        theta[3] = 2.0;
        let base = rocket.param_map().base(&theta);
        assert_eq!(base.len(), 12);
        assert_eq!((base[3], base[7], base[11]), (2.0, 50.0, 10.0));
    }

    /// Solves `model` at θ `p` (Euler, dt 0.1) from `x0` over `horizon` steps.
    fn optimum(model: &dyn DynModel, p: &[f64], x0: &[f64], horizon: usize) -> oclab_oc::Solution {
        let problem = Problem::new(
            model,
            Discretization::euler(0.1),
            p.to_vec(),
            x0.to_vec(),
            horizon,
        )
        .unwrap();
        let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
        assert!(sol.pmp_residual <= 1e-9);
        sol
    }

    fn control_gap(a: &oclab_oc::Solution, b: &oclab_oc::Solution) -> f64 {
        a.traj
            .u
            .iter()
            .zip(&b.traj.u)
            .map(|(x, y)| (x - y).amax())
            .fold(0.0, f64::max)
    }

    #[test]
    fn poly_features_expanding_the_distance_cost_have_the_same_optimum() {
        // Pendulum: wq (q − π)² = wq q² − 2π wq q + wq π², so poly weights
        // [wq, −2π wq, wdq, wu] give the same optimum, the cost lower by T·wq·π².
        let (wq, wdq, wu) = (10.0, 1.0, 0.001);
        let mut p = Pendulum::DEFAULTS;
        p[2] = 0.05;
        let base = optimum(&Pendulum::new(), &p, &[0.0, 0.0], 20);
        let poly = FeatureModel::new(
            Pendulum::new(),
            &p,
            &[0, 1, 2, 6],
            PendulumFeatures(Family::Poly),
        );
        let theta = [p[0], p[1], p[2], p[6], wq, -2.0 * PI * wq, wdq, wu, wq, wdq];
        let sol = optimum(&poly, &theta, &[0.0, 0.0], 20);
        let offset = 20.0 * wq * PI * PI;
        let (du, dc) = (control_gap(&base, &sol), base.cost - sol.cost - offset);
        eprintln!(
            "pendulum poly vs distance optimum: max |Δu| {du:.1e}, cost gap − T·wq·π² {dc:.1e}"
        );
        assert!(du < 1e-7 && dc.abs() < 1e-8 * offset, "{du:e} {dc:e}");
        // Cart-pole: the poly defaults are that expansion of the environment's weights.
        let cart = FeatureModel::new(
            CartPole::new(),
            &CartPole::DEFAULTS,
            &[0, 1, 2, 8],
            CartPoleFeatures(Family::Poly),
        );
        let x0 = [0.0, 0.5, 0.0, 0.0];
        let base = optimum(&CartPole::new(), &CartPole::DEFAULTS, &x0, 30);
        let sol = optimum(&cart, &cart.defaults(), &x0, 30);
        let offset = 30.0 * 6.0 * PI * PI;
        let (du, dc) = (control_gap(&base, &sol), base.cost - sol.cost - offset);
        eprintln!(
            "cart-pole poly vs distance optimum: max |Δu| {du:.1e}, cost gap − T·wq·π² {dc:.1e}"
        );
        assert!(du < 1e-6 && dc.abs() < 1e-8 * offset, "{du:e} {dc:e}");
    }

    /// A derivative-check case: name, model, x, u, θ.
    type Case = (
        &'static str,
        Box<dyn DynModel>,
        Vec<f64>,
        Vec<f64>,
        Vec<f64>,
    );

    #[test]
    fn feature_model_derivatives_match_finite_differences() {
        let lam = |n: usize| -> Vec<f64> { (0..n).map(|i| 0.5 * ((i + 2) as f64).cos()).collect() };
        let mut cases: Vec<Case> = Vec::new();
        let pend = FeatureModel::new(
            Pendulum::new(),
            &Pendulum::DEFAULTS,
            &[0, 1, 2, 6],
            PendulumFeatures(Family::Poly),
        );
        let theta = pend.defaults();
        cases.push((
            "pendulum poly",
            Box::new(pend),
            vec![0.7, -1.1],
            vec![0.8],
            theta,
        ));
        let arm = UrdfArm::three_link_default();
        let mut kept: Vec<usize> = (0..6).collect();
        kept.push(13);
        let mut base_p = arm.defaults().to_vec();
        base_p[13] = 10.0;
        let fa = FeatureModel::new(
            arm.clone(),
            &base_p,
            &kept,
            ArmFeatures {
                family: ArmFamily::Common(Family::Poly),
                joints: 3,
            },
        );
        let theta = fa.defaults();
        cases.push((
            "arm poly",
            Box::new(fa),
            vec![0.3, -0.7, 1.1, 0.4, -0.2, 0.6],
            vec![0.5, -0.3, 0.2],
            theta,
        ));
        let quad = FeatureModel::new(
            Quadrotor::new(),
            &Quadrotor::DEFAULTS,
            &[0, 1, 2, 3, 4, 5, 11],
            QuadrotorFeatures::new(Family::Poly),
        );
        let theta = quad.defaults();
        cases.push((
            "quadrotor poly",
            Box::new(quad),
            rigid([0.3, -0.2, 1.1], 0.9),
            vec![2.1, 3.0, 2.4, 2.7],
            theta,
        ));
        let rocket = FeatureModel::new(
            Rocket::new(),
            &Rocket::DEFAULTS,
            &[0, 1, 2, 3, 4, 11],
            RocketFeatures(Family::Distance),
        );
        let theta = rocket.defaults();
        cases.push((
            "rocket distance",
            Box::new(rocket),
            rigid([4.0, -2.0, 1.5], 0.8),
            vec![9.5, 0.8, -0.6],
            theta,
        ));
        for (name, model, x, u, p) in &cases {
            for disc in [Discretization::euler(0.1), Discretization::rk4(0.1)] {
                for (block, err) in finite_diff::derivatives(
                    model.as_ref(),
                    &disc,
                    Stage::default(),
                    x,
                    u,
                    p,
                    &lam(x.len()),
                ) {
                    assert!(err <= 1e-6, "{name} {:?} {block}: {err:e}", disc.integrator);
                }
            }
            eprintln!("{name}: every derivative block within 1e-6 of finite differences");
        }
    }
}

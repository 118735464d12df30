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

use oclab_core::scene::{Body, Clearance, Geometry, PhysicsChecks, SceneObject};
use oclab_oc::{Model, ModelInfo, Observation, Scalar, Stage};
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
    const DIRECTIONS: Option<usize> = M::DIRECTIONS;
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

/// `v²`.
pub fn sq<D: Scalar>(v: D) -> D {
    v * v
}

/// `‖v‖²`.
pub fn sum_sq<D: Scalar>(v: &[D]) -> D {
    v.iter().fold(D::from(0.0), |s, &a| s + a * a)
}

/// `[c_sq, c]` for each of `coords` named `names`, then `u_sq = ‖u‖²`.
pub fn poly<D: Scalar>(coords: &[D], u: &[D]) -> Vec<D> {
    let mut out: Vec<D> = coords.iter().flat_map(|&c| [c * c, c]).collect();
    out.push(sum_sq(u));
    out
}

/// The specs of [`poly`]'s features for coordinates `names`: `<c>_sq` and `<c>` with defaults
/// `sq_defaults` and `lin_defaults`, then `u_sq` with `wu`.
pub fn poly_specs(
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

/// [`poly_specs`] of a position `[rx, ry, rz]`: defaults 1 on the squares, 0 on the linear terms,
/// 0.1 on `‖u‖²` (the quadrotor's and the rocket's).
pub fn position_poly_specs() -> Vec<FeatureSpec> {
    poly_specs(
        &["rx", "ry", "rz"].map(String::from),
        &[1.0; 3],
        &[0.0; 3],
        0.1,
    )
}

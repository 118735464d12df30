//! The differentiable system every solver consumes: dynamics and costs written once, generic
//! over a num-dual scalar.

use num_dual::DualNum;

/// A number a model can be evaluated with: `f64` for plain evaluation, num-dual's static-size
/// dual types for exact derivatives. `Copy` keeps model code free of clones.
pub trait Scalar: DualNum<Primitive = f64> + Copy + Send + Sync {}
impl<D: DualNum<Primitive = f64> + Copy + Send + Sync> Scalar for D {}

/// Names and sizes of a model's state, control and parameter vectors.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    /// State variable names, in order (length n).
    pub states: Vec<String>,
    /// Control variable names, in order (length m).
    pub controls: Vec<String>,
    /// Parameter names θ, in order (length r): physical constants and cost weights alike.
    pub params: Vec<String>,
}

impl ModelInfo {
    /// Builds the info from string slices.
    pub fn new(states: &[&str], controls: &[&str], params: &[&str]) -> Self {
        let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect();
        Self {
            states: own(states),
            controls: own(controls),
            params: own(params),
        }
    }
    /// The same states and controls with other parameters (a model wrapping another).
    pub fn with_params(&self, params: Vec<String>) -> Self {
        Self {
            states: self.states.clone(),
            controls: self.controls.clone(),
            params,
        }
    }
    /// State dimension n.
    pub fn n(&self) -> usize {
        self.states.len()
    }
    /// Control dimension m.
    pub fn m(&self) -> usize {
        self.controls.len()
    }
    /// Parameter dimension r.
    pub fn r(&self) -> usize {
        self.params.len()
    }
    /// Index of a parameter by name.
    pub fn param_index(&self, name: &str) -> Option<usize> {
        self.params.iter().position(|p| p == name)
    }
}

/// Where along the horizon a model is evaluated: every dynamics and stage-cost call gets one,
/// so a model may vary from stage to stage (cost weights that switch at a phase boundary,
/// dynamics re-timed by a time warp, a penalty that differs per step). A time-invariant model
/// ignores it; the engine's code for it is the same as without. `Stage::default()` is the
/// start of stage 0.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stage {
    /// The stage index t of the step `x_t → x_{t+1}` (t = 0..T−1).
    pub index: usize,
    /// The continuous time of the evaluation point: `t·dt` at the start of the step (Euler,
    /// the stage cost); RK4's inner evaluations are at `t·dt + dt/2` and `t·dt + dt`.
    pub time: f64,
    /// The length of the step (`dt`; 0 in `Stage::default()`): what a model that integrates
    /// its own steps ([`Model::discrete_step`], e.g. [`crate::Warped`]) integrates over.
    pub dt: f64,
}

impl Stage {
    /// The start of stage `index` for steps of `dt` seconds.
    pub fn start(index: usize, dt: f64) -> Self {
        Self {
            index,
            time: index as f64 * dt,
            dt,
        }
    }
    /// The stage `k` steps of `dt` seconds after this one.
    pub fn after(self, k: usize, dt: f64) -> Self {
        Self {
            index: self.index + k,
            time: self.time + k as f64 * dt,
            dt,
        }
    }
}

/// A continuous-time optimal-control system `ẋ = f(s, x, u, θ)` with stage cost `c(s, x, u, θ)`
/// and final cost `h(x, θ)`, where `s` is the [`Stage`] (ignored by time-invariant models).
///
/// Each function is written once, generic over [`Scalar`]; the engine evaluates it with dual
/// numbers to get exact Jacobians and Hessians. Parameters are passed on every call, so a
/// learning method changes θ without rebuilding the model. Use [`crate::DynModel`] (implemented
/// for every `Model`) where an object-safe interface is needed.
pub trait Model: Send + Sync {
    /// `n + m` when every instance of the model has the same state and control sizes (the
    /// pendulum's 3), `None` when they are known only at run time (a URDF robot, a network).
    /// The engine differentiates a model of at most 6 such directions with num-dual's vector
    /// duals, sized at compile time, and every other with scalar passes; only the code of the
    /// chosen way is compiled for the model. A wrapper that keeps `x` and `u` forwards it.
    const DIRECTIONS: Option<usize> = None;
    /// Variable names and dimensions.
    fn info(&self) -> &ModelInfo;
    /// Continuous-time dynamics at stage `s`: writes `ẋ` into `dxdt` (length n).
    fn dynamics<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]);
    /// Stage cost `c(s, x, u, θ)` (multiplied by nothing: the engine does not scale it by dt).
    fn stage_cost<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D]) -> D;
    /// Final cost `h(x_T, θ)`.
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D;
    /// A model defined in discrete time (a learned map `x⁺ = F(x, u, θ)`, e.g. a network)
    /// writes `x⁺` into `next` and returns `true`: every step then uses it, whatever the
    /// integrator, and [`Model::dynamics`] is not called. Continuous-time models keep this
    /// default, which returns `false`.
    fn discrete_step<D: Scalar>(
        &self,
        _s: Stage,
        _x: &[D],
        _u: &[D],
        _p: &[D],
        _next: &mut [D],
    ) -> bool {
        false
    }
}

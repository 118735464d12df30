//! The two-state linear system of thesis chapter 2's LQR experiments (E1–E4), defined in
//! discrete time: `x_{k+1} = A x_k + B u_k`, cost `Σ_k x_kᵀQx_k + u_kᵀRu_k`.

use oclab_oc::{Model, ModelInfo, Scalar, Stage};

/// `x⁺ = A x + B u` with `A = [[a11, a12], [a21, a22]]`, `B = [b1; b2]`, stage cost
/// `q1 x1² + q2 x2² + r u²` (plus an optional [`ExtraFeature`]), no final cost. Every entry is
/// a parameter, so any of them can be learned or set from a manifest. The thesis's free-end
/// problem `Σ_{k=0}^{T}` over `u_0 … u_T` with `x_{T+1}` free is horizon `T + 1` here (its last
/// control is 0 at the optimum).
pub struct Lqr {
    info: ModelInfo,
    extra: ExtraFeature,
}

/// A candidate feature beside `[x1², x2², u²]`, with its own weight parameter (true value 0):
/// chapter 2's E2 (Fig. 2.3) tests the recovery matrix's rank with an irrelevant feature and
/// with a dependent one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExtraFeature {
    /// None: the features are `[x1², x2², u²]`.
    None,
    /// `u³`, weight `w_u3` (irrelevant: the rank bound r + n − 1 rises by one).
    Cubic,
    /// `2u²`, weight `w_2u2` (dependent on `u²`: two equivalent weightings, Lemma 2.2.4).
    DoubledSquare,
}

impl ExtraFeature {
    /// The option values, in the order of the variants.
    pub const NAMES: [&'static str; 3] = ["none", "u3", "2u2"];

    /// The variant named `name` (one of [`ExtraFeature::NAMES`]).
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "none" => Some(Self::None),
            "u3" => Some(Self::Cubic),
            "2u2" => Some(Self::DoubledSquare),
            _ => None,
        }
    }

    /// The weight parameter's name, if any.
    pub fn param(self) -> Option<&'static str> {
        match self {
            Self::None => None,
            Self::Cubic => Some("w_u3"),
            Self::DoubledSquare => Some("w_2u2"),
        }
    }
}

impl Lqr {
    /// Parameter names, in θ order.
    pub const PARAMS: [&'static str; 9] = ["a11", "a12", "a21", "a22", "b1", "b2", "q1", "q2", "r"];
    /// The thesis's system and weights: `A = [[−1, 1], [0, 1]]`, `B = [1; 3]`,
    /// `ω = [q1, q2, r] = [0.1, 0.3, 0.6]`.
    pub const DEFAULTS: [f64; 9] = [-1.0, 1.0, 0.0, 1.0, 1.0, 3.0, 0.1, 0.3, 0.6];
    /// The thesis's initial state.
    pub const X0: [f64; 2] = [2.0, -2.0];
    /// Its horizon: T = 50, i.e. 51 controls.
    pub const HORIZON: usize = 51;

    /// The model with the features `[x1², x2², u²]`.
    pub fn new() -> Self {
        Self::with_extra_feature(ExtraFeature::None)
    }

    /// The model with one more candidate feature, whose weight is the last parameter.
    pub fn with_extra_feature(extra: ExtraFeature) -> Self {
        let mut params = Self::PARAMS.to_vec();
        params.extend(extra.param());
        Self {
            info: ModelInfo::new(&["x1", "x2"], &["u"], &params),
            extra,
        }
    }
}

impl Default for Lqr {
    fn default() -> Self {
        Self::new()
    }
}

impl Model for Lqr {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    /// Not called: the system is defined in discrete time ([`Model::discrete_step`]).
    fn dynamics<D: Scalar>(&self, _s: Stage, _x: &[D], _u: &[D], _p: &[D], dxdt: &mut [D]) {
        dxdt.fill(D::zero());
    }
    fn discrete_step<D: Scalar>(
        &self,
        _s: Stage,
        x: &[D],
        u: &[D],
        p: &[D],
        next: &mut [D],
    ) -> bool {
        next[0] = p[0] * x[0] + p[1] * x[1] + p[4] * u[0];
        next[1] = p[2] * x[0] + p[3] * x[1] + p[5] * u[0];
        true
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        let base = p[6] * x[0] * x[0] + p[7] * x[1] * x[1] + p[8] * u[0] * u[0];
        match self.extra {
            ExtraFeature::None => base,
            ExtraFeature::Cubic => base + p[9] * u[0] * u[0] * u[0],
            ExtraFeature::DoubledSquare => base + p[9] * D::from(2.0) * u[0] * u[0],
        }
    }
    fn final_cost<D: Scalar>(&self, _x: &[D], _p: &[D]) -> D {
        D::zero()
    }
}

//! A neural control objective (thesis eq. 3.33, Fig. 3.2d), written once as a wrapper around
//! any environment's dynamics: `c = V_θ(x) + w_u‖u‖²`, `h = V_θ(x)`, with `V_θ` an n–n–1
//! multilayer perceptron, tanh on the hidden layer, linear output.
//!
//! The control term stays outside the network, as in the thesis ("to avoid instability of the
//! OC solve"). θ = (kept physical parameters, `nn_w1_<i>_<j>` (hidden unit i from state j),
//! `nn_b1_<i>`, `nn_w2_<i>`, `nn_b2`, `nn_wu`). The network weights default to zero, where
//! every gradient with respect to them vanishes (a saddle): learners start from random weights
//! (`init = "independent"`).

use crate::features::ParamMap;
use oclab_oc::{Model, ModelInfo, Scalar, Stage};

/// The default control weight `w_u` (the thesis's 0.0001).
pub const CONTROL_WEIGHT: f64 = 1e-4;

/// A model whose cost is a tanh network of the state plus `w_u‖u‖²`, with `base`'s dynamics.
pub struct NeuralCostModel<M> {
    base: M,
    info: ModelInfo,
    map: ParamMap,
    /// What each parameter after the kept ones means (for `oclab plugins`).
    meanings: Vec<String>,
}

impl<M: Model> NeuralCostModel<M> {
    /// Wraps `base` (default θ `base_defaults`), keeping the parameters at indices `kept` (every
    /// index the dynamics read must be kept).
    ///
    /// # Panics
    /// If an index of `kept` is out of range or `base_defaults` has the wrong length (both fixed
    /// by the environment's code, not by user input).
    pub fn new(base: M, base_defaults: &[f64], kept: &[usize]) -> Self {
        let binfo = base.info().clone();
        let map = ParamMap::new(&binfo, base_defaults, kept);
        let n = binfo.n();
        let state = |j: usize| binfo.states[j].clone();
        let mut network: Vec<(String, String)> = Vec::new();
        for i in 0..n {
            for j in 0..n {
                network.push((
                    format!("nn_w1_{i}_{j}"),
                    format!("V: weight from {} to hidden unit {i}", state(j)),
                ));
            }
        }
        network
            .extend((0..n).map(|i| (format!("nn_b1_{i}"), format!("V: bias of hidden unit {i}"))));
        network.extend((0..n).map(|i| {
            (
                format!("nn_w2_{i}"),
                format!("V: output weight of hidden unit {i}"),
            )
        }));
        network.push((
            "nn_b2".into(),
            "V: output bias (does not move the optimum)".into(),
        ));
        network.push((
            "nn_wu".into(),
            "control weight w_u of the stage cost V(x) + w_u‖u‖²".into(),
        ));
        let mut params = map.kept_names(&binfo);
        params.extend(network.iter().map(|(name, _)| name.clone()));
        Self {
            info: binfo.with_params(params),
            map,
            meanings: network.into_iter().map(|(_, m)| m).collect(),
            base,
        }
    }

    /// The map back to the wrapped model's θ.
    pub fn param_map(&self) -> &ParamMap {
        &self.map
    }

    /// Default θ: the kept physical values, a zero network and [`CONTROL_WEIGHT`].
    pub fn defaults(&self) -> Vec<f64> {
        let mut out = self.map.kept_defaults();
        out.resize(self.info.r() - 1, 0.0);
        out.push(CONTROL_WEIGHT);
        out
    }

    /// `(name, default, meaning)` of every parameter after the kept physical ones.
    pub fn network_specs(&self) -> Vec<(String, f64, String)> {
        let k = self.map.kept.len();
        let defaults = self.defaults();
        self.info.params[k..]
            .iter()
            .zip(&defaults[k..])
            .zip(&self.meanings)
            .map(|((name, &d), meaning)| (name.clone(), d, meaning.clone()))
            .collect()
    }

    /// `V_θ(x)`.
    fn value<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        let n = x.len();
        let net = &p[self.map.kept.len()..];
        let (w1, rest) = net.split_at(n * n);
        let (b1, rest) = rest.split_at(n);
        let (w2, rest) = rest.split_at(n);
        let mut v = rest[0];
        for i in 0..n {
            let mut a = b1[i];
            for j in 0..n {
                a += w1[i * n + j] * x[j];
            }
            v += w2[i] * a.tanh();
        }
        v
    }
}

impl<M: Model> Model for NeuralCostModel<M> {
    const DIRECTIONS: Option<usize> = M::DIRECTIONS;
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        self.base.dynamics(s, x, u, &self.map.base(p), dxdt)
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        let wu = p[p.len() - 1];
        let uu = u.iter().fold(D::from(0.0), |s, &v| s + v * v);
        self.value(x, p) + wu * uu
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        self.value(x, p)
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

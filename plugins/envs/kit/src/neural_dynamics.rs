//! Neural dynamics (thesis §3.10.3, Fig. 3.3d): the environment's dynamics replaced by a
//! network that maps `(x_t, u_t)` directly to `x_{t+1}` — `(n+m)–2(n+m)–n`, tanh on the hidden
//! layer, linear output, not a residual — written once as a wrapper around any environment.
//!
//! The map is in discrete time, so the model implements [`Model::discrete_step`] and every
//! step uses the network whatever the integrator. θ = (the wrapped model's parameters, which
//! its cost reads, then `nd_w1_<i>_<j>` (hidden unit i from input j, inputs x then u),
//! `nd_b1_<i>`, `nd_w2_<i>_<j>` (state i from hidden unit j), `nd_b2_<i>`). The network
//! defaults to zero (every trajectory collapses to the origin); learners start from random
//! weights.

use oclab_oc::{Model, ModelInfo, Scalar, Stage};

/// A model whose step is a tanh network of `(x, u)`, with `base`'s cost.
pub struct NeuralDynamicsModel<M> {
    base: M,
    info: ModelInfo,
    /// Number of the wrapped model's parameters (the network's come after them).
    base_params: usize,
    hidden: usize,
    /// What each network parameter means (for `oclab plugins`).
    meanings: Vec<String>,
}

impl<M: Model> NeuralDynamicsModel<M> {
    /// Wraps `base` with a network of one hidden layer of `2(n + m)` units.
    pub fn new(base: M) -> Self {
        let binfo = base.info().clone();
        let (n, m) = (binfo.n(), binfo.m());
        let hidden = 2 * (n + m);
        let inputs: Vec<String> = binfo
            .states
            .iter()
            .chain(&binfo.controls)
            .cloned()
            .collect();
        let mut network: Vec<(String, String)> = Vec::new();
        for i in 0..hidden {
            for (j, input) in inputs.iter().enumerate() {
                network.push((
                    format!("nd_w1_{i}_{j}"),
                    format!("dynamics network: weight from {input} to hidden unit {i}"),
                ));
            }
        }
        network.extend((0..hidden).map(|i| {
            (
                format!("nd_b1_{i}"),
                format!("dynamics network: bias of hidden unit {i}"),
            )
        }));
        for (i, state) in binfo.states.iter().enumerate() {
            for j in 0..hidden {
                network.push((
                    format!("nd_w2_{i}_{j}"),
                    format!("dynamics network: weight from hidden unit {j} to next {state}"),
                ));
            }
        }
        network.extend(binfo.states.iter().enumerate().map(|(i, state)| {
            (
                format!("nd_b2_{i}"),
                format!("dynamics network: bias of next {state}"),
            )
        }));
        let mut params = binfo.params.clone();
        params.extend(network.iter().map(|(name, _)| name.clone()));
        Self {
            info: binfo.with_params(params),
            base_params: binfo.r(),
            hidden,
            meanings: network.into_iter().map(|(_, m)| m).collect(),
            base,
        }
    }

    /// `(name, meaning)` of every network parameter (all default to 0).
    pub fn network_specs(&self) -> Vec<(String, String)> {
        self.info.params[self.base_params..]
            .iter()
            .cloned()
            .zip(self.meanings.iter().cloned())
            .collect()
    }
}

impl<M: Model> Model for NeuralDynamicsModel<M> {
    const DIRECTIONS: Option<usize> = M::DIRECTIONS;
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    /// A map in discrete time has no vector field: NaN, so that a caller of the continuous
    /// dynamics (none of the engine's steps) fails loudly instead of using the wrong model.
    fn dynamics<D: Scalar>(&self, _s: Stage, _x: &[D], _u: &[D], _p: &[D], dxdt: &mut [D]) {
        dxdt.fill(D::from(f64::NAN));
    }
    fn stage_cost<D: Scalar>(&self, s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        self.base.stage_cost(s, x, u, &p[..self.base_params])
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        self.base.final_cost(x, &p[..self.base_params])
    }
    fn discrete_step<D: Scalar>(
        &self,
        _s: Stage,
        x: &[D],
        u: &[D],
        p: &[D],
        next: &mut [D],
    ) -> bool {
        let (n, k, h) = (x.len(), x.len() + u.len(), self.hidden);
        let net = &p[self.base_params..];
        let (w1, rest) = net.split_at(h * k);
        let (b1, rest) = rest.split_at(h);
        let (w2, b2) = rest.split_at(n * h);
        let input = |j: usize| if j < n { x[j] } else { u[j - n] };
        let hidden: Vec<D> = (0..h)
            .map(|i| {
                let mut a = b1[i];
                for j in 0..k {
                    a += w1[i * k + j] * input(j);
                }
                a.tanh()
            })
            .collect();
        for (i, out) in next.iter_mut().enumerate() {
            let mut v = b2[i];
            for (j, &z) in hidden.iter().enumerate() {
                v += w2[i * h + j] * z;
            }
            *out = v;
        }
        true
    }
}

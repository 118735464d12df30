//! Observation maps `y = g(x, θ)` of the environments (what sparse demonstrations record,
//! spec ch. 4) that are components of the state; an environment adds its own (the arm's
//! end-effector position). Every map is generic over the scalar, so its Jacobians are exact.

use oclab_oc::{ModelInfo, Observation, Scalar};

/// Some components of the state, by name: the pendulum's `angle` (`q`), the arm's `joints`
/// (`q1..qk`), the quadrotor's and rocket's `position` (`rx, ry, rz`) and `pose` (position and
/// the scalar-first quaternion `q0..q3`, compared raw, as in the thesis's code).
#[derive(Clone, Debug, PartialEq)]
pub struct StateComponents {
    indices: Vec<usize>,
    names: Vec<String>,
}

impl StateComponents {
    /// The components `names` of a state described by `info`; `None` if one is not a state.
    pub fn new(info: &ModelInfo, names: &[&str]) -> Option<Self> {
        let indices = names
            .iter()
            .map(|n| info.states.iter().position(|s| s == n))
            .collect::<Option<Vec<usize>>>()?;
        Some(Self {
            indices,
            names: names.iter().map(|s| s.to_string()).collect(),
        })
    }
    /// The first `k` states (e.g. an arm's joint angles).
    pub fn leading(info: &ModelInfo, k: usize) -> Self {
        let k = k.min(info.n());
        Self {
            indices: (0..k).collect(),
            names: info.states[..k].to_vec(),
        }
    }
}

impl Observation for StateComponents {
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn observe<D: Scalar>(&self, x: &[D], _: &[D]) -> Vec<D> {
        self.indices.iter().map(|&i| x[i]).collect()
    }
}

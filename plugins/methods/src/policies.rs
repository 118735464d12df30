//! Control-law parameterizations for the control/planning mode, written once over the engine's
//! scalar so their Jacobians are exact; each also gives its Jacobians in closed form
//! (backpropagation for the network), cheaper than duals over every parameter and tested
//! against them.

use nalgebra::{DMatrix, DVector};
use oclab_oc::{Policy, PolicyJacobian, Scalar};

/// `π(t, x, θ)` in `f64` with `∂π/∂x = 0` and the `∂π/∂θ` that `up` gives: the Jacobian of a
/// policy linear in θ that ignores the state.
fn open_loop_jacobian<P: Policy>(
    policy: &P,
    t: usize,
    x: &[f64],
    theta: &[f64],
    up: DMatrix<f64>,
) -> PolicyJacobian {
    let mut u = DVector::zeros(policy.control_dim());
    policy.control(t, x, theta, u.as_mut_slice());
    PolicyJacobian {
        u,
        ux: DMatrix::zeros(policy.control_dim(), policy.state_dim()),
        up,
    }
}

/// Open-loop Lagrange polynomial in time (thesis eq. 3.36): `u(t) = Σ_i θ_i b_i(t)` with
/// `N + 1` pivots `t_i = i·T/N`; θ holds the control values at the pivots. With `N = T` it is
/// exactly one free control per step (`b_i(t_j) = δ_ij`).
pub struct Lagrange {
    n: usize,
    m: usize,
    pivots: Vec<f64>,
}

impl Lagrange {
    /// Degree `degree` (≥ 1) over horizon `horizon`, for n states and m controls.
    pub fn new(n: usize, m: usize, degree: usize, horizon: usize) -> Self {
        let degree = degree.max(1);
        let pivots = (0..=degree)
            .map(|i| i as f64 * horizon as f64 / degree as f64)
            .collect();
        Self { n, m, pivots }
    }

    /// The θ whose polynomial passes through `controls` (one per step) at the pivots, each
    /// pivot rounded to the nearest step and the last one (t = T) taken at step T − 1.
    pub fn params_through(&self, controls: &[DVector<f64>]) -> Vec<f64> {
        let last = controls.len().saturating_sub(1);
        self.pivots
            .iter()
            .flat_map(|&t| controls[(t.round() as usize).min(last)].iter().copied())
            .collect()
    }

    /// The basis values `b_i(t)`.
    pub fn basis(&self, t: f64) -> Vec<f64> {
        let p = &self.pivots;
        (0..p.len())
            .map(|i| {
                (0..p.len())
                    .filter(|&j| j != i)
                    .map(|j| (t - p[j]) / (p[i] - p[j]))
                    .product()
            })
            .collect()
    }
}

impl Policy for Lagrange {
    fn state_dim(&self) -> usize {
        self.n
    }
    fn control_dim(&self) -> usize {
        self.m
    }
    fn param_count(&self) -> usize {
        self.m * self.pivots.len()
    }
    fn control<D: Scalar>(&self, t: usize, _x: &[D], theta: &[D], u: &mut [D]) {
        let b = self.basis(t as f64);
        for (k, uk) in u.iter_mut().enumerate() {
            *uk = D::from(0.0);
            for (i, bi) in b.iter().enumerate() {
                *uk += theta[i * self.m + k] * *bi;
            }
        }
    }
    fn closed_form_jacobian(&self, t: usize, x: &[f64], theta: &[f64]) -> Option<PolicyJacobian> {
        let mut up = DMatrix::zeros(self.m, self.param_count());
        for (i, bi) in self.basis(t as f64).into_iter().enumerate() {
            for k in 0..self.m {
                up[(k, i * self.m + k)] = bi;
            }
        }
        Some(open_loop_jacobian(self, t, x, theta, up))
    }
}

/// One free control per step: `u_t = θ[t·m .. (t+1)·m]`.
pub struct PerStep {
    n: usize,
    m: usize,
    horizon: usize,
}

impl PerStep {
    /// For n states, m controls and horizon T.
    pub fn new(n: usize, m: usize, horizon: usize) -> Self {
        Self { n, m, horizon }
    }
}

impl PerStep {
    /// The θ that plays `controls` (one per step).
    pub fn params_through(controls: &[DVector<f64>]) -> Vec<f64> {
        controls.iter().flat_map(|u| u.iter().copied()).collect()
    }
}

impl Policy for PerStep {
    fn state_dim(&self) -> usize {
        self.n
    }
    fn control_dim(&self) -> usize {
        self.m
    }
    fn param_count(&self) -> usize {
        self.m * self.horizon
    }
    fn control<D: Scalar>(&self, t: usize, _x: &[D], theta: &[D], u: &mut [D]) {
        u.copy_from_slice(&theta[t * self.m..(t + 1) * self.m]);
    }
    fn closed_form_jacobian(&self, t: usize, x: &[f64], theta: &[f64]) -> Option<PolicyJacobian> {
        let mut up = DMatrix::zeros(self.m, self.param_count());
        for k in 0..self.m {
            up[(k, t * self.m + k)] = 1.0;
        }
        Some(open_loop_jacobian(self, t, x, theta, up))
    }
}

/// A fully connected network `x ↦ u` with tanh hidden layers and a linear output. θ is every
/// layer's weights (row-major, out × in) followed by its biases.
pub struct Mlp {
    sizes: Vec<usize>,
}

impl Mlp {
    /// Layer sizes `[n, h_1, …, h_k, m]`.
    pub fn new(sizes: Vec<usize>) -> Self {
        assert!(sizes.len() >= 2, "an MLP needs input and output sizes");
        Self { sizes }
    }

    /// Evaluates the network on `input` (generic, so also the neural dynamics can use it).
    pub fn forward<D: Scalar>(&self, input: &[D], theta: &[D]) -> Vec<D> {
        self.activations(input, theta)
            .pop()
            .expect("an output layer")
    }

    /// Every layer's activations on `input`: the input first, the (linear) output last.
    fn activations<D: Scalar>(&self, input: &[D], theta: &[D]) -> Vec<Vec<D>> {
        let layers = self.sizes.len() - 1;
        let mut acts = vec![input.to_vec()];
        for (l, offset) in self.offsets().enumerate() {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            let (w, b) = theta[offset..].split_at(fan_in * fan_out);
            let a = &acts[l];
            let z: Vec<D> = (0..fan_out)
                .map(|o| {
                    let mut s = b[o];
                    for i in 0..fan_in {
                        s += w[o * fan_in + i] * a[i];
                    }
                    if l + 1 < layers {
                        s.tanh()
                    } else {
                        s
                    }
                })
                .collect();
            acts.push(z);
        }
        acts
    }

    /// Where each layer's weights start in θ.
    fn offsets(&self) -> impl Iterator<Item = usize> + '_ {
        self.sizes.windows(2).scan(0, |next, w| {
            let start = *next;
            *next += w[0] * w[1] + w[1];
            Some(start)
        })
    }

    /// Number of parameters.
    pub fn param_count(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// The output and its Jacobians by backpropagation: a forward sweep keeping every layer's
    /// activations, then a backward sweep per output — `O(r)` work, where forward duals over
    /// all `n + r` directions take `O(r²)`.
    fn backpropagate(&self, input: &[f64], theta: &[f64]) -> PolicyJacobian {
        let mut acts = self.activations(input, theta);
        let offsets: Vec<usize> = self.offsets().collect();
        let layers = offsets.len();
        let (n, m) = (self.sizes[0], self.sizes[layers]);
        let mut ux = DMatrix::zeros(m, n);
        let mut up = DMatrix::zeros(m, self.param_count());
        for k in 0..m {
            // ∂u_k/∂(layer l's pre-activations), from the linear output layer down.
            let mut g: Vec<f64> = (0..m).map(|o| if o == k { 1.0 } else { 0.0 }).collect();
            for l in (0..layers).rev() {
                let (fan_in, fan_out, off) = (self.sizes[l], self.sizes[l + 1], offsets[l]);
                let (a, w) = (&acts[l], &theta[off..off + fan_in * fan_out]);
                for (o, &go) in g.iter().enumerate() {
                    up[(k, off + fan_in * fan_out + o)] = go;
                    for (i, &ai) in a.iter().enumerate() {
                        up[(k, off + o * fan_in + i)] = go * ai;
                    }
                }
                let below =
                    (0..fan_in).map(|i| (0..fan_out).map(|o| w[o * fan_in + i] * g[o]).sum());
                if l == 0 {
                    for (i, gi) in below.enumerate() {
                        ux[(k, i)] = gi;
                    }
                } else {
                    // Through the tanh of the layer below: d tanh(z)/dz = 1 − tanh(z)².
                    g = below
                        .zip(a)
                        .map(|(gi, ai): (f64, &f64)| gi * (1.0 - ai * ai))
                        .collect();
                }
            }
        }
        PolicyJacobian {
            u: DVector::from_vec(acts.pop().expect("an output layer")),
            ux,
            up,
        }
    }
}

impl Policy for Mlp {
    fn state_dim(&self) -> usize {
        self.sizes[0]
    }
    fn control_dim(&self) -> usize {
        *self.sizes.last().expect("non-empty")
    }
    fn param_count(&self) -> usize {
        Mlp::param_count(self)
    }
    fn control<D: Scalar>(&self, _t: usize, x: &[D], theta: &[D], u: &mut [D]) {
        u.copy_from_slice(&self.forward(x, theta));
    }
    fn closed_form_jacobian(&self, _t: usize, x: &[f64], theta: &[f64]) -> Option<PolicyJacobian> {
        Some(self.backpropagate(x, theta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lagrange_basis_interpolates_and_sums_to_one() {
        let p = Lagrange::new(2, 1, 5, 35);
        for (j, &tj) in p.pivots.iter().enumerate() {
            let b = p.basis(tj);
            for (i, bi) in b.iter().enumerate() {
                assert!((bi - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        for t in 0..35 {
            let s: f64 = p.basis(t as f64).iter().sum();
            assert!((s - 1.0).abs() < 1e-9, "t = {t}: {s}");
        }
    }

    #[test]
    fn degree_t_lagrange_is_per_step() {
        let (lag, per) = (Lagrange::new(1, 2, 6, 6), PerStep::new(1, 2, 6));
        let theta: Vec<f64> = (0..14).map(|k| k as f64 * 0.3 - 1.0).collect();
        for t in 0..6 {
            let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
            lag.control(t, &[0.0], &theta, &mut a);
            per.control(t, &[0.0], &theta[..12], &mut b);
            assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
        }
    }

    /// A policy differentiated by the engine's forward duals, whatever closed form it has.
    struct ByDuals<'a, P>(&'a P);

    impl<P: Policy> Policy for ByDuals<'_, P> {
        fn state_dim(&self) -> usize {
            self.0.state_dim()
        }
        fn control_dim(&self) -> usize {
            self.0.control_dim()
        }
        fn param_count(&self) -> usize {
            self.0.param_count()
        }
        fn control<D: Scalar>(&self, t: usize, x: &[D], theta: &[D], u: &mut [D]) {
            self.0.control(t, x, theta, u)
        }
    }

    /// The closed-form Jacobians of `policy` at step `t` are the dual ones to rounding, and
    /// its control value is the `f64` evaluation's to the last bit (the duals' tanh, a ratio
    /// of sinh and cosh, may differ from it there).
    fn assert_closed_form_is_exact<P: Policy>(policy: &P, t: usize, x: &[f64], theta: &[f64]) {
        use oclab_oc::DynPolicy;
        let closed = policy
            .closed_form_jacobian(t, x, theta)
            .expect("a closed form");
        let duals = DynPolicy::jacobian(&ByDuals(policy), t, x, theta);
        assert_eq!(closed.u, DynPolicy::control(policy, t, x, theta));
        let column = |v: &DVector<f64>| DMatrix::from_column_slice(v.len(), 1, v.as_slice());
        let (u, u_duals) = (column(&closed.u), column(&duals.u));
        for (a, b) in [
            (&u, &u_duals),
            (&closed.ux, &duals.ux),
            (&closed.up, &duals.up),
        ] {
            assert_eq!(a.shape(), b.shape());
            let scale = b.amax().max(1.0);
            assert!((a - b).amax() <= 1e-13 * scale, "{a} against {b}");
        }
    }

    #[test]
    fn closed_form_policy_jacobians_are_the_dual_ones() {
        let wave = |k: usize| ((k as f64) * 1.7).sin() * 0.8;
        // The reference cart-pole policy; two controls and three hidden layers, with more
        // parameters than one dual pass holds (133 > 128).
        for sizes in [vec![4, 4, 4, 1], vec![3, 8, 6, 5, 2], vec![2, 1]] {
            let mlp = Mlp::new(sizes.clone());
            let theta: Vec<f64> = (0..mlp.param_count()).map(wave).collect();
            let x: Vec<f64> = (0..sizes[0]).map(|i| wave(i + 100)).collect();
            assert_closed_form_is_exact(&mlp, 0, &x, &theta);
        }
        let lagrange = Lagrange::new(3, 2, 4, 20);
        let theta: Vec<f64> = (0..lagrange.param_count()).map(wave).collect();
        let per_step = PerStep::new(3, 2, 20);
        let plan: Vec<f64> = (0..per_step.param_count()).map(wave).collect();
        for t in [0, 7, 19] {
            assert_closed_form_is_exact(&lagrange, t, &[0.1, 0.2, 0.3], &theta);
            assert_closed_form_is_exact(&per_step, t, &[0.1, 0.2, 0.3], &plan);
        }
    }

    #[test]
    fn mlp_counts_parameters() {
        assert_eq!(Mlp::new(vec![4, 4, 4, 1]).param_count(), 45); // the reference cart-pole policy
    }
}

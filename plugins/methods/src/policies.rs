//! Control-law parameterizations for the control/planning mode, written once over the engine's
//! scalar so their Jacobians are exact.

use nalgebra::DVector;
use oclab_oc::{Policy, Scalar};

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
        let mut a = input.to_vec();
        let mut offset = 0;
        let layers = self.sizes.len() - 1;
        for l in 0..layers {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            let w = &theta[offset..offset + fan_in * fan_out];
            let b = &theta[offset + fan_in * fan_out..offset + fan_in * fan_out + fan_out];
            offset += fan_in * fan_out + fan_out;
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
            a = z;
        }
        a
    }

    /// Number of parameters.
    pub fn param_count(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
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

    #[test]
    fn mlp_counts_parameters() {
        assert_eq!(Mlp::new(vec![4, 4, 4, 1]).param_count(), 45); // the reference cart-pole policy
    }
}

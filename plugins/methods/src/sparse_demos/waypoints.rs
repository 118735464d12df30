//! A sparse demonstration: a few waypoints `y*(τ_i)` of an observation `y = g(x, θ)` on the
//! demonstration's time axis (thesis eq. 4.5), and how well a trajectory fits them.

use nalgebra::{DMatrix, DVector};
use oclab_oc::{DynObservation, Sensitivity, Trajectory};

/// N waypoints `(τ_i, y*_i, w_i)`, each located on the step grid of `dt`: between nodes the
/// state is interpolated linearly, `x(τ) = (1 − a) x_k + a x_{k+1}` (the thesis's code).
#[derive(Clone, Debug)]
pub struct Waypoints {
    /// Times τ_i on the demonstration's axis, in seconds.
    pub times: Vec<f64>,
    /// Values y*_i.
    pub values: Vec<DVector<f64>>,
    /// Weights w_i of the loss Σ w_i ‖g(x(τ_i)) − y*_i‖².
    pub weights: Vec<f64>,
    /// Step k and fraction a of each time.
    at: Vec<(usize, f64)>,
}

impl Waypoints {
    /// Waypoints at `times` with `values` (N rows of `dim` numbers, flattened) and `weights`
    /// (N, or none for all 1), on the grid of `horizon` steps of `dt`. Errors name the waypoint.
    pub fn new(
        times: &[f64],
        values: &[f64],
        dim: usize,
        weights: &[f64],
        dt: f64,
        horizon: usize,
    ) -> Result<Self, String> {
        let n = times.len();
        if n == 0 {
            return Err("`waypoint_times` is empty: give at least one waypoint".into());
        }
        if values.len() != n * dim {
            return Err(format!(
                "`waypoint_values` has {} numbers, but {n} waypoints of the {dim}-dimensional observation need {}: one row of {dim} per waypoint, in the order of `waypoint_times`",
                values.len(),
                n * dim
            ));
        }
        if !weights.is_empty() && weights.len() != n {
            return Err(format!(
                "`waypoint_weights` has {} entries for {n} waypoints (leave it out for all 1)",
                weights.len()
            ));
        }
        if let Some(i) = weights.iter().position(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(format!(
                "`waypoint_weights` entry {} ({}) must be a non-negative number",
                i + 1,
                weights[i]
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "`waypoint_values` entry {} is not a finite number",
                i + 1
            ));
        }
        let at = locate(times, dt, horizon)?;
        Ok(Self {
            times: times.to_vec(),
            values: values.chunks(dim).map(DVector::from_column_slice).collect(),
            weights: if weights.is_empty() {
                vec![1.0; n]
            } else {
                weights.to_vec()
            },
            at,
        })
    }

    /// The values of `observation` along `traj` at `times` (waypoints drawn from a trajectory).
    pub fn sampled(
        times: &[f64],
        observation: &dyn DynObservation,
        traj: &Trajectory,
        params: &[f64],
        dt: f64,
    ) -> Result<Self, String> {
        let horizon = traj.horizon();
        let values: Vec<f64> = locate(times, dt, horizon)?
            .into_iter()
            .flat_map(|at| {
                let x = interpolate(at, &traj.x);
                observation
                    .observe(x.as_slice(), params)
                    .iter()
                    .copied()
                    .collect::<Vec<_>>()
            })
            .collect();
        let dim = values.len() / times.len().max(1);
        Self::new(times, &values, dim, &[], dt, horizon)
    }

    /// Number of waypoints N.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are none (never, once built).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The state at waypoint `i`'s time along states `x` (T + 1 of them).
    pub fn state(&self, i: usize, x: &[DVector<f64>]) -> DVector<f64> {
        interpolate(self.at[i], x)
    }

    /// The fit of a trajectory (its states `x`, parameters `params`): residuals and, given the
    /// trajectory's sensitivity to the learned values `learn`, their Jacobian.
    pub fn fit(
        &self,
        observation: &dyn DynObservation,
        x: &[DVector<f64>],
        params: &[f64],
        sensitivity: Option<(&Sensitivity, &[usize])>,
    ) -> Fit {
        let mut residual = Vec::new();
        let mut rows: Vec<DMatrix<f64>> = Vec::new();
        let mut worst = 0.0_f64;
        for i in 0..self.len() {
            let xi = self.state(i, x);
            let scale = self.weights[i].sqrt();
            let jac = observation.jacobian(xi.as_slice(), params);
            let miss = &jac.y - &self.values[i];
            worst = worst.max(miss.norm());
            residual.extend((miss * scale).iter().copied());
            if let Some((sens, learn)) = sensitivity {
                let dx = interpolate(self.at[i], &sens.dx);
                let mut d = &jac.gx * dx;
                for (c, &j) in learn.iter().enumerate() {
                    let mut col = d.column_mut(c);
                    col += jac.gp.column(j);
                }
                rows.push(d * scale);
            }
        }
        let residual = DVector::from_vec(residual);
        let jacobian = (!rows.is_empty()).then(|| {
            let cols = rows[0].ncols();
            let mut j = DMatrix::zeros(residual.len(), cols);
            let mut r = 0;
            for block in rows {
                j.rows_mut(r, block.nrows()).copy_from(&block);
                r += block.nrows();
            }
            j
        });
        Fit {
            loss: residual.norm_squared(),
            residual,
            jacobian,
            worst,
        }
    }
}

/// Step k and fraction a of each time (τ = (k + a)·dt) on the grid of `horizon` steps of `dt`.
fn locate(times: &[f64], dt: f64, horizon: usize) -> Result<Vec<(usize, f64)>, String> {
    let end = dt * horizon as f64;
    times
        .iter()
        .enumerate()
        .map(|(i, &tau)| {
            // A time within rounding of the horizon's end is at its end.
            if !(tau.is_finite() && tau >= 0.0 && tau <= end * (1.0 + 1e-12)) {
                return Err(format!(
                    "waypoint {} is at τ = {tau} s, outside the horizon [0, {end}] s (horizon × dt)",
                    i + 1
                ));
            }
            let s = (tau / dt).min(horizon as f64);
            let k = (s.floor() as usize).min(horizon - 1);
            Ok((k, s - k as f64))
        })
        .collect()
}

/// `(1 − a) x_k + a x_{k+1}`.
fn interpolate<T>((k, a): (usize, f64), x: &[T]) -> T
where
    for<'a> &'a T: std::ops::Mul<f64, Output = T>,
    T: std::ops::Add<T, Output = T>,
{
    &x[k] * (1.0 - a) + &x[k + 1] * a
}

/// How a trajectory fits the waypoints.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The loss `L = Σ w_i ‖g(x(τ_i)) − y*_i‖²` (thesis eq. 4.38) = ‖r‖².
    pub loss: f64,
    /// The stacked residuals `r_i = √w_i (g(x(τ_i)) − y*_i)`.
    pub residual: DVector<f64>,
    /// `∂r/∂θ` over the learned values, when the sensitivity was given.
    pub jacobian: Option<DMatrix<f64>>,
    /// The largest distance `‖g(x(τ_i)) − y*_i‖` of a waypoint (unweighted).
    pub worst: f64,
}

impl Fit {
    /// `dL/dθ = 2 Jᵀ r`.
    pub fn gradient(&self) -> Option<DVector<f64>> {
        self.jacobian
            .as_ref()
            .map(|j| j.tr_mul(&self.residual) * 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waypoints_are_located_between_grid_nodes_and_bad_ones_are_named() {
        let w = Waypoints::new(&[0.0, 0.25, 1.0], &[1.0, 2.0, 3.0], 1, &[], 0.1, 10).unwrap();
        assert_eq!(w.at[0], (0, 0.0));
        assert_eq!(w.at[1].0, 2);
        assert!((w.at[1].1 - 0.5).abs() < 1e-12);
        assert_eq!(w.at[2].0, 9);
        assert!((w.at[2].1 - 1.0).abs() < 1e-12);
        let x: Vec<DVector<f64>> = (0..=10)
            .map(|k| DVector::from_element(1, k as f64))
            .collect();
        assert!((w.state(1, &x)[0] - 2.5).abs() < 1e-12);
        let outside = Waypoints::new(&[0.1, 1.5], &[1.0, 2.0], 1, &[], 0.1, 10).unwrap_err();
        assert!(outside.contains("waypoint 2 is at τ = 1.5 s"), "{outside}");
        let short = Waypoints::new(&[0.1, 0.2], &[1.0, 2.0, 3.0], 2, &[], 0.1, 10).unwrap_err();
        assert!(
            short.contains("has 3 numbers") && short.contains("need 4"),
            "{short}"
        );
        let weights = Waypoints::new(&[0.1], &[1.0], 1, &[1.0, 2.0], 0.1, 10).unwrap_err();
        assert!(
            weights.contains("`waypoint_weights` has 2 entries"),
            "{weights}"
        );
    }
}

//! Inverse optimal control from incomplete observations (thesis chapter 2): the recovery
//! matrix of a trajectory segment, its rank and the weights in its kernel.
//!
//! For a weighted-feature cost `c = ωᵀφ(x, u)`, a segment `ξ_{t:t+l}` of an optimal trajectory
//! gives `H(t, l)·[ω; λ_{t+l+1}] = 0` with `H = [H1 H2] ∈ R^{ml×(r+n)}` (spec ch. 2 §2.2):
//! the costate `λ_{t+l+1}` stands for the unseen future. The features are the cost's
//! derivatives with respect to the weight parameters, so any environment whose cost is linear
//! in its weights (the `lqr`, the `weights` and `features` cost families) provides them.

use nalgebra::{DMatrix, DVector};
use oclab_oc::{Discretization, DynModel, Trajectory};

/// The recovery matrix `H(t, l) = [H1 H2]` of one segment.
#[derive(Clone, Debug)]
pub struct Recovery {
    /// `H1 ∈ R^{ml×r}`, the feature part.
    pub h1: DMatrix<f64>,
    /// `H2 ∈ R^{ml×n}`, the part that multiplies the future costate `λ_{t+l+1}`.
    pub h2: DMatrix<f64>,
}

impl Recovery {
    /// `[H1 H2]`.
    pub fn matrix(&self) -> DMatrix<f64> {
        let (rows, r, n) = (self.h1.nrows(), self.h1.ncols(), self.h2.ncols());
        let mut h = DMatrix::zeros(rows, r + n);
        h.columns_mut(0, r).copy_from(&self.h1);
        h.columns_mut(r, n).copy_from(&self.h2);
        h
    }

    /// Singular values of `H/‖H‖_F`, smallest first (`n + r` of them, zeros included).
    pub fn normalized_singular_values(&self) -> Vec<f64> {
        let h = self.matrix();
        let norm = h.norm();
        if norm == 0.0 {
            return vec![0.0; h.ncols()];
        }
        let (rows, cols) = h.shape();
        // Pad to a square matrix so that all r + n singular values (zeros too) come out.
        let mut square = DMatrix::zeros(rows.max(cols), cols);
        square.rows_mut(0, rows).copy_from(&(h / norm));
        let mut s: Vec<f64> = square.singular_values().iter().copied().collect();
        s.sort_by(f64::total_cmp);
        s
    }

    /// The rank index `κ = σ₂/σ₁` of `H/‖H‖_F` (σ₁ ≤ σ₂ the two smallest singular values;
    /// thesis eq. 2.51): large when the kernel is one-dimensional, `+∞` when exactly so, 0 when
    /// `σ₂ = 0`.
    pub fn rank_index(&self) -> f64 {
        let s = self.normalized_singular_values();
        if s[1] == 0.0 {
            0.0
        } else {
            s[1] / s[0]
        }
    }

    /// The rank of `H/‖H‖_F`: singular values above `tolerance`.
    pub fn rank(&self, tolerance: f64) -> usize {
        let s = self.normalized_singular_values();
        s.iter().filter(|&&v| v > tolerance).count()
    }

    /// The weights in the kernel, normalized to sum to one: the first `r` entries of the right
    /// singular vector of the smallest singular value (the kernel when `rank = r + n − 1`).
    pub fn kernel_weights(&self) -> DVector<f64> {
        let h = self.matrix();
        let r = self.h1.ncols();
        let (rows, cols) = h.shape();
        let mut square = DMatrix::zeros(rows.max(cols), cols);
        square.rows_mut(0, rows).copy_from(&h);
        let svd = square.svd(false, true);
        let v_t = svd.v_t.expect("asked for V");
        let smallest = (0..cols)
            .min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]))
            .expect("at least one column");
        let omega = v_t.row(smallest).columns(0, r).transpose();
        let sum = omega.sum();
        omega / sum
    }
}

/// The compressed recovery matrices `S(t, 1) … S(t, max_l)` (spec §2.5): square
/// `(r+n)×(r+n)` surrogates with `SᵀS = HᵀH` (so the same singular values, right singular
/// vectors and kernel), each the R factor of a QR of the previous one with the new rows, times
/// the same right factor as [`recovery_matrices`]' update. `O((r+n)³)` per step however long
/// the segment, where the rows of `H` grow as `ml`.
pub fn compressed_recovery_matrices(
    model: &dyn DynModel,
    disc: &Discretization,
    params: &[f64],
    weights: &[usize],
    traj: &Trajectory,
    t: usize,
    max_l: usize,
) -> Vec<Recovery> {
    let (n, r) = (traj.x[0].len(), weights.len());
    check_segment(traj, t, max_l);
    let blocks = Blocks::new(model, disc, params, weights, traj);
    // [H1 H2] of the new rows at step k, times the right factor [I 0; Px_{k+1} Fx_{k+1}].
    let right = |k: usize| {
        let (fx, _, px, _) = blocks.at(k + 1);
        let mut m = DMatrix::identity(r + n, r + n);
        m.view_mut((r, 0), (n, r)).copy_from(&px);
        m.view_mut((r, r), (n, n)).copy_from(&fx);
        m
    };
    let rows = |k: usize| {
        let (_, fu, _, pu) = blocks.at(k);
        let mut m = DMatrix::zeros(fu.nrows(), r + n);
        m.columns_mut(0, r).copy_from(&pu);
        m.columns_mut(r, n).copy_from(&fu);
        m
    };
    // S(t, l) = scale · s with ‖s‖_F = 1: the kept factor is rescaled against overflow (Fx may
    // grow), and the new rows enter divided by the same scale — rescaling s alone would weigh
    // the new rows more than the old ones (the spec's "S may be rescaled at every step" holds
    // only with this bookkeeping).
    let (mut s, mut scale) = (DMatrix::<f64>::zeros(0, r + n), 1.0);
    let mut out = Vec::with_capacity(max_l);
    for l in 0..max_l {
        let new = rows(t + l) / scale;
        let mut stacked = DMatrix::zeros(s.nrows() + new.nrows(), r + n);
        stacked.rows_mut(0, s.nrows()).copy_from(&s);
        stacked.rows_mut(s.nrows(), new.nrows()).copy_from(&new);
        // R of the QR (rows ≥ columns after padding), then the update's right factor.
        let tall = stacked.nrows().max(r + n);
        let mut padded = DMatrix::zeros(tall, r + n);
        padded.rows_mut(0, stacked.nrows()).copy_from(&stacked);
        let reduced = padded.qr().r();
        s = reduced * right(t + l);
        let norm = s.norm();
        if norm > 0.0 {
            s /= norm;
            scale *= norm;
        }
        out.push(Recovery {
            h1: s.columns(0, r).into_owned(),
            h2: s.columns(r, n).into_owned(),
        });
    }
    out
}

/// The recovery matrices `H(t, 1) … H(t, max_l)` of `traj` (states `x_0 … x_K`, controls
/// `u_0 … u_{K−1}`) for the weight parameters `weights` of `model`, grown one step at a time by
/// the iterative update (Lemma 2.2.2, spec §2.3) — no matrix inverse. `H(t, l)` uses
/// `x_t … x_{t+l}` and `u_t … u_{t+l}`, so `t + max_l ≤ K − 1`.
pub fn recovery_matrices(
    model: &dyn DynModel,
    disc: &Discretization,
    params: &[f64],
    weights: &[usize],
    traj: &Trajectory,
    t: usize,
    max_l: usize,
) -> Vec<Recovery> {
    let n = traj.x[0].len();
    check_segment(traj, t, max_l);
    let blocks = Blocks::new(model, disc, params, weights, traj);
    let blocks = |k: usize| blocks.at(k);
    let (_, fu_t, _, pu_t) = blocks(t);
    let (fx_1, _, px_1, _) = blocks(t + 1);
    let mut h = Recovery {
        h1: &fu_t * &px_1 + pu_t,
        h2: &fu_t * &fx_1,
    };
    let mut out = Vec::with_capacity(max_l);
    out.push(h.clone());
    for l in 1..max_l {
        let (_, fu_last, _, pu_last) = blocks(t + l);
        let (fx_next, _, px_next, _) = blocks(t + l + 1);
        let rows = h.h1.nrows();
        let mut h1 = DMatrix::zeros(rows + fu_last.nrows(), weights.len());
        h1.rows_mut(0, rows).copy_from(&(&h.h1 + &h.h2 * &px_next));
        h1.rows_mut(rows, fu_last.nrows())
            .copy_from(&(&fu_last * &px_next + pu_last));
        let mut h2 = DMatrix::zeros(rows + fu_last.nrows(), n);
        h2.rows_mut(0, rows).copy_from(&(&h.h2 * &fx_next));
        h2.rows_mut(rows, fu_last.nrows())
            .copy_from(&(&fu_last * &fx_next));
        h = Recovery { h1, h2 };
        out.push(h.clone());
    }
    out
}

/// Panics unless `H(t, max_l)` fits in `traj` (it needs controls up to `u_{t+max_l}`).
fn check_segment(traj: &Trajectory, t: usize, max_l: usize) {
    assert!(
        max_l >= 1 && t + max_l < traj.u.len(),
        "H({t}, {max_l}) needs controls up to u_{}, the trajectory has {}",
        t + max_l,
        traj.u.len()
    );
}

/// The Jacobians the recovery matrix is made of, at stage k of a trajectory: `Fx = (∂f/∂x)ᵀ`,
/// `Fu = (∂f/∂u)ᵀ`, `Px = (∂φ/∂x)ᵀ`, `Pu = (∂φ/∂u)ᵀ`, with `φ = ∂c/∂ω` (the cost's mixed
/// derivatives with respect to the weights; the dynamics do not enter at `λ = 0`).
struct Blocks<'a> {
    model: &'a dyn DynModel,
    disc: &'a Discretization,
    params: &'a [f64],
    weights: &'a [usize],
    traj: &'a Trajectory,
}

impl<'a> Blocks<'a> {
    fn new(
        model: &'a dyn DynModel,
        disc: &'a Discretization,
        params: &'a [f64],
        weights: &'a [usize],
        traj: &'a Trajectory,
    ) -> Self {
        Self {
            model,
            disc,
            params,
            weights,
            traj,
        }
    }

    /// `(Fx, Fu, Px, Pu)` at stage `k`.
    fn at(&self, k: usize) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let (x, u) = (self.traj.x[k].as_slice(), self.traj.u[k].as_slice());
        let zero = vec![0.0; x.len()];
        let s = self.disc.stage(k);
        let d = self
            .model
            .stage_derivs(self.disc, s, x, u, self.params, &zero, self.weights);
        (d.fx.transpose(), d.fu.transpose(), d.hxp, d.hup)
    }
}

//! The recovery matrix of a trajectory segment (thesis chapter 2 §2.2), its rank, its rank
//! index κ and the weights in its kernel.
//!
//! For a weighted-feature cost `c = ωᵀφ(x, u)`, a segment `ξ_{t:t+l}` of an optimal trajectory
//! gives `H(t, l)·[ω; λ_{t+l+1}] = 0` with `H = [H1 H2] ∈ R^{ml×(r+n)}` (spec ch. 2 §2.2):
//! the costate `λ_{t+l+1}` stands for the unseen future. The features are the cost's
//! derivatives with respect to the weight parameters, so any environment whose cost is linear
//! in its weights (the `lqr`, the `weights` and `features` cost families) provides them.

use nalgebra::DMatrix;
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

    /// Singular values of `H`, smallest first (`n + r` of them, the structural zeros of a
    /// wide `H` included).
    pub fn singular_values(&self) -> Vec<f64> {
        let mut s: Vec<f64> = super::padded_square(&self.matrix())
            .singular_values()
            .iter()
            .copied()
            .collect();
        s.sort_by(f64::total_cmp);
        s
    }

    /// Singular values of `H/‖H‖_F`, smallest first (`n + r` of them, zeros included).
    pub fn normalized_singular_values(&self) -> Vec<f64> {
        let s = self.singular_values();
        let norm = s.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm == 0.0 {
            return s;
        }
        s.iter().map(|v| v / norm).collect()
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

    /// The rank of `H` itself: singular values above the absolute `tolerance` (the authors'
    /// `rank(H, 1e-15)`, on which Fig. 2.3's plateaus depend; spec §4.2).
    pub fn absolute_rank(&self, tolerance: f64) -> usize {
        self.singular_values()
            .iter()
            .filter(|&&v| v > tolerance)
            .count()
    }
}

/// How a recovery matrix is kept as the segment grows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// `H(t, l)` itself, `ml` rows (Lemma 2.2.2's update).
    Plain,
    /// A square `(r+n)×(r+n)` surrogate `S` with `SᵀS = HᵀH` (spec §2.5): the same singular
    /// values, right singular vectors and kernel, `O((r+n)³)` per step however long the
    /// segment, normalized to `‖S‖_F = 1` (κ, ranks of `H/‖H‖_F` and the weights are
    /// scale-free; [`Growth::scale`] keeps `‖H‖_F`).
    Compressed,
}

/// `H(t, 1), H(t, 2), …` of one trajectory, one step at a time by the iterative update of
/// Lemma 2.2.2 (spec §2.3; no matrix inverse): an iterator that stops when the trajectory
/// runs out (`H(t, l)` uses `x_t … x_{t+l}` and `u_t … u_{t+l}`).
pub struct Growth<'a> {
    jac: &'a Jacobians,
    form: Form,
    t: usize,
    l: usize,
    max_l: usize,
    h: Recovery,
    /// `‖H‖_F / ‖S‖_F` of the compressed form (1 for the plain one).
    scale: f64,
}

impl Growth<'_> {
    /// Stops after `H(t, max_l)`.
    pub fn up_to(mut self, max_l: usize) -> Self {
        self.max_l = self.max_l.min(max_l);
        self
    }

    /// The current segment length `l` (0 before the first step).
    pub fn length(&self) -> usize {
        self.l
    }

    /// `‖H(t, l)‖_F` over the Frobenius norm of the kept matrix (1 in the plain form).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Appends stage `t + l` (its `m` rows `[Pu Fu]`) and applies the right factor
    /// `[I 0; Px Fx]` of stage `t + l + 1`: `H(t, l) → H(t, l + 1)`.
    fn grow(&mut self) {
        let k = self.t + self.l;
        let (now, next) = (&self.jac.stages[k], &self.jac.stages[k + 1]);
        let (fu, pu, fx_next, px_next) = (&now.fu, &now.pu, &next.fx, &next.px);
        let (r, n) = (self.h.h1.ncols(), self.h.h2.ncols());
        let (old, new) = (self.h.h1.nrows(), fu.nrows());
        // [H1 H2; Pu Fu] (the new rows divided by the kept scale in the compressed form).
        let mut stacked = DMatrix::zeros(old + new, r + n);
        stacked.view_mut((0, 0), (old, r)).copy_from(&self.h.h1);
        stacked.view_mut((0, r), (old, n)).copy_from(&self.h.h2);
        stacked
            .view_mut((old, 0), (new, r))
            .copy_from(&(pu / self.scale));
        stacked
            .view_mut((old, r), (new, n))
            .copy_from(&(fu / self.scale));
        let left = match self.form {
            Form::Plain => stacked,
            Form::Compressed => {
                // The R factor of a QR (rows padded to at least the columns) keeps SᵀS = HᵀH.
                let tall = stacked.nrows().max(r + n);
                let mut padded = DMatrix::zeros(tall, r + n);
                padded.rows_mut(0, stacked.nrows()).copy_from(&stacked);
                padded.qr().r()
            }
        };
        // · [I 0; Px Fx]: H1 ← H1 + H2 Px, H2 ← H2 Fx.
        let h2 = left.columns(r, n);
        let h1 = left.columns(0, r) + h2 * px_next;
        let h2 = h2 * fx_next;
        self.h = Recovery { h1, h2 };
        if self.form == Form::Compressed {
            // Rescaled against overflow (Fx may grow); the next rows enter divided by the same
            // scale — rescaling S alone would weigh new rows more than old ones.
            let norm = (self.h.h1.norm_squared() + self.h.h2.norm_squared()).sqrt();
            if norm > 0.0 {
                self.h.h1 /= norm;
                self.h.h2 /= norm;
                self.scale *= norm;
            }
        }
        self.l += 1;
    }
}

impl Iterator for Growth<'_> {
    type Item = Recovery;
    fn next(&mut self) -> Option<Recovery> {
        if self.l >= self.max_l {
            return None;
        }
        self.grow();
        Some(self.h.clone())
    }
}

/// The compressed recovery matrices `S(t, 1) … S(t, max_l)` ([`Form::Compressed`]).
pub fn compressed_recovery_matrices(
    model: &dyn DynModel,
    disc: &Discretization,
    params: &[f64],
    weights: &[usize],
    traj: &Trajectory,
    t: usize,
    max_l: usize,
) -> Vec<Recovery> {
    check_segment(traj, t, max_l);
    Jacobians::new(model, disc, params, weights, traj)
        .growth(t, Form::Compressed)
        .up_to(max_l)
        .collect()
}

/// The recovery matrices `H(t, 1) … H(t, max_l)` of `traj` (states `x_0 … x_K`, controls
/// `u_0 … u_{K−1}`) for the weight parameters `weights` of `model` ([`Form::Plain`]):
/// `t + max_l ≤ K − 1`.
pub fn recovery_matrices(
    model: &dyn DynModel,
    disc: &Discretization,
    params: &[f64],
    weights: &[usize],
    traj: &Trajectory,
    t: usize,
    max_l: usize,
) -> Vec<Recovery> {
    check_segment(traj, t, max_l);
    Jacobians::new(model, disc, params, weights, traj)
        .growth(t, Form::Plain)
        .up_to(max_l)
        .collect()
}

/// Panics unless `H(t, max_l)` fits in `traj` (callers check
/// [`Jacobians::longest_segment`] first).
fn check_segment(traj: &Trajectory, t: usize, max_l: usize) {
    assert!(
        max_l >= 1 && t + max_l < traj.u.len(),
        "H({t}, {max_l}) needs controls up to u_{}, the trajectory has {}",
        t + max_l,
        traj.u.len()
    );
}

/// The Jacobians the recovery matrix is made of, at every stage `k` of a trajectory with
/// controls: `Fx = (∂f/∂x)ᵀ`, `Fu = (∂f/∂u)ᵀ`, `Px = (∂φ/∂x)ᵀ`, `Pu = (∂φ/∂u)ᵀ`, with
/// `φ = ∂c/∂ω` (the cost's mixed derivatives with respect to the weights; the dynamics do not
/// enter at `λ = 0`). Evaluated once, shared by every segment of the trajectory.
pub struct Jacobians {
    stages: Vec<StageBlocks>,
    n: usize,
    r: usize,
}

/// `(Fx, Fu, Px, Pu)` of one stage.
struct StageBlocks {
    fx: DMatrix<f64>,
    fu: DMatrix<f64>,
    px: DMatrix<f64>,
    pu: DMatrix<f64>,
}

impl Jacobians {
    /// The blocks of `traj` (states `x_0 … x_K`, controls `u_0 … u_{K−1}`) for the weight
    /// parameters `weights` of `model`.
    pub fn new(
        model: &dyn DynModel,
        disc: &Discretization,
        params: &[f64],
        weights: &[usize],
        traj: &Trajectory,
    ) -> Self {
        let n = traj.x[0].len();
        let zero = vec![0.0; n];
        let stages = (0..traj.u.len())
            .map(|k| {
                let (x, u) = (traj.x[k].as_slice(), traj.u[k].as_slice());
                let d = model.stage_derivs(disc, disc.stage(k), x, u, params, &zero, weights);
                StageBlocks {
                    fx: d.fx.transpose(),
                    fu: d.fu.transpose(),
                    px: d.hxp,
                    pu: d.hup,
                }
            })
            .collect();
        Self {
            stages,
            n,
            r: weights.len(),
        }
    }

    /// Number of stages (controls).
    pub fn len(&self) -> usize {
        self.stages.len()
    }

    /// Number of weights r (columns of H1).
    pub fn weights(&self) -> usize {
        self.r
    }

    /// Whether there are no stages.
    pub fn is_empty(&self) -> bool {
        self.stages.is_empty()
    }

    /// The longest segment from `t`: `H(t, l)` needs stages up to `t + l` (controls
    /// `u_t … u_{t+l}`), so `l ≤ K − 1 − t` (0 when none fits).
    pub fn longest_segment(&self, t: usize) -> usize {
        self.stages.len().saturating_sub(t + 1)
    }

    /// The recovery matrix of the segment `[t, t̄]` in convention B of spec §6.1 (distributed
    /// IOC): the u-equations of every point `t … t̄` and the x-equations of `t+1 … t̄`, unknown
    /// `λ_{t̄+1}` — `[H(t, t̄ − t); Pu_t̄ Fu_t̄]` (just `[Pu_t Fu_t]` for `t̄ = t`), plain form.
    /// Needs `t ≤ t̄ < K` (callers check).
    pub fn segment_b(&self, t: usize, t_bar: usize) -> Recovery {
        let h = match t_bar - t {
            0 => Recovery {
                h1: DMatrix::zeros(0, self.r),
                h2: DMatrix::zeros(0, self.n),
            },
            l => self.growth(t, Form::Plain).up_to(l).last().expect("l ≥ 1"),
        };
        let last = &self.stages[t_bar];
        let (rows, m) = (h.h1.nrows(), last.fu.nrows());
        let mut h1 = DMatrix::zeros(rows + m, self.r);
        h1.rows_mut(0, rows).copy_from(&h.h1);
        h1.rows_mut(rows, m).copy_from(&last.pu);
        let mut h2 = DMatrix::zeros(rows + m, self.n);
        h2.rows_mut(0, rows).copy_from(&h.h2);
        h2.rows_mut(rows, m).copy_from(&last.fu);
        Recovery { h1, h2 }
    }

    /// `H(t, 1), H(t, 2), …` in `form`.
    pub fn growth(&self, t: usize, form: Form) -> Growth<'_> {
        Growth {
            jac: self,
            form,
            t,
            l: 0,
            max_l: self.longest_segment(t),
            h: Recovery {
                h1: DMatrix::zeros(0, self.r),
                h2: DMatrix::zeros(0, self.n),
            },
            scale: 1.0,
        }
    }
}

//! The differentiated PMP conditions as one dense KKT system — the way a KKT-based
//! differentiation of an optimal-control solution (differentiable MPC, Amos et al. 2018) gets
//! `∂ξ*/∂θ`. It gives the same sensitivities as the auxiliary system's Riccati sweep at a cost
//! cubic in T instead of linear: it is the runtime baseline of thesis Fig. 3.5 and an
//! independent check of the sweep.

use crate::aux::{AuxiliarySystem, Sensitivity};
use crate::error::{OcError, OcResult};
use faer::linalg::solvers::Solve;
use faer::Mat;
use nalgebra::DMatrix;

/// Unknowns of the dense system: `X_1..X_T`, then `U_0..U_{T−1}`, then `Λ_1..Λ_T`.
struct Layout {
    horizon: usize,
    n: usize,
    m: usize,
}

impl Layout {
    fn size(&self) -> usize {
        self.horizon * (2 * self.n + self.m)
    }
    /// Column of `X_t`, t ≥ 1 (`X_0 = 0`: the initial state does not depend on θ).
    fn x(&self, t: usize) -> usize {
        (t - 1) * self.n
    }
    fn u(&self, t: usize) -> usize {
        self.horizon * self.n + t * self.m
    }
    /// Column of `Λ_t`, t ≥ 1.
    fn lambda(&self, t: usize) -> usize {
        self.horizon * (self.n + self.m) + (t - 1) * self.n
    }
}

/// Adds `sign · block` to `a` at `(row, col)`.
fn put(a: &mut Mat<f64>, row: usize, col: usize, block: &DMatrix<f64>, sign: f64) {
    for j in 0..block.ncols() {
        for i in 0..block.nrows() {
            a[(row + i, col + j)] += sign * block[(i, j)];
        }
    }
}

/// Adds `sign · I_n` to `a` at `(row, col)`.
fn put_identity(a: &mut Mat<f64>, row: usize, col: usize, n: usize, sign: f64) {
    for i in 0..n {
        a[(row + i, col + i)] += sign;
    }
}

impl AuxiliarySystem {
    /// Solves the differentiated PMP conditions (thesis (3.13a–d)) as one dense linear system
    /// of size `T(2n + m)` in `(X_1..T, U_0..T−1, Λ_1..T)` with all r right-hand sides, by a
    /// partially pivoted LU factorization (faer). Same result as [`AuxiliarySystem::solve`]
    /// (the tests check it to 1e-10), at `O(T³)` cost instead of `O(T)`.
    pub fn solve_dense(&self) -> OcResult<Sensitivity> {
        let horizon = self.stages.len();
        let n = self.terminal.hxx.nrows();
        let m = self.stages.first().map_or(0, |s| s.huu.nrows());
        let r = self.terminal.hxp.ncols();
        let at = Layout { horizon, n, m };
        let size = at.size();
        let mut a = Mat::<f64>::zeros(size, size);
        let mut b = Mat::<f64>::zeros(size, r);
        let set_rhs = |b: &mut Mat<f64>, row: usize, block: &DMatrix<f64>, sign: f64| {
            for j in 0..block.ncols() {
                for i in 0..block.nrows() {
                    b[(row + i, j)] = sign * block[(i, j)];
                }
            }
        };
        let mut row = 0;
        for (t, s) in self.stages.iter().enumerate() {
            // (a) X_{t+1} − F_t X_t − G_t U_t = E_t
            put_identity(&mut a, row, at.x(t + 1), n, 1.0);
            if t > 0 {
                put(&mut a, row, at.x(t), &s.fx, -1.0);
            }
            put(&mut a, row, at.u(t), &s.fu, -1.0);
            set_rhs(&mut b, row, &s.fp, 1.0);
            row += n;
            // (c) H_ux X_t + H_uu U_t + G_tᵀ Λ_{t+1} = −H_uθ
            if t > 0 {
                put(&mut a, row, at.x(t), &s.hxu.transpose(), 1.0);
            }
            put(&mut a, row, at.u(t), &s.huu, 1.0);
            put(&mut a, row, at.lambda(t + 1), &s.fu.transpose(), 1.0);
            set_rhs(&mut b, row, &s.hup, -1.0);
            row += m;
            // (b) Λ_t − H_xx X_t − H_xu U_t − F_tᵀ Λ_{t+1} = H_xθ, t ≥ 1
            if t > 0 {
                put_identity(&mut a, row, at.lambda(t), n, 1.0);
                put(&mut a, row, at.x(t), &s.hxx, -1.0);
                put(&mut a, row, at.u(t), &s.hxu, -1.0);
                put(&mut a, row, at.lambda(t + 1), &s.fx.transpose(), -1.0);
                set_rhs(&mut b, row, &s.hxp, 1.0);
                row += n;
            }
        }
        // (d) Λ_T − h_xx X_T = h_xθ
        put_identity(&mut a, row, at.lambda(horizon), n, 1.0);
        put(&mut a, row, at.x(horizon), &self.terminal.hxx, -1.0);
        set_rhs(&mut b, row, &self.terminal.hxp, 1.0);
        debug_assert_eq!(row + n, size);
        let z = a.partial_piv_lu().solve(&b);
        let singular = || OcError::Singular {
            what: "the dense KKT matrix of the differentiated PMP".into(),
            step: 0,
        };
        let block = |row: usize, rows: usize| -> OcResult<DMatrix<f64>> {
            let out = DMatrix::from_fn(rows, r, |i, j| z[(row + i, j)]);
            if out.iter().all(|v| v.is_finite()) {
                Ok(out)
            } else {
                Err(singular())
            }
        };
        let mut dx = vec![DMatrix::zeros(n, r)];
        for t in 1..=horizon {
            dx.push(block(at.x(t), n)?);
        }
        let du = (0..horizon)
            .map(|t| block(at.u(t), m))
            .collect::<OcResult<_>>()?;
        Ok(Sensitivity { dx, du })
    }
}

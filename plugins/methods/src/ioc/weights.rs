//! The weight solve of a recovery matrix (thesis eq. 2.53–2.54) and the weight error (2.55).

use nalgebra::{DMatrix, DVector};

/// How the weights are read from `H z = 0`, `z = [ω; λ]` (only the first `r` entries of `z`
/// are normalized: `Σ ω_i = 1`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightSolver {
    /// `min ‖H z‖²` s.t. `Σ ω_i = 1` (eq. 2.53), in closed form from the SVD of `H`:
    /// `z ∝ (HᵀH)⁻¹ a`, `a = [1_r; 0]`, which tends to the kernel vector as `H` loses rank.
    LeastSquares,
    /// The right singular vector of the smallest singular value, scaled to `Σ ω_i = 1` (the
    /// authors' code for Figs 2.3–2.5, 2.9 and Table 2.2).
    NullVector,
    /// `min ‖H z‖²` s.t. `Σ ω_i = 1`, `0 ≤ ω_i ≤ 1` — a QP solved by clarabel (the authors'
    /// `quadprog` for Fig. 2.2 and Table 2.1; the bounds are not in the thesis).
    Bounded,
}

impl WeightSolver {
    /// Setting values, in the order of the variants.
    pub const NAMES: [&'static str; 3] = ["least_squares", "null_vector", "bounded"];

    /// The solver named `name` (one of [`WeightSolver::NAMES`]).
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "least_squares" => Some(Self::LeastSquares),
            "null_vector" => Some(Self::NullVector),
            "bounded" => Some(Self::Bounded),
            _ => None,
        }
    }

    /// The weights `ω̂` (`Σ ω̂_i = 1`) of `h` whose first `r` columns multiply ω; the error
    /// says why there are none (a zero matrix, a kernel vector with no weight part, a QP that
    /// did not solve).
    pub fn solve(self, h: &DMatrix<f64>, r: usize) -> Result<DVector<f64>, String> {
        let norm = h.norm();
        if !norm.is_finite() {
            return Err("the recovery matrix is not finite".into());
        }
        if norm == 0.0 {
            return Err("the recovery matrix is zero: the segment says nothing about ω".into());
        }
        let h = h / norm;
        match self {
            Self::NullVector => {
                let (v, _) = right_singular_vectors(&h);
                let z = v.column(v.ncols() - 1).clone_owned();
                normalized(z.rows(0, r).clone_owned())
            }
            Self::LeastSquares => {
                let (v, s) = right_singular_vectors(&h);
                let last = s.len() - 1;
                // z = Σ_i v_i (v_iᵀa)/σ_i², scaled by σ_min² (so a zero σ_min gives its vector).
                let mut z = DVector::zeros(h.ncols());
                for i in 0..=last {
                    let weight = if s[last] == 0.0 {
                        if i == last {
                            1.0
                        } else {
                            0.0
                        }
                    } else {
                        (s[last] / s[i]).powi(2)
                    };
                    let va = v.column(i).rows(0, r).sum();
                    z += v.column(i) * (weight * va);
                }
                normalized(z.rows(0, r).clone_owned())
            }
            Self::Bounded => bounded_least_squares(&h, r),
        }
    }
}

/// `v` scaled so its entries sum to one, unless they sum to (nearly) zero.
fn normalized(v: DVector<f64>) -> Result<DVector<f64>, String> {
    let sum = v.sum();
    if sum.abs() <= 1e-12 * v.amax() || !sum.is_finite() {
        return Err("the weights in the kernel sum to zero: Σω = 1 cannot normalize them".into());
    }
    Ok(v / sum)
}

/// The right singular vectors of `h` (columns, by decreasing singular value) and the singular
/// values, all `cols` of them (a wide `h` is padded with zero rows).
fn right_singular_vectors(h: &DMatrix<f64>) -> (DMatrix<f64>, Vec<f64>) {
    let cols = h.ncols();
    let svd = super::padded_square(h).svd(false, true);
    let v_t = svd.v_t.expect("asked for V");
    let mut order: Vec<usize> = (0..cols).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let v = DMatrix::from_fn(cols, cols, |i, j| v_t[(order[j], i)]);
    let s = order.iter().map(|&j| svd.singular_values[j]).collect();
    (v, s)
}

/// `min zᵀ HᵀH z` s.t. `Σ_{i<r} z_i = 1`, `0 ≤ z_i ≤ 1` (i < r), the rest free, by clarabel.
fn bounded_least_squares(h: &DMatrix<f64>, r: usize) -> Result<DVector<f64>, String> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};
    let cols = h.ncols();
    // ½ zᵀ P z with P = 2 HᵀH (upper triangle, as clarabel reads it).
    let p = h.tr_mul(h) * 2.0;
    let p = CscMatrix::from(
        &(0..cols)
            .map(|i| {
                (0..cols)
                    .map(|j| if j >= i { p[(i, j)] } else { 0.0 })
                    .collect::<Vec<_>>()
            })
            .collect::<Vec<_>>(),
    );
    // Rows: Σω = 1 (zero cone); −ω ≤ 0 and ω ≤ 1 (non-negative cone).
    let mut a = vec![vec![0.0; cols]; 1 + 2 * r];
    let mut b = vec![0.0; 1 + 2 * r];
    (a[0][..r]).fill(1.0);
    b[0] = 1.0;
    for i in 0..r {
        a[1 + i][i] = -1.0;
        a[1 + r + i][i] = 1.0;
        b[1 + r + i] = 1.0;
    }
    let a = CscMatrix::from(&a);
    let cones = [ZeroConeT(1), NonnegativeConeT(2 * r)];
    let settings = crate::precise_clarabel_settings()?;
    let mut solver = DefaultSolver::new(&p, &vec![0.0; cols], &a, &b, &cones, settings)
        .map_err(|e| format!("clarabel: {e:?}"))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            Ok(DVector::from_column_slice(&solver.solution.x[..r]))
        }
        status => Err(format!("the bounded weight QP did not solve ({status:?})")),
    }
}

/// The weight error of thesis eq. 2.55, `min_{c>0} ‖c ω̂ − ω‖ / ‖ω‖` (`c* = ⟨ω̂,ω⟩/‖ω̂‖²`;
/// 1 when `c* ≤ 0`), or with any sign of `c` when `signed` is false (the authors' code).
pub fn weight_error(estimate: &DVector<f64>, truth: &DVector<f64>, signed: bool) -> f64 {
    let (dot, sq) = (estimate.dot(truth), estimate.norm_squared());
    let norm = truth.norm();
    if sq == 0.0 || (signed && dot <= 0.0) {
        return 1.0;
    }
    (estimate * (dot / sq) - truth).norm() / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 6×4 matrix with kernel `[ω; λ] = [0.2, 0.3, 0.5, −1.7]`.
    fn with_kernel() -> (DMatrix<f64>, DVector<f64>) {
        let z = DVector::from_column_slice(&[0.2, 0.3, 0.5, -1.7]);
        let mut h = DMatrix::from_fn(6, 4, |i, j| ((i * 7 + j * 3) % 5) as f64 - 1.5 + j as f64);
        // Remove the component along z from every row.
        let zz = z.norm_squared();
        for mut row in h.row_iter_mut() {
            let c = row.dot(&z.transpose()) / zz;
            row -= z.transpose() * c;
        }
        (h, z)
    }

    #[test]
    fn every_solver_finds_the_kernel_weights_of_a_rank_deficient_matrix() {
        let (h, z) = with_kernel();
        let truth = z.rows(0, 3).clone_owned();
        for solver in [
            WeightSolver::LeastSquares,
            WeightSolver::NullVector,
            WeightSolver::Bounded,
        ] {
            let w = solver.solve(&h, 3).unwrap();
            let tol = if solver == WeightSolver::Bounded {
                1e-6
            } else {
                1e-12
            };
            assert!((&w - &truth).amax() <= tol, "{solver:?}: {w:?}");
        }
    }

    #[test]
    fn least_squares_meets_its_optimality_conditions_on_a_full_rank_matrix() {
        let (mut h, _) = with_kernel();
        h[(0, 0)] += 0.3;
        h[(5, 2)] -= 0.2;
        let w = WeightSolver::LeastSquares.solve(&h, 3).unwrap();
        // Optimal λ for this ω, then stationarity: HᵀH z ∥ a = [1, 1, 1, 0].
        let hn = &h / h.norm();
        let (h1, h2) = (hn.columns(0, 3), hn.columns(3, 1));
        let lambda = -(h2.tr_mul(&(h1 * &w)))[0] / h2.norm_squared();
        let z = DVector::from_column_slice(&[w[0], w[1], w[2], lambda]);
        let g = hn.tr_mul(&(&hn * &z));
        assert!(g[3].abs() <= 1e-12, "{g:?}");
        assert!(
            (g[0] - g[1]).abs() <= 1e-12 && (g[1] - g[2]).abs() <= 1e-12,
            "{g:?}"
        );
        assert!((w.sum() - 1.0).abs() <= 1e-14);
    }

    #[test]
    fn the_bounded_solve_keeps_the_weights_in_the_unit_box() {
        // Kernel weights [1.5, −0.5]: outside the box, so the QP lands on its boundary.
        let h = DMatrix::from_row_slice(2, 2, &[1.0, 3.0, 2.0, 6.0]);
        let w = WeightSolver::Bounded.solve(&h, 2).unwrap();
        assert!(
            w.iter().all(|&v| (-1e-8..=1.0 + 1e-8).contains(&v)),
            "{w:?}"
        );
        assert!((w.sum() - 1.0).abs() <= 1e-8);
        assert!((w[0] - 1.0).abs() <= 1e-6, "{w:?}");
    }

    #[test]
    fn weight_error_is_scale_free_and_one_for_opposite_directions() {
        let truth = DVector::from_column_slice(&[0.6, 0.3, 0.1]);
        assert!(weight_error(&(&truth * 7.0), &truth, true) <= 1e-15);
        assert_eq!(weight_error(&(&truth * -2.0), &truth, true), 1.0);
        assert!(weight_error(&(&truth * -2.0), &truth, false) <= 1e-15);
        let off = DVector::from_column_slice(&[0.6, 0.3, 0.2]);
        let e = weight_error(&off, &truth, true);
        assert!(e > 0.05 && e < 0.2, "{e}");
    }
}

//! The next guess θ_{k+1}: a centre of the polytope (spec ch. 5 §3.5 and §5.7).
//!
//! * [`mve`] — the maximum-volume inscribed ellipsoid (Lemma 5.4.1, the thesis's rule and the
//!   default): `min −log det B` s.t. `‖B a_i‖ + a_iᵀd ≤ c_i`, by a barrier method with Newton
//!   steps on `(vech B, d)`, in the coordinates of a given frame (the previous ellipsoid) with
//!   unit normals, so that the tiny polytopes of late iterations stay well-conditioned (spec
//!   §3.8.1: a generic conic solver failed there on the raw problem);
//! * [`chebyshev`] — the largest inscribed ball, one LP (clarabel);
//! * [`analytic`] — `argmin −Σ log(c_i − a_iᵀθ)`, Newton;
//! * [`gravity`] — the centre of gravity, estimated by hit-and-run sampling.
//!
//! Only the MVE centre carries the volume bound `Vol(Ω_k) ≤ (1 − 1/r)^k Vol(Ω₀)` (Lemma
//! 5.4.2); the others keep θ* inside (every cut still passes through the guess).

use super::polytope::{Ellipsoid, Polytope};
use nalgebra::{Cholesky, DMatrix, DVector};
use rand::Rng;

/// Why no centre was found.
#[derive(Clone, Debug, PartialEq)]
pub enum CentreError {
    /// The polytope has no interior (contradictory corrections, or a cut that misses the box).
    Empty {
        /// The radius of its largest inscribed ball (≤ 0 when empty).
        radius: f64,
    },
    /// The numerical method failed.
    Solver(String),
}

impl std::fmt::Display for CentreError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CentreError::Empty { radius } => write!(
                f,
                "the search polytope is empty (its largest inscribed ball has radius {radius:.3e}): the corrections contradict each other, or θ* lies outside the box Ω₀"
            ),
            CentreError::Solver(why) => write!(f, "{why}"),
        }
    }
}

/// Which centre the next guess is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CentreRule {
    /// Maximum-volume inscribed ellipsoid (the thesis's).
    Mve,
    /// Centre of the largest inscribed ball.
    Chebyshev,
    /// Analytic centre.
    Analytic,
    /// Centre of gravity by sampling.
    Gravity,
}

impl CentreRule {
    /// The names of the `centre` setting.
    pub const NAMES: [&'static str; 4] = ["mve", "chebyshev", "analytic", "gravity"];

    /// Parses a name of [`CentreRule::NAMES`].
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "mve" => Some(Self::Mve),
            "chebyshev" => Some(Self::Chebyshev),
            "analytic" => Some(Self::Analytic),
            "gravity" => Some(Self::Gravity),
            _ => None,
        }
    }
}

/// Below this inscribed radius (relative to the frame, where the previous ellipsoid is the unit
/// ball) a polytope counts as empty.
const EMPTY_RADIUS: f64 = 1e-12;

/// The largest ball inside `poly`: its centre and radius, by the LP
/// `max ρ` s.t. `a_iᵀθ + ρ‖a_i‖ ≤ c_i` (clarabel). Not affine-invariant: it depends on the
/// scaling of θ's coordinates. With `near` (an ellipsoid inside, e.g. the MVE), the LP is solved
/// about its centre in units of its largest semi-axis — a translation and a uniform scaling,
/// which move balls to balls — so that tiny polytopes stay well-conditioned.
pub fn chebyshev(
    poly: &Polytope,
    near: Option<&Ellipsoid>,
) -> Result<(DVector<f64>, f64), CentreError> {
    let Some(near) = near else {
        return largest_ball(poly);
    };
    let scale = near.b.clone().symmetric_eigenvalues().max();
    let frame = Ellipsoid::ball(near.d.clone(), scale);
    let (z, radius) = largest_ball(&poly.in_frame(&frame))?;
    Ok((&frame.b * z + &frame.d, radius * scale))
}

/// [`chebyshev`] in the polytope's own coordinates.
fn largest_ball(poly: &Polytope) -> Result<(DVector<f64>, f64), CentreError> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
    let r = poly.dim();
    let rows: Vec<Vec<f64>> = poly
        .rows()
        .map(|(a, _)| {
            let mut row: Vec<f64> = a.iter().copied().collect();
            row.push(a.norm());
            row
        })
        .collect();
    let b: Vec<f64> = poly.rows().map(|(_, c)| c).collect();
    let mut q = vec![0.0; r + 1];
    q[r] = -1.0;
    let settings = crate::precise_clarabel_settings().map_err(CentreError::Solver)?;
    let p = CscMatrix::zeros((r + 1, r + 1));
    let mut solver = DefaultSolver::new(
        &p,
        &q,
        &CscMatrix::from(&rows),
        &b,
        &[NonnegativeConeT(rows.len())],
        settings,
    )
    .map_err(|e| CentreError::Solver(format!("clarabel: {e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &solver.solution.x;
            Ok((DVector::from_column_slice(&x[..r]), x[r]))
        }
        status => Err(CentreError::Solver(format!(
            "the Chebyshev-centre LP did not solve ({status:?})"
        ))),
    }
}

/// The polytope in the coordinates of `frame` (or, without one, of its Chebyshev ball) with
/// unit normals, the frame, and a strictly interior ball there (a shrunk Chebyshev ball).
fn framed(
    poly: &Polytope,
    frame: Option<&Ellipsoid>,
) -> Result<(Polytope, Ellipsoid, Ellipsoid), CentreError> {
    let frame = match frame {
        Some(f) => f.clone(),
        None => {
            let (centre, radius) = largest_ball(poly)?;
            if radius <= 0.0 {
                return Err(CentreError::Empty { radius });
            }
            Ellipsoid::ball(centre, radius)
        }
    };
    let local = poly.in_frame(&frame);
    let (centre, radius) = largest_ball(&local)?;
    if radius <= EMPTY_RADIUS {
        // In the frame's units; in θ, about radius × the frame's size.
        return Err(CentreError::Empty {
            radius: radius * frame.log_det().exp().powf(1.0 / poly.dim() as f64),
        });
    }
    Ok((local, frame, Ellipsoid::ball(centre, 0.9 * radius)))
}

/// The maximum-volume ellipsoid inscribed in `poly`, computed in the coordinates of `frame`
/// (the previous ellipsoid; `None`: the polytope's Chebyshev ball).
///
/// Two passes along one central path: a rough one (duality gap `Barrier::ROUGH`) in the given
/// frame, then on to the exact gap in the frame of the rough ellipsoid — where the iterate is the
/// unit ball, however thin the polytope looked in the first frame (an off-centre cut of the
/// Chebyshev or analytic rules leaves one).
pub fn mve(poly: &Polytope, frame: Option<&Ellipsoid>) -> Result<Ellipsoid, CentreError> {
    let (local, frame, start) = framed(poly, frame)?;
    let (rough, t) = Barrier::new(&local).solve(start, 1.0, Barrier::ROUGH)?;
    let frame = frame.map(&rough);
    let local = poly.in_frame(&frame);
    let unit = Ellipsoid::ball(DVector::zeros(poly.dim()), 1.0);
    // In its own frame the rough ellipsoid is the unit ball, on the path at t (the barrier
    // changes by constants only under the change of coordinates and the rows' scaling).
    let (exact, _) = Barrier::new(&local).solve(unit, t, Barrier::GAP)?;
    Ok(frame.map(&exact))
}

/// The maximum-volume inscribed ellipsoid by clarabel, as a conic program (Lemma 5.4.1 with
/// log det through PSD and exponential cones): `max Σ u_i` s.t. `‖B a_i‖ ≤ c_i − a_iᵀd`
/// (second-order cones), `[[B, Z], [Zᵀ, diag Z]] ⪰ 0` with Z lower triangular, and
/// `e^{u_i} ≤ Z_ii` — whose optimum has `Σ u_i = log det B`. The reference the barrier method
/// is checked against; needs the `sdp` feature (clarabel's PSD cones, a system OpenBLAS).
#[cfg(feature = "sdp")]
pub fn mve_conic(poly: &Polytope) -> Result<Ellipsoid, CentreError> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSolver, ExponentialConeT, IPSolver, PSDTriangleConeT, SecondOrderConeT,
        SolverStatus, SupportedConeT,
    };
    let r = poly.dim();
    let upper: Vec<(usize, usize)> = (0..r).flat_map(|j| (j..r).map(move |k| (j, k))).collect();
    let p = upper.len();
    let beta = |j: usize, k: usize| {
        upper
            .iter()
            .position(|&e| e == (j.min(k), j.max(k)))
            .unwrap()
    };
    // Z's entries (i, j), i ≥ j, after β; then d, then u.
    let zeta = |i: usize, j: usize| p + upper.iter().position(|&e| e == (j, i)).unwrap();
    let (d0, u0, n) = (2 * p, 2 * p + r, 2 * p + 2 * r);
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut b = Vec::new();
    let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
    for (a, c) in poly.rows() {
        let mut row = vec![0.0; n];
        for j in 0..r {
            row[d0 + j] = a[j];
        }
        rows.push(row);
        b.push(c);
        for k in 0..r {
            // (B a)_k = Σ_j B_kj a_j.
            let mut row = vec![0.0; n];
            for j in 0..r {
                row[beta(k, j)] -= a[j];
            }
            rows.push(row);
            b.push(0.0);
        }
        cones.push(SecondOrderConeT(r + 1));
    }
    for col in 0..2 * r {
        for row_m in 0..=col {
            let var = match (row_m < r, col < r) {
                (true, true) => Some(beta(row_m, col)),
                (true, false) => (row_m >= col - r).then(|| zeta(row_m, col - r)),
                (false, false) => (row_m == col).then(|| zeta(row_m - r, row_m - r)),
                (false, true) => unreachable!("row ≤ col"),
            };
            let mut row = vec![0.0; n];
            if let Some(v) = var {
                row[v] = if row_m == col {
                    -1.0
                } else {
                    -std::f64::consts::SQRT_2
                };
            }
            rows.push(row);
            b.push(0.0);
        }
    }
    cones.push(PSDTriangleConeT(2 * r));
    for i in 0..r {
        let mut first = vec![0.0; n];
        first[u0 + i] = -1.0;
        let mut third = vec![0.0; n];
        third[zeta(i, i)] = -1.0;
        rows.extend([first, vec![0.0; n], third]);
        b.extend([0.0, 1.0, 0.0]);
        cones.push(ExponentialConeT());
    }
    let mut q = vec![0.0; n];
    q[u0..].fill(-1.0);
    let settings = crate::precise_clarabel_settings().map_err(CentreError::Solver)?;
    let mut solver = DefaultSolver::new(
        &CscMatrix::zeros((n, n)),
        &q,
        &CscMatrix::from(&rows),
        &b,
        &cones,
        settings,
    )
    .map_err(|e| CentreError::Solver(format!("clarabel: {e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &solver.solution.x;
            let shape = DMatrix::from_fn(r, r, |j, k| x[beta(j, k)]);
            Ok(Ellipsoid {
                b: shape,
                d: DVector::from_column_slice(&x[d0..d0 + r]),
            })
        }
        status => Err(CentreError::Solver(format!(
            "the MVE conic program did not solve ({status:?})"
        ))),
    }
}

/// The analytic centre `argmin −Σ log(c_i − a_iᵀθ)` of `poly` (Newton, in `frame`'s
/// coordinates; the centre does not depend on them nor on the rows' scaling).
pub fn analytic(poly: &Polytope, frame: Option<&Ellipsoid>) -> Result<DVector<f64>, CentreError> {
    let (local, frame, start) = framed(poly, frame)?;
    let mut z = start.d;
    let slacks =
        |z: &DVector<f64>| -> Vec<f64> { local.rows().map(|(a, c)| c - a.dot(z)).collect() };
    let value = |s: &[f64]| -> f64 { -s.iter().map(|v| v.ln()).sum::<f64>() };
    let r = poly.dim();
    for _ in 0..200 {
        let s = slacks(&z);
        let mut grad = DVector::zeros(r);
        let mut hess = DMatrix::zeros(r, r);
        for ((a, _), &si) in local.rows().zip(&s) {
            grad += a / si;
            hess += a * a.transpose() / (si * si);
        }
        let step = Cholesky::new(hess)
            .ok_or_else(|| CentreError::Solver("the analytic centre's Hessian is singular".into()))?
            .solve(&-&grad);
        let decrement = -grad.dot(&step);
        let (f0, mut alpha) = (value(&s), 1.0);
        // In the quadratic region the full step squares the error, and the objective's rounding
        // would hide any further decrease from the line search.
        if decrement <= 1e-12 * (1.0 + f0.abs()) || at_rounding(&step, &z) {
            let next = &z + &step;
            let inside = slacks(&next).iter().all(|&v| v > 0.0);
            return Ok(&frame.b * if inside { next } else { z } + &frame.d);
        }
        loop {
            let next = &z + &step * alpha;
            let sn = slacks(&next);
            if sn.iter().all(|&v| v > 0.0) && value(&sn) <= f0 - 0.25 * alpha * decrement {
                z = next;
                break;
            }
            alpha *= 0.5;
            if alpha < 1e-12 {
                return Ok(&frame.b * z + &frame.d);
            }
        }
    }
    Err(CentreError::Solver(
        "the analytic centre's Newton method did not converge in 200 steps".into(),
    ))
}

/// The centre of gravity of `poly`, estimated as the mean of `samples` hit-and-run samples
/// (after as many burn-in steps) started in the interior, in `frame`'s coordinates.
pub fn gravity(
    poly: &Polytope,
    frame: Option<&Ellipsoid>,
    samples: usize,
    rng: &mut impl Rng,
) -> Result<DVector<f64>, CentreError> {
    let (local, frame, start) = framed(poly, frame)?;
    let r = poly.dim();
    let mut z = start.d;
    let mut sum = DVector::zeros(r);
    for i in 0..2 * samples.max(1) {
        let mut dir = DVector::from_fn(r, |_, _| rng.sample::<f64, _>(rand_distr::StandardNormal));
        dir /= dir.norm().max(f64::MIN_POSITIVE);
        // The chord {z + s·dir}: each row bounds s on one side.
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for (a, c) in local.rows() {
            let (slope, room) = (a.dot(&dir), c - a.dot(&z));
            if slope > 0.0 {
                hi = hi.min(room / slope);
            } else if slope < 0.0 {
                lo = lo.max(room / slope);
            }
        }
        if lo < hi && lo.is_finite() && hi.is_finite() {
            z += &dir * rng.random_range(lo..hi);
        }
        if i >= samples.max(1) {
            sum += &z;
        }
    }
    Ok(&frame.b * (sum / samples.max(1) as f64) + &frame.d)
}

/// Whether a Newton `step` from `z` is at the level of `z`'s rounding errors.
fn at_rounding(step: &DVector<f64>, z: &DVector<f64>) -> bool {
    step.amax() <= 1e-13 * (1.0 + z.amax())
}

/// The barrier method for the MVE of a polytope with unit normals: minimizes
/// `t·(−log det B) − Σ log(c_i − a_iᵀd − ‖B a_i‖)` over `(β = vech B, d)` for t growing tenfold
/// until the duality gap `M/t` is below [`Barrier::GAP`].
struct Barrier<'a> {
    poly: &'a Polytope,
    r: usize,
    /// `(j, k)`, `j ≤ k`, of each entry of `β`.
    pairs: Vec<(usize, usize)>,
    /// Per row, `M_i = ∂(B a_i)/∂β` and `M_iᵀM_i` (constant: B a_i is linear in β).
    jacobians: Vec<(DMatrix<f64>, DMatrix<f64>)>,
}

impl<'a> Barrier<'a> {
    /// The central path is followed until `M/t` is below this (in the frame's units).
    const GAP: f64 = 1e-9;
    /// The gap of the first, rough pass.
    const ROUGH: f64 = 1e-3;
    /// Factor of t between centring steps.
    const GROWTH: f64 = 10.0;

    fn new(poly: &'a Polytope) -> Self {
        let r = poly.dim();
        let pairs: Vec<(usize, usize)> = (0..r).flat_map(|j| (j..r).map(move |k| (j, k))).collect();
        let jacobian = |a: &DVector<f64>| {
            let mut m = DMatrix::zeros(r, pairs.len());
            for (col, &(j, k)) in pairs.iter().enumerate() {
                m[(j, col)] += a[k];
                if j != k {
                    m[(k, col)] += a[j];
                }
            }
            let gram = m.tr_mul(&m);
            (m, gram)
        };
        let jacobians = poly.rows().map(|(a, _)| jacobian(a)).collect();
        Self {
            poly,
            r,
            pairs,
            jacobians,
        }
    }

    fn shape(&self, beta: &[f64]) -> DMatrix<f64> {
        let mut b = DMatrix::zeros(self.r, self.r);
        for (&(j, k), &v) in self.pairs.iter().zip(beta) {
            b[(j, k)] = v;
            b[(k, j)] = v;
        }
        b
    }

    /// The barrier objective at (β, d), or `None` outside the domain (B not positive definite
    /// or a slack ≤ 0).
    fn value(&self, t: f64, z: &DVector<f64>) -> Option<f64> {
        let p = self.pairs.len();
        let b = self.shape(&z.as_slice()[..p]);
        let chol = Cholesky::new(b.clone())?;
        let d = z.rows(p, self.r);
        let mut f = -t * 2.0 * chol.l().diagonal().map(f64::ln).sum();
        for (a, c) in self.poly.rows() {
            let s = c - a.dot(&d) - (&b * a).norm();
            if s <= 0.0 {
                return None;
            }
            f -= s.ln();
        }
        Some(f)
    }

    /// Gradient and Hessian of the barrier objective at an interior (β, d).
    fn expand(&self, t: f64, z: &DVector<f64>) -> (DVector<f64>, DMatrix<f64>) {
        let (p, r) = (self.pairs.len(), self.r);
        let b = self.shape(&z.as_slice()[..p]);
        let w = b
            .clone()
            .try_inverse()
            .expect("B is positive definite inside the domain");
        let d = z.rows(p, r).into_owned();
        let mut grad = DVector::zeros(p + r);
        let mut hess = DMatrix::zeros(p + r, p + r);
        // −t log det B: gradient −t tr(W E_a), Hessian t tr(W E_a W E_b).
        let twice = |j: usize, k: usize| if j == k { 1.0 } else { 2.0 };
        for (ia, &(j, k)) in self.pairs.iter().enumerate() {
            grad[ia] -= t * twice(j, k) * w[(j, k)];
            for (ib, &(l, m)) in self.pairs.iter().enumerate() {
                let wewv = if j == k {
                    w[(l, j)] * w[(j, m)]
                } else {
                    w[(l, j)] * w[(k, m)] + w[(l, k)] * w[(j, m)]
                };
                hess[(ia, ib)] += t * twice(l, m) * wewv;
            }
        }
        let mut dg = DVector::zeros(p + r);
        for ((a, c), (jac, gram)) in self.poly.rows().zip(&self.jacobians) {
            let v = &b * a;
            let norm = v.norm();
            let s = c - a.dot(&d) - norm;
            // g = aᵀd + ‖Ba‖: ∇g = (Mᵀv/‖v‖, a), ∇²g = Mᵀ(I − uuᵀ)M/‖v‖ in the β block.
            let mu = jac.tr_mul(&(&v / norm));
            dg.rows_mut(0, p).copy_from(&mu);
            dg.rows_mut(p, r).copy_from(a);
            grad.axpy(1.0 / s, &dg, 1.0);
            hess.ger(1.0 / (s * s), &dg, &dg, 1.0);
            let mut block = hess.view_mut((0, 0), (p, p));
            let scale = 1.0 / (norm * s);
            block.zip_apply(gram, |x, g| *x += scale * g);
            block.ger(-scale, &mu, &mu, 1.0);
        }
        (grad, hess)
    }

    /// Follows the central path from the interior ellipsoid `start` at `t` until the gap is
    /// `gap`; returns the ellipsoid and the last t.
    fn solve(
        &self,
        start: Ellipsoid,
        mut t: f64,
        gap: f64,
    ) -> Result<(Ellipsoid, f64), CentreError> {
        let (p, r) = (self.pairs.len(), self.r);
        let mut z = DVector::zeros(p + r);
        for (i, &(j, k)) in self.pairs.iter().enumerate() {
            z[i] = start.b[(j, k)];
        }
        z.rows_mut(p, r).copy_from(&start.d);
        if self.value(t, &z).is_none() {
            return Err(CentreError::Solver(
                "the MVE barrier's start is not strictly inside the polytope".into(),
            ));
        }
        let rows = self.poly.len() as f64;
        loop {
            self.centre(t, &mut z)?;
            if rows / t < gap {
                break;
            }
            t *= Self::GROWTH;
        }
        let e = Ellipsoid {
            b: self.shape(&z.as_slice()[..p]),
            d: z.rows(p, r).into_owned(),
        };
        Ok((e, t))
    }

    /// Newton's method on the barrier objective at `t` (damped, staying in the domain).
    fn centre(&self, t: f64, z: &mut DVector<f64>) -> Result<(), CentreError> {
        for _ in 0..100 {
            let (grad, hess) = self.expand(t, z);
            let Some(chol) = Cholesky::new(hess) else {
                return Err(CentreError::Solver(
                    "the MVE barrier's Hessian lost definiteness".into(),
                ));
            };
            let step = chol.solve(&-&grad);
            let decrement = -grad.dot(&step);
            let f0 = self.value(t, z).expect("the iterate is interior");
            // Inside the quadratic region: take the full step (its error is the square of
            // this one's) and stop; the objective's rounding hides any further decrease.
            if decrement <= 1e-10 * (1.0 + f0.abs()) || at_rounding(&step, z) {
                let next = &*z + &step;
                if self.value(t, &next).is_some() {
                    *z = next;
                }
                return Ok(());
            }
            let mut alpha = 1.0;
            loop {
                let next = &*z + &step * alpha;
                if let Some(f) = self.value(t, &next) {
                    if f <= f0 - 0.25 * alpha * decrement {
                        *z = next;
                        break;
                    }
                }
                alpha *= 0.5;
                if alpha < 1e-14 && decrement <= 1e-6 * (1.0 + f0.abs()) {
                    // Close to the centre, the barrier's conditioning hides the last digits.
                    return Ok(());
                }
                if alpha < 1e-14 {
                    return Err(CentreError::Solver(format!(
                        "the MVE barrier's line search stalled at t = {t:.1e} (Newton decrement {decrement:.2e})"
                    )));
                }
            }
        }
        Err(CentreError::Solver(format!(
            "the MVE barrier's Newton method did not converge in 100 steps at t = {t:.1e}"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn v(x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(x)
    }

    fn close(a: &DVector<f64>, b: &[f64], tol: f64) -> bool {
        (a - v(b)).amax() <= tol * (1.0 + v(b).amax())
    }

    #[test]
    fn a_box_has_its_centre_and_half_widths() {
        // Spec T5-4 (a), (c): the boxes of eqs. 5.54 and 5.60 give θ_1 of Tables 5.2 and 5.4.
        let (lo, hi) = ([0.0, -3.0, 0.0, -3.0, 0.0], [1.0, 3.0, 1.0, 3.0, 0.5]);
        let e = mve(&Polytope::boxed(&lo, &hi).unwrap(), None).unwrap();
        assert!(close(&e.d, &[0.5, 0.0, 0.5, 0.0, 0.25], 1e-7), "{}", e.d);
        let half = DMatrix::from_diagonal(&v(&[0.5, 3.0, 0.5, 3.0, 0.25]));
        assert!((&e.b - half).amax() < 1e-7, "{}", e.b);
        let quad = Polytope::boxed(
            &[0.0, -8.0, 0.0, -8.0, 0.0, -8.0, 0.0],
            &[1.0, 8.0, 1.0, 8.0, 1.0, 8.0, 0.5],
        )
        .unwrap();
        let e = mve(&quad, None).unwrap();
        assert!(
            close(&e.d, &[0.5, 0.0, 0.5, 0.0, 0.5, 0.0, 0.25], 1e-7),
            "{}",
            e.d
        );
    }

    #[test]
    fn a_halved_square_and_a_triangle_match_their_closed_forms() {
        // Spec T5-4 (b): the unit square cut by θ1 ≤ 0.5.
        let mut p = Polytope::boxed(&[0.0, 0.0], &[1.0, 1.0]).unwrap();
        p.push(v(&[1.0, 0.0]), 0.5);
        let e = mve(&p, None).unwrap();
        assert!(close(&e.d, &[0.25, 0.5], 1e-7), "{}", e.d);
        assert!((&e.b - DMatrix::from_diagonal(&v(&[0.25, 0.5]))).amax() < 1e-7);
        // (g): the triangle (0,0), (1,0), (0,1): the Steiner inellipse, centre (1/3, 1/3),
        // semi-axes 1/√6 and 1/(3√2).
        let mut t = Polytope::boxed(&[0.0, 0.0], &[2.0, 2.0]).unwrap();
        t.push(v(&[1.0, 1.0]), 1.0);
        let e = mve(&t, None).unwrap();
        assert!(close(&e.d, &[1.0 / 3.0, 1.0 / 3.0], 1e-7), "{}", e.d);
        let mut axes: Vec<f64> =
            e.b.clone()
                .symmetric_eigenvalues()
                .iter()
                .copied()
                .collect();
        axes.sort_by(f64::total_cmp);
        assert!(
            (axes[0] - 1.0 / (3.0 * 2f64.sqrt())).abs() < 1e-7,
            "{axes:?}"
        );
        assert!((axes[1] - 1.0 / 6f64.sqrt()).abs() < 1e-7, "{axes:?}");
        assert!(e.excess(&t) <= 1e-7);
    }

    /// A random polytope: a box cut by `cuts` half-spaces through points near its centre.
    fn random_polytope(r: usize, cuts: usize, rng: &mut rand::rngs::StdRng) -> Polytope {
        let mut p = Polytope::boxed(&vec![-1.0; r], &vec![1.0; r]).unwrap();
        for _ in 0..cuts {
            let a = DVector::from_fn(r, |_, _| rng.random_range(-1.0..1.0));
            let at = DVector::from_fn(r, |_, _| rng.random_range(-0.2..0.2));
            let c = a.dot(&at);
            p.push(a, c);
        }
        p
    }

    #[test]
    fn the_mve_is_affine_invariant_and_inscribed() {
        // Spec T5-4 (d), (e): the MVE of T·Ω + t is T·E + t.
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for r in [2, 3, 5] {
            let p = random_polytope(r, 4, &mut rng);
            let e = mve(&p, None).unwrap();
            assert!(e.excess(&p) <= 1e-7, "r = {r}: excess {}", e.excess(&p));
            let tm = DMatrix::from_fn(r, r, |i, j| {
                f64::from(u8::from(i == j)) * 2.0 + rng.random_range(-0.5..0.5)
            });
            let shift = DVector::from_fn(r, |_, _| rng.random_range(-3.0..3.0));
            // {a'θ ≤ c} maps to {(T⁻ᵀa)'θ' ≤ c + (T⁻ᵀa)'t} under θ' = Tθ + t.
            let tinv_t = tm.clone().try_inverse().unwrap().transpose();
            let mut q = Polytope::boxed(&vec![-1e3; r], &vec![1e3; r]).unwrap();
            for (a, c) in p.rows() {
                let a2 = &tinv_t * a;
                let c2 = c + a2.dot(&shift);
                q.push(a2, c2);
            }
            let e2 = mve(&q, None).unwrap();
            let want = &tm * &e.d + &shift;
            assert!(
                (&e2.d - &want).amax() < 1e-6 * (1.0 + want.amax()),
                "r = {r}"
            );
            assert!((e2.log_det() - e.log_det() - tm.determinant().abs().ln()).abs() < 1e-6);
        }
    }

    /// The KKT residual of an MVE `e` of `poly` (Lemma 5.4.1's problem): multipliers λ ≥ 0 on
    /// the touching faces with `Σ λ_i a_i = 0` and `B⁻¹ = Σ λ_i (u_i a_iᵀ + a_i u_iᵀ)/2`,
    /// `u_i = B a_i/‖B a_i‖`, fitted by least squares; returns the residual relative to
    /// ‖B⁻¹‖ and the smallest λ relative to the largest.
    fn kkt_residual(poly: &Polytope, e: &Ellipsoid) -> (f64, f64) {
        let r = poly.dim();
        let w = e.b.clone().try_inverse().unwrap();
        let pairs: Vec<(usize, usize)> = (0..r).flat_map(|j| (j..r).map(move |k| (j, k))).collect();
        let active: Vec<(&DVector<f64>, f64)> = poly
            .rows()
            .filter(|(a, c)| ((&e.b * *a).norm() + a.dot(&e.d) - c).abs() <= 1e-6 * a.norm())
            .collect();
        let rows = r + pairs.len();
        let mut m = DMatrix::zeros(rows, active.len());
        let mut rhs = DVector::zeros(rows);
        for (col, (a, _)) in active.iter().enumerate() {
            let u = &e.b * *a / (&e.b * *a).norm();
            for i in 0..r {
                m[(i, col)] = a[i];
            }
            for (p, &(j, k)) in pairs.iter().enumerate() {
                m[(r + p, col)] = 0.5 * (u[j] * a[k] + a[j] * u[k]);
            }
        }
        for (p, &(j, k)) in pairs.iter().enumerate() {
            rhs[r + p] = w[(j, k)];
        }
        let lambda = m.clone().svd(true, true).solve(&rhs, 1e-14).unwrap();
        let residual = (&m * &lambda - &rhs).norm() / rhs.norm();
        (residual, lambda.min() / lambda.max())
    }

    #[test]
    fn the_mve_satisfies_its_optimality_conditions_on_random_polytopes() {
        // The optimality certificate of Lemma 5.4.1's convex program, independent of how the
        // ellipsoid was found (spec T5-4 (f) asks for a reference conic solver; the KKT
        // conditions are what such a solver certifies).
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (mut worst, mut solved): (f64, usize) = (0.0, 0);
        for r in 2..=7 {
            for _ in 0..10 {
                let p = random_polytope(r, r + 3, &mut rng);
                // Random cuts may leave nothing: those are the empty-polytope test's.
                let Ok(e) = mve(&p, None) else { continue };
                solved += 1;
                let (residual, min_lambda) = kkt_residual(&p, &e);
                assert!(residual < 1e-6, "r = {r}: KKT residual {residual:e}");
                assert!(
                    min_lambda > -1e-8,
                    "r = {r}: a negative multiplier ({min_lambda})"
                );
                worst = worst.max(residual);
            }
        }
        assert!(solved >= 30, "{solved} of 60 random polytopes non-empty");
        eprintln!(
            "largest relative KKT residual of the MVE, r = 2 … 7: {worst:.1e} ({solved} polytopes)"
        );
    }

    #[test]
    fn long_runs_of_cuts_through_the_centre_stay_solvable() {
        // As the cutting-plane loop cuts: 100 cuts through the successive MVE centres of the
        // box [0, 4]⁵ (the arm's Ω₀), each solved in the previous ellipsoid's frame; the volume
        // proxy falls every time.
        let r = 5;
        let mut poly = Polytope::boxed(&vec![0.0; r], &vec![4.0; r]).unwrap();
        let mut e = mve(&poly, None).unwrap();
        for k in 0..100 {
            let a = DVector::from_fn(r, |i, _| ((k * 7 + i * 3) as f64 * 0.9).sin());
            let c = a.dot(&e.d);
            poly.push(a, c);
            let next = mve(&poly, Some(&e)).unwrap_or_else(|err| panic!("cut {k}: {err}"));
            assert!(next.log_det() < e.log_det(), "cut {k}");
            // Inscribed, to 1e-9 of the ellipsoid's mean semi-axis (and θ's rounding, 1e-14).
            let size = (next.log_det() / r as f64).exp();
            let excess = next.excess(&poly);
            assert!(
                excess <= 1e-9 * size + 1e-14,
                "cut {k}: {excess:e} of {size:e}"
            );
            e = next;
        }
    }

    #[cfg(feature = "sdp")]
    #[test]
    fn the_barrier_mve_agrees_with_clarabels_conic_program() {
        // Spec T5-4 (f): random polytopes in [−1, 1]^r, r ≤ 7: centres and shapes to 1e-6.
        let mut rng = rand::rngs::StdRng::seed_from_u64(23);
        let (mut compared, mut worst) = (0, 0.0_f64);
        for r in 2..=7 {
            for _ in 0..6 {
                let p = random_polytope(r, r + 3, &mut rng);
                let Ok(ours) = mve(&p, None) else { continue };
                let reference = mve_conic(&p).unwrap();
                let gap = (&ours.d - &reference.d)
                    .amax()
                    .max((&ours.b - &reference.b).amax());
                assert!(gap <= 1e-6, "r = {r}: {gap:e}");
                worst = worst.max(gap);
                compared += 1;
            }
        }
        eprintln!("barrier MVE against clarabel: largest difference {worst:.1e} over {compared} polytopes");
        assert!(compared >= 20, "{compared}");
        let boxed = Polytope::boxed(&[0.0, -3.0, 0.0], &[1.0, 3.0, 0.5]).unwrap();
        let e = mve_conic(&boxed).unwrap();
        assert!(close(&e.d, &[0.5, 0.0, 0.25], 1e-6), "{}", e.d);
    }

    #[test]
    fn tiny_polytopes_are_solved_in_the_previous_ellipsoids_frame() {
        // Spec T5-4 (h): a polytope of diameter 1e-4 inside a box of size 10.
        let mut p = Polytope::boxed(&[-5.0, -5.0, -5.0], &[5.0, 5.0, 5.0]).unwrap();
        let centre = v(&[1.234, -2.5, 0.75]);
        for (i, w) in [(0, 4e-5), (1, 5e-5), (2, 3e-5)] {
            let mut e = v(&[0.0, 0.0, 0.0]);
            e[i] = 1.0;
            p.push(e.clone(), centre[i] + w);
            p.push(-e, -(centre[i] - w));
        }
        let frame = Ellipsoid::ball(centre.clone(), 1e-4);
        let e = mve(&p, Some(&frame)).unwrap();
        assert!((&e.d - &centre).amax() < 1e-11, "{}", e.d);
        let half = DMatrix::from_diagonal(&v(&[4e-5, 5e-5, 3e-5]));
        assert!((&e.b - half).amax() < 1e-11);
        // Without the frame too (its Chebyshev ball is found first).
        assert!((&mve(&p, None).unwrap().d - &centre).amax() < 1e-11);
    }

    #[test]
    fn cuts_through_the_mve_centre_remove_half_the_ellipsoid_but_not_always_half_the_area() {
        // Spec T5-5 on exact polygon areas. What holds for any cut through the centre of an
        // inscribed ellipsoid E: it removes at least half of E, Vol(Ω_k) ≤ Vol(Ω_{k−1}) − ½Vol(E).
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut worst: f64 = 0.0;
        for _ in 0..50 {
            let mut p = Polytope::boxed(&[-1.0, -2.0], &[3.0, 1.0]).unwrap();
            let mut area = 12.0;
            let mut frame: Option<Ellipsoid> = None;
            for _ in 0..8 {
                let e = mve(&p, frame.as_ref()).unwrap();
                let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let a = v(&[angle.cos(), angle.sin()]);
                let c = a.dot(&e.d);
                p.push(a, c);
                let next = polygon_area(&p);
                let half_ellipse = 0.5 * std::f64::consts::PI * e.log_det().exp();
                assert!(
                    next <= (area - half_ellipse) * (1.0 + 1e-9),
                    "{next} > {area} − {half_ellipse}"
                );
                worst = worst.max(next / area);
                area = next;
                frame = Some(e);
            }
        }
        eprintln!("largest area kept by one cut through the MVE centre: {worst:.4}");
        // Lemma 5.4.2's factor 1 − 1/r = ½ (r = 2) is not a bound: the triangle's MVE centre is
        // its centroid, and the cut through it parallel to a side keeps 5/9 of the area.
        let mut t = Polytope::boxed(&[0.0, 0.0], &[2.0, 2.0]).unwrap();
        t.push(v(&[1.0, 1.0]), 1.0);
        let e = mve(&t, None).unwrap();
        t.push(v(&[1.0, 0.0]), e.d[0]);
        assert!((polygon_area(&t) / 0.5 - 5.0 / 9.0).abs() < 1e-6);
    }

    /// The area of a bounded 2-D polytope, by clipping a large square with each half-plane.
    fn polygon_area(p: &Polytope) -> f64 {
        let mut poly = vec![[-1e3, -1e3], [1e3, -1e3], [1e3, 1e3], [-1e3, 1e3]];
        for (a, c) in p.rows() {
            let side = |q: &[f64; 2]| a[0] * q[0] + a[1] * q[1] - c;
            let mut out = Vec::new();
            for i in 0..poly.len() {
                let (s, e) = (poly[i], poly[(i + 1) % poly.len()]);
                let (fs, fe) = (side(&s), side(&e));
                if fs <= 0.0 {
                    out.push(s);
                }
                if (fs <= 0.0) != (fe <= 0.0) {
                    let w = fs / (fs - fe);
                    out.push([s[0] + w * (e[0] - s[0]), s[1] + w * (e[1] - s[1])]);
                }
            }
            poly = out;
        }
        let n = poly.len();
        (0..n)
            .map(|i| {
                let (a, b) = (poly[i], poly[(i + 1) % n]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            .abs()
            / 2.0
    }

    #[test]
    fn the_other_centres_on_closed_form_cases() {
        // Spec T5-12. A 4 × 1 rectangle: every centre is its centre; the Chebyshev radius is ½.
        let rect = Polytope::boxed(&[0.0, 0.0], &[4.0, 1.0]).unwrap();
        let (c, radius) = chebyshev(&rect, None).unwrap();
        assert!(
            (radius - 0.5).abs() < 1e-8 && (c[1] - 0.5).abs() < 1e-8,
            "{c} {radius}"
        );
        assert!(close(&analytic(&rect, None).unwrap(), &[2.0, 0.5], 1e-9));
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let g = gravity(&rect, None, 20_000, &mut rng).unwrap();
        assert!(close(&g, &[2.0, 0.5], 0.03), "{g}");
        // The triangle: centroid (1/3, 1/3), and by symmetry the analytic centre on the diagonal
        // (for the three faces, (1/3, 1/3) as well).
        let mut t = Polytope::boxed(&[0.0, 0.0], &[2.0, 2.0]).unwrap();
        t.push(v(&[1.0, 1.0]), 1.0);
        let g = gravity(&t, None, 20_000, &mut rng).unwrap();
        assert!(close(&g, &[1.0 / 3.0, 1.0 / 3.0], 0.03), "{g}");
        let inradius = 1.0 / (2.0 + 2f64.sqrt());
        let mve_t = mve(&t, None).unwrap();
        for near in [None, Some(&mve_t)] {
            let (c, radius) = chebyshev(&t, near).unwrap();
            assert!((radius - inradius).abs() < 1e-8 && (c[0] - inradius).abs() < 1e-8);
        }
    }

    #[test]
    fn an_empty_polytope_is_reported_as_empty() {
        let mut p = Polytope::boxed(&[0.0, 0.0], &[1.0, 1.0]).unwrap();
        p.push(v(&[1.0, 0.0]), -0.5);
        for result in [mve(&p, None).map(|e| e.d), analytic(&p, None)] {
            assert!(
                matches!(result, Err(CentreError::Empty { .. })),
                "{result:?}"
            );
        }
    }
}

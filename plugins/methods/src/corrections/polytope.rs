//! The search set of the cutting-plane method: a polytope `{θ : a_iᵀθ ≤ c_i}` (the box Ω₀
//! and one half-space per correction, spec ch. 5 §3.4) and the ellipsoids inscribed in it.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// A polytope `{θ ∈ Rʳ : a_iᵀθ ≤ c_i, i = 1..M}` (strict cuts are closed: spec §3.10 item 6).
#[derive(Clone, Debug, PartialEq)]
pub struct Polytope {
    normals: Vec<DVector<f64>>,
    offsets: Vec<f64>,
}

impl Polytope {
    /// The box `lower ≤ θ ≤ upper` (Ω₀, eq. 5.21). The error names the first index with
    /// `lower ≥ upper` or a non-finite bound.
    pub fn boxed(lower: &[f64], upper: &[f64]) -> Result<Self, String> {
        if lower.len() != upper.len() || lower.is_empty() {
            return Err(format!(
                "the box needs as many lower as upper bounds, at least one (got {} and {})",
                lower.len(),
                upper.len()
            ));
        }
        let r = lower.len();
        let mut out = Self {
            normals: Vec::with_capacity(2 * r),
            offsets: Vec::with_capacity(2 * r),
        };
        for (i, (&lo, &hi)) in lower.iter().zip(upper).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!(
                    "entry {i}: the box [{lo}, {hi}] is empty (each lower bound must be finite and below its upper bound)"
                ));
            }
            let e = DVector::from_fn(r, |j, _| f64::from(u8::from(j == i)));
            out.push(e.clone(), hi);
            out.push(-e, -lo);
        }
        Ok(out)
    }

    /// Adds the half-space `aᵀθ ≤ c`.
    ///
    /// # Panics
    /// If `a` has the wrong dimension (callers build it from the polytope's own θ).
    pub fn push(&mut self, a: DVector<f64>, c: f64) {
        if let Some(first) = self.normals.first() {
            assert_eq!(first.len(), a.len(), "half-space of another dimension");
        }
        self.normals.push(a);
        self.offsets.push(c);
    }

    /// Adds the cut `hᵀθ + b ≤ 0` of a correction (eq. 5.22).
    pub fn cut(&mut self, h: &DVector<f64>, b: f64) {
        self.push(h.clone(), -b);
    }

    /// Dimension r.
    pub fn dim(&self) -> usize {
        self.normals.first().map_or(0, |a| a.len())
    }

    /// Number of half-spaces M.
    pub fn len(&self) -> usize {
        self.normals.len()
    }

    /// Whether it has no half-space.
    pub fn is_empty(&self) -> bool {
        self.normals.is_empty()
    }

    /// The half-spaces `(a_i, c_i)`.
    pub fn rows(&self) -> impl Iterator<Item = (&DVector<f64>, f64)> {
        self.normals.iter().zip(self.offsets.iter().copied())
    }

    /// `max_i (a_iᵀθ − c_i)/‖a_i‖`: ≤ 0 inside, the distance past the farthest face outside.
    pub fn violation(&self, theta: &DVector<f64>) -> f64 {
        self.rows()
            .map(|(a, c)| (a.dot(theta) - c) / a.norm().max(f64::MIN_POSITIVE))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The same polytope in the coordinates `z` of `frame` (`θ = B z + d`), each row scaled to
    /// a unit normal. Rows whose normal vanishes in the frame are dropped (they bound nothing).
    pub fn in_frame(&self, frame: &Ellipsoid) -> Polytope {
        let mut out = Polytope {
            normals: Vec::with_capacity(self.len()),
            offsets: Vec::with_capacity(self.len()),
        };
        for (a, c) in self.rows() {
            let az = &frame.b * a;
            let norm = az.norm();
            if norm > 0.0 {
                out.push(az / norm, (c - a.dot(&frame.d)) / norm);
            }
        }
        out
    }
}

/// An ellipsoid `{B u + d : ‖u‖ ≤ 1}` with `B` symmetric positive definite.
#[derive(Clone, Debug, PartialEq)]
pub struct Ellipsoid {
    /// The shape `B`.
    pub b: DMatrix<f64>,
    /// The centre `d`.
    pub d: DVector<f64>,
}

impl Ellipsoid {
    /// The ball of `radius` about `centre`.
    pub fn ball(centre: DVector<f64>, radius: f64) -> Self {
        let r = centre.len();
        Self {
            b: DMatrix::identity(r, r) * radius,
            d: centre,
        }
    }

    /// `log det B`, the log-volume up to the unit ball's `log Vol(B₁)`.
    pub fn log_det(&self) -> f64 {
        SymmetricEigen::new(self.b.clone())
            .eigenvalues
            .iter()
            .map(|v| v.ln())
            .sum()
    }

    /// How far it reaches past `poly`: `max_i ‖B a_i‖ + a_iᵀd − c_i`, each row scaled to a
    /// unit normal (≤ 0: inscribed).
    pub fn excess(&self, poly: &Polytope) -> f64 {
        poly.rows()
            .map(|(a, c)| {
                let norm = a.norm().max(f64::MIN_POSITIVE);
                ((&self.b * a).norm() + a.dot(&self.d) - c) / norm
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The ellipsoid `inner` given in the coordinates of `self` (`θ = B z + d`) in θ:
    /// `{B(B_z u + d_z) + d}` = `{(B B_z² B)^{1/2} u + B d_z + d}`.
    pub fn map(&self, inner: &Ellipsoid) -> Ellipsoid {
        let shape = &self.b * &inner.b;
        Ellipsoid {
            b: symmetric_sqrt(&(&shape * shape.transpose())),
            d: &self.b * &inner.d + &self.d,
        }
    }
}

/// The symmetric square root of a symmetric positive semi-definite matrix.
fn symmetric_sqrt(m: &DMatrix<f64>) -> DMatrix<f64> {
    let sym = (m + m.transpose()) * 0.5;
    let eig = SymmetricEigen::new(sym);
    let roots = eig.eigenvalues.map(|v| v.max(0.0).sqrt());
    &eig.eigenvectors * DMatrix::from_diagonal(&roots) * eig.eigenvectors.transpose()
}

/// The bound of Theorem 5.4.1 on the number of corrections, `K = ⌈r ln(R/ε) / −ln(1 − 1/r)⌉`
/// (eq. 5.39), for `r ≥ 2`, `R > ε > 0`; `None` otherwise (for r = 1 the volume factor
/// 1 − 1/r is 0: one cut through the centre halves an interval, and the bound is
/// `⌈log₂(R/ε)⌉`, which this returns).
pub fn iteration_bound(r: usize, radius: f64, epsilon: f64) -> Option<usize> {
    if !(epsilon > 0.0 && radius > epsilon && r >= 1) {
        return None;
    }
    let k = match r {
        1 => (radius / epsilon).log2(),
        _ => r as f64 * (radius / epsilon).ln() / -(1.0 - 1.0 / r as f64).ln(),
    };
    Some(k.ceil() as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thesis_bounds_are_55_and_83() {
        // Spec T5-6: the pendulum (r = 4, R = 5) and the arm (r = 5, R = 4) at ε = 0.1.
        assert_eq!(iteration_bound(4, 5.0, 0.1), Some(55));
        assert_eq!(iteration_bound(5, 4.0, 0.1), Some(83));
        assert_eq!(iteration_bound(3, 0.1, 0.1), None);
    }

    #[test]
    fn boxes_refuse_empty_entries() {
        let err = Polytope::boxed(&[0.0, 1.0], &[1.0, 1.0]).unwrap_err();
        assert!(err.contains("entry 1"), "{err}");
        assert!(Polytope::boxed(&[0.0], &[f64::NAN]).is_err());
        let p = Polytope::boxed(&[0.0, -1.0], &[2.0, 1.0]).unwrap();
        assert_eq!((p.dim(), p.len()), (2, 4));
        assert!(p.violation(&DVector::from_vec(vec![1.0, 0.0])) < 0.0);
        assert!((p.violation(&DVector::from_vec(vec![3.0, 0.0])) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn frames_map_ellipsoids_back() {
        let frame = Ellipsoid {
            b: DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]),
            d: DVector::from_vec(vec![1.0, -1.0]),
        };
        let unit = Ellipsoid::ball(DVector::zeros(2), 1.0);
        let back = frame.map(&unit);
        assert!((back.b - &frame.b).amax() < 1e-12);
        assert!((back.d - &frame.d).amax() < 1e-15);
        assert!((frame.log_det() - frame.b.determinant().ln()).abs() < 1e-12);
        // A box in the frame's coordinates: its excess is the same in both.
        let poly = Polytope::boxed(&[-3.0, -4.0], &[5.0, 3.0]).unwrap();
        let inner = Ellipsoid::ball(DVector::from_vec(vec![0.1, 0.2]), 0.3);
        let z = poly.in_frame(&frame);
        assert!((inner.excess(&z) < 0.0) == (frame.map(&inner).excess(&poly) < 0.0));
    }
}

//! The arm's weighted-feature costs (`cost = "features"`): the two every environment has and
//! chapter 2's.

use oclab_env_kit::features::{poly, poly_specs, sq, sum_sq, Family, FeatureSet, FeatureSpec};
use oclab_oc::Scalar;
use std::f64::consts::FRAC_PI_2;

/// The feature sets of the arm: the two every environment has, and chapter 2's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArmFamily {
    /// `distance` or `poly`.
    Common(Family),
    /// `torque<r>` (r = 2, 3, 5, 7, 9, 12; `torque` is `torque3`): the first r monomials of the
    /// candidate pool of thesis eq. 2.68, `[τ1², τ2², τ1τ2, τ1³, τ2³, τ1τ2², τ1²τ2, τ1⁴, τ2⁴,
    /// τ1³τ2, τ1τ2³, τ1²τ2²]` (Tables 2.1–2.2).
    Torque(usize),
    /// `regulation`: `[τ1² + τ2², (q1 − π/2)², q2², dq1² + dq2²]` (thesis eq. 2.106, E11–E12).
    Regulation,
}

/// `v^k` by products (exact derivatives at v = 0, where `powi` of a dual divides by v).
fn power<D: Scalar>(v: D, k: u32) -> D {
    (0..k).fold(D::from(1.0), |acc, _| acc * v)
}

/// `(name, formula, exponents of τ1 and τ2)` of the pool of eq. 2.68, in its order.
const TORQUE_POOL: [(&str, &str, u32, u32); 12] = [
    ("tau1_sq", "τ1²", 2, 0),
    ("tau2_sq", "τ2²", 0, 2),
    ("tau1_tau2", "τ1τ2", 1, 1),
    ("tau1_cu", "τ1³", 3, 0),
    ("tau2_cu", "τ2³", 0, 3),
    ("tau1_tau2_sq", "τ1τ2²", 1, 2),
    ("tau1_sq_tau2", "τ1²τ2", 2, 1),
    ("tau1_4", "τ1⁴", 4, 0),
    ("tau2_4", "τ2⁴", 0, 4),
    ("tau1_cu_tau2", "τ1³τ2", 3, 1),
    ("tau1_tau2_cu", "τ1τ2³", 1, 3),
    ("tau1_sq_tau2_sq", "τ1²τ2²", 2, 2),
];

impl ArmFamily {
    /// The names accepted by the arm's `features` option.
    pub const NAMES: &'static [&'static str] = &[
        "distance",
        "poly",
        "torque",
        "torque2",
        "torque5",
        "torque7",
        "torque9",
        "torque12",
        "regulation",
    ];

    /// Parses a name of [`ArmFamily::NAMES`].
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "torque" => Some(Self::Torque(3)),
            "regulation" => Some(Self::Regulation),
            _ => match name.strip_prefix("torque") {
                Some(r @ ("2" | "5" | "7" | "9" | "12")) => r.parse().ok().map(Self::Torque),
                _ => Family::parse(name).map(Self::Common),
            },
        }
    }

    /// Whether the set is defined for an arm with `joints` joints (chapter 2's for two).
    pub fn fits(self, joints: usize) -> bool {
        matches!(self, Self::Common(_)) || joints == 2
    }
}

/// Features of a k-joint arm (state `[q1..qk, dq1..dqk]`, goal `q = [π/2, 0, …]`, `dq = 0`).
///
/// * `distance`: `[(q_i − goal_i)²…, dq_i²…, ‖u‖²]`, defaults the environment's
///   `[1…, 0.5…, 0.01]`;
/// * `poly`: `[q1², q1, …, qk², qk, ‖u‖²]` (spec ch. 4 eq. 4.48, ch. 5 §3.8.4), defaults the
///   chapter-5 initial guess `[0.5, 0, …, 0.25]`;
///
/// final features `[(q_i − goal_i)²…, dq_i²…]`, defaults `[1…, 0.5…]` (`distance`) and 100
/// each (`poly`, the chapter-5 final cost). Chapter 2's sets (two joints, [`ArmFamily`]) have
/// no final features (its problems have fixed ends or none); `torque<r>` defaults to the
/// thesis's ω = [0.6, 0.3, 0.1] on the first three and 0 on the rest, `regulation` to
/// ω = [1, 5, 4, 1].
#[derive(Clone, Copy, Debug)]
pub struct ArmFeatures {
    /// Family.
    pub family: ArmFamily,
    /// Number of joints k.
    pub joints: usize,
}

impl ArmFeatures {
    fn goal(i: usize) -> f64 {
        if i == 0 {
            FRAC_PI_2
        } else {
            0.0
        }
    }
}

impl FeatureSet for ArmFeatures {
    fn stage_specs(&self) -> Vec<FeatureSpec> {
        let k = self.joints;
        match self.family {
            ArmFamily::Common(Family::Distance) => {
                let mut out = self.terminal_specs();
                out.push(FeatureSpec::new("u_sq", 0.01, "‖τ‖²"));
                out
            }
            ArmFamily::Common(Family::Poly) => {
                let names: Vec<String> = (1..=k).map(|i| format!("q{i}")).collect();
                poly_specs(&names, &vec![0.5; k], &vec![0.0; k], 0.25)
            }
            ArmFamily::Torque(r) => TORQUE_POOL[..r]
                .iter()
                .enumerate()
                .map(|(i, (name, formula, _, _))| {
                    let default = [0.6, 0.3, 0.1].get(i).copied().unwrap_or(0.0);
                    FeatureSpec::new(name, default, formula)
                })
                .collect(),
            ArmFamily::Regulation => vec![
                FeatureSpec::new("u_sq", 1.0, "τ1² + τ2²"),
                FeatureSpec::new("q1_err_sq", 5.0, "(q1 − π/2)²"),
                FeatureSpec::new("q2_sq", 4.0, "q2²"),
                FeatureSpec::new("dq_sq", 1.0, "dq1² + dq2²"),
            ],
        }
    }
    fn terminal_specs(&self) -> Vec<FeatureSpec> {
        let k = self.joints;
        let (wq, wdq) = match self.family {
            ArmFamily::Common(Family::Distance) => (1.0, 0.5),
            ArmFamily::Common(Family::Poly) => (100.0, 100.0),
            ArmFamily::Torque(_) | ArmFamily::Regulation => return Vec::new(),
        };
        let mut out: Vec<FeatureSpec> = (0..k)
            .map(|i| {
                let formula = match i {
                    0 => "(q1 − π/2)²".to_string(),
                    _ => format!("q{}²", i + 1),
                };
                FeatureSpec::new(&format!("q{}_err_sq", i + 1), wq, &formula)
            })
            .collect();
        out.extend(
            (1..=k).map(|i| FeatureSpec::new(&format!("dq{i}_sq"), wdq, &format!("dq{i}²"))),
        );
        out
    }
    fn stage<D: Scalar>(&self, x: &[D], u: &[D]) -> Vec<D> {
        let k = self.joints;
        match self.family {
            ArmFamily::Common(Family::Distance) => {
                let mut out = self.terminal(x);
                out.push(sum_sq(u));
                out
            }
            ArmFamily::Common(Family::Poly) => poly(&x[..k], u),
            ArmFamily::Torque(r) => TORQUE_POOL[..r]
                .iter()
                .map(|&(_, _, a, b)| power(u[0], a) * power(u[1], b))
                .collect(),
            ArmFamily::Regulation => vec![
                sum_sq(u),
                sq(x[0] - FRAC_PI_2),
                sq(x[1]),
                sq(x[2]) + sq(x[3]),
            ],
        }
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> Vec<D> {
        if !matches!(self.family, ArmFamily::Common(_)) {
            return Vec::new();
        }
        let k = self.joints;
        let mut out: Vec<D> = (0..k).map(|i| sq(x[i] - Self::goal(i))).collect();
        out.extend((0..k).map(|i| sq(x[k + i])));
        out
    }
}

//! The planar three-segment human of thesis §2.6 (squat segmentation E13 and on-the-fly
//! prediction E14), with the joint jerk as the control so that every feature of the chapter is
//! a function of the stage's state and control.
//!
//! The thesis's model is `M(q)q̈ + C(q, q̇)q̇ + g(q) = τ` (eq. 2.108) with `x = [q, q̇]`,
//! `u = τ`; its union features include the joint jerk Σ q⃛², which is not a function of
//! `(x_k, u_k)` there, so the recovery matrix has no Jacobian for it (spec ch. 2 §10.14). Here
//! the state is augmented: `x = [q, q̇, q̈]` (n = 9), `u = q⃛` (m = 3), the dynamics a joint-space
//! triple integrator, and the torques `τ = M(q)q̈ + C(q, q̇)q̇ + g(q)` come from the body's
//! inverse dynamics (recursive Newton–Euler on `assets/squat_human.urdf`) inside the power
//! feature. The optimal motions are the same as under the thesis's model; only the variables
//! the problem is written in change.

use oclab_env_arm::UrdfArm;
use oclab_oc::{Model, ModelInfo, Scalar, Stage};

/// Number of joints: ankle, knee, hip.
const JOINTS: usize = 3;

/// The feature sets of the squat experiments (thesis Tables 2.5 and 2.7).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SquatFeatures {
    /// E13's union set: `[Σ q̈_i², Σ q⃛_i², Σ (τ_i q̇_i / m_body)²]`.
    Segmentation,
    /// E14's: `[Σ q̈_i², Σ q⃛_i², ẍ² + ÿ² of the shoulder, Σ (τ_i q̇_i / m_body)²]`.
    Prediction,
}

impl SquatFeatures {
    /// The option values, in the order of the variants.
    pub const NAMES: [&'static str; 2] = ["segmentation", "prediction"];

    /// The variant named `name` (one of [`SquatFeatures::NAMES`]).
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "segmentation" => Some(Self::Segmentation),
            "prediction" => Some(Self::Prediction),
            _ => None,
        }
    }

    /// `(name, formula, default weight)` of each feature, in order. The defaults are the
    /// synthetic truths of the manifests: an active squat's (`[0.98, 0.02, 0]`, the thesis
    /// found ≈ [1, 0, 0]) and Table 2.8's ≈ [1/3, 0, 1/3, 1/3]. The jerk weight is kept
    /// positive: with the jerk as the control, a zero weight leaves the control unpenalized
    /// and the forward problem singular.
    pub fn specs(self) -> Vec<(&'static str, &'static str, f64)> {
        const ACC: (&str, &str) = ("acceleration", "Σ q̈_i² (joint acceleration)");
        const JERK: (&str, &str) = ("jerk", "Σ q⃛_i² (joint jerk)");
        const POWER: (&str, &str) = ("power", "Σ (τ_i q̇_i / m_body)² (joint power per kg)");
        const EE: (&str, &str) = (
            "ee_acceleration",
            "ẍ² + ÿ² (acceleration of the shoulder point)",
        );
        let with = |(n, f): (&'static str, &'static str), w| (n, f, w);
        match self {
            Self::Segmentation => vec![with(ACC, 0.98), with(JERK, 0.02), with(POWER, 0.0)],
            Self::Prediction => vec![
                with(ACC, 0.33),
                with(JERK, 0.01),
                with(EE, 0.33),
                with(POWER, 0.33),
            ],
        }
    }
}

/// The squat model: states `[q_ankle, q_knee, q_hip, dq_…, ddq_…]`, controls the joint jerks,
/// parameters `[w_<feature>…, body_mass, body_height, g]`; stage cost `Σ w_i φ_i(x, u)`, no
/// final cost (the experiments fix both ends). Lengths scale with `body_height / 1.75`,
/// masses with `body_mass / 75` (inertias with both, as the URDF arm's).
#[derive(Clone, Debug)]
pub struct Squat {
    info: ModelInfo,
    body: UrdfArm,
    features: SquatFeatures,
}

impl Squat {
    /// The body the URDF describes: 75 kg, 1.75 m.
    pub const NOMINAL_MASS: f64 = 75.0;
    /// See [`Squat::NOMINAL_MASS`].
    pub const NOMINAL_HEIGHT: f64 = 1.75;
    /// Standing at rest: `q = [π/2, 0, 0]`.
    pub const STANDING: [f64; 9] = [std::f64::consts::FRAC_PI_2, 0., 0., 0., 0., 0., 0., 0., 0.];

    /// The model with feature set `features`.
    pub fn new(features: SquatFeatures) -> Self {
        let mut params: Vec<String> = features
            .specs()
            .iter()
            .map(|(name, _, _)| format!("w_{name}"))
            .collect();
        params.extend(["body_mass", "body_height", "g"].map(String::from));
        let params: Vec<&str> = params.iter().map(String::as_str).collect();
        let states = [
            "q_ankle",
            "q_knee",
            "q_hip",
            "dq_ankle",
            "dq_knee",
            "dq_hip",
            "ddq_ankle",
            "ddq_knee",
            "ddq_hip",
        ];
        Self {
            info: ModelInfo::new(&states, &["jerk_ankle", "jerk_knee", "jerk_hip"], &params),
            body: UrdfArm::squat_human().with_gravity_direction(UrdfArm::GRAVITY_THESIS),
            features,
        }
    }

    /// Default θ: the feature set's weights, 75 kg, 1.75 m, g = 9.81 m/s².
    pub fn defaults(&self) -> Vec<f64> {
        let mut out: Vec<f64> = self.features.specs().iter().map(|s| s.2).collect();
        out.extend([Self::NOMINAL_MASS, Self::NOMINAL_HEIGHT, 9.81]);
        out
    }

    /// The feature set.
    pub fn feature_set(&self) -> SquatFeatures {
        self.features
    }

    /// The body as a URDF chain (its θ from [`Squat::body_params`]).
    pub fn body(&self) -> &UrdfArm {
        &self.body
    }

    /// The body's URDF-chain θ (lengths, masses, zero cost weights, g) at the model's θ `p`.
    pub fn body_params<D: Scalar>(&self, p: &[D]) -> Vec<D> {
        let w = self.features.specs().len();
        let (mass, height, g) = (p[w], p[w + 1], p[w + 2]);
        let mut out: Vec<D> = self.body.defaults().iter().map(|&v| D::from(v)).collect();
        for i in 0..JOINTS {
            out[2 * i] = out[2 * i] * height / D::from(Self::NOMINAL_HEIGHT);
            out[2 * i + 1] = out[2 * i + 1] * mass / D::from(Self::NOMINAL_MASS);
        }
        let last = out.len() - 1;
        out[..last]
            .iter_mut()
            .skip(2 * JOINTS)
            .for_each(|v| *v = D::zero());
        out[last] = g;
        out
    }

    /// The joint torques `τ = M(q)q̈ + C(q, q̇)q̇ + g(q)` in state `x` at θ `p`.
    pub fn torques<D: Scalar>(&self, x: &[D], p: &[D]) -> Vec<D> {
        let (q, rest) = x.split_at(JOINTS);
        let (dq, ddq) = rest.split_at(JOINTS);
        self.body
            .inverse_dynamics(q, dq, &ddq[..JOINTS], &self.body_params(p))
    }

    /// World acceleration `[ẍ, ÿ]` of the shoulder point: for a planar chain of revolute joints
    /// about z, `Σ_j (φ̈_j ẑ × r_j − φ̇_j² r_j)` with `r_j` segment j (joint j to the next, the
    /// last to the shoulder) and `φ_j` its absolute angle.
    pub fn shoulder_acceleration<D: Scalar>(&self, x: &[D], p: &[D]) -> [D; 2] {
        let points = self
            .body
            .forward_kinematics(&x[..JOINTS], &self.body_params(p));
        let (mut rate, mut accel) = (D::zero(), D::zero());
        let mut out = [D::zero(); 2];
        for j in 0..JOINTS {
            rate += x[JOINTS + j];
            accel += x[2 * JOINTS + j];
            let (rx, ry) = (
                points[j + 1][0] - points[j][0],
                points[j + 1][1] - points[j][1],
            );
            out[0] += -accel * ry - rate * rate * rx;
            out[1] += accel * rx - rate * rate * ry;
        }
        out
    }

    /// The features `φ(x, u)` at θ `p` (weights ignored), in [`SquatFeatures::specs`] order.
    pub fn features<D: Scalar>(&self, x: &[D], u: &[D], p: &[D]) -> Vec<D> {
        let sum_sq = |v: &[D]| v.iter().fold(D::zero(), |acc, &a| acc + a * a);
        let acceleration = sum_sq(&x[2 * JOINTS..]);
        let jerk = sum_sq(u);
        let mass = p[self.features.specs().len()];
        let power: Vec<D> = self
            .torques(x, p)
            .iter()
            .zip(&x[JOINTS..2 * JOINTS])
            .map(|(&t, &v)| t * v / mass)
            .collect();
        let power = sum_sq(&power);
        match self.features {
            SquatFeatures::Segmentation => vec![acceleration, jerk, power],
            SquatFeatures::Prediction => {
                let a = self.shoulder_acceleration(x, p);
                vec![acceleration, jerk, a[0] * a[0] + a[1] * a[1], power]
            }
        }
    }
}

impl Model for Squat {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], _p: &[D], dxdt: &mut [D]) {
        dxdt[..2 * JOINTS].copy_from_slice(&x[JOINTS..]);
        dxdt[2 * JOINTS..].copy_from_slice(u);
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        self.features(x, u, p)
            .iter()
            .zip(p)
            .fold(D::zero(), |acc, (&phi, &w)| acc + w * phi)
    }
    fn final_cost<D: Scalar>(&self, _x: &[D], _p: &[D]) -> D {
        D::zero()
    }
}

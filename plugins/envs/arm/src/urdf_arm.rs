//! A serial chain of revolute joints read from a URDF file, with rigid-body dynamics written
//! once over [`Scalar`] so the engine differentiates it exactly.
//!
//! The mass matrix comes from the recursive Newton–Euler algorithm (RNEA) run with unit joint
//! accelerations, the bias `C(q, q̇)q̇ + g(q)` from one more RNEA pass, and `q̈` from an LDLᵀ
//! solve; everything is plain 3-vectors and 3×3 arrays of `D`, so no linear-algebra crate enters
//! the generic code. For k ≤ 10 joints this O(k²) scheme costs less than the dual arithmetic
//! around it. A chain whose joint axes are all parallel (every bundled arm) runs the same
//! recursion in the plane (`planar.rs`), at about a third of the cost.

use crate::arm_closed_form::ArmClosedForm;
use crate::planar::{self, LinkFrame, PlanarChain, ScaledLink};
use arrayvec::ArrayVec;
use oclab_oc::{Model, ModelInfo, Scalar, Stage};
use std::collections::{HashMap, HashSet};
use std::f64::consts::FRAC_PI_2;
use std::path::Path;
use urdf_rs::{Geometry, Joint, JointType, Link, Pose};

/// Largest number of moving joints (per-joint data lives in fixed-capacity stack arrays).
pub const MAX_JOINTS: usize = 10;

/// One value per joint, on the stack: the dynamics run once per derivative pass, hundreds of
/// times per stage, and heap allocations were a third of a two-link arm's evaluation.
pub(crate) type Joints<T> = ArrayVec<T, MAX_JOINTS>;

/// Why a URDF file cannot be turned into a [`UrdfArm`]. Every message names the file and the
/// URDF element or field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrdfArmError {
    /// The file could not be read.
    #[error("{file}: cannot read the URDF file: {message}")]
    Io {
        /// The file, as given.
        file: String,
        /// The operating system's reason.
        message: String,
    },
    /// The text is not well-formed URDF XML.
    #[error("{file}: the URDF does not parse: {message}")]
    Parse {
        /// The file, as given.
        file: String,
        /// urdf-rs's reason.
        message: String,
    },
    /// The links and joints do not form a single unbranched path of revolute joints.
    #[error("{file}: not a serial chain of revolute joints: {reason}")]
    NotSerialChain {
        /// The file, as given.
        file: String,
        /// What breaks the chain, naming the `<link>` or `<joint>`.
        reason: String,
    },
    /// A joint of the chain is neither revolute, continuous nor an allowed fixed joint.
    #[error(
        "{file}: <joint name=\"{joint}\" type=\"{kind}\">: only revolute and continuous joints \
         may move the chain (fixed joints only before the first or after the last of them)"
    )]
    UnsupportedJoint {
        /// The file, as given.
        file: String,
        /// The joint's name.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
    /// A moving link has no `<inertial>` element.
    #[error(
        "{file}: <link name=\"{link}\"> has no <inertial> element: every moving link needs one"
    )]
    MissingInertial {
        /// The file, as given.
        file: String,
        /// The link's name.
        link: String,
    },
    /// A link's `<inertial><mass value>` is not a positive number.
    #[error(
        "{file}: <link name=\"{link}\">: <inertial><mass value> must be positive, got {value}"
    )]
    BadMass {
        /// The file, as given.
        file: String,
        /// The link's name.
        link: String,
        /// The offending value.
        value: f64,
    },
    /// A link's length (see [`UrdfArm`]) is not a positive number.
    #[error(
        "{file}: <link name=\"{link}\">: its length ({source_of}) must be positive, got {value}"
    )]
    BadLength {
        /// The file, as given.
        file: String,
        /// The link's name.
        link: String,
        /// Where the length was read from.
        source_of: String,
        /// The offending value.
        value: f64,
    },
    /// Some other value is unusable (non-finite number, zero axis, too many joints).
    #[error("{file}: {element}: {reason}")]
    BadValue {
        /// The file, as given.
        file: String,
        /// The element and field, e.g. `<joint name="elbow"><axis xyz>`.
        element: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// One moving link with the revolute joint that carries it, at the URDF's nominal values.
#[derive(Clone, Debug)]
struct ChainLink {
    /// Joint name (for documentation and messages).
    joint: String,
    /// Link name.
    link: String,
    /// Joint origin in the parent link's frame (the first joint: in the world frame, with any
    /// fixed joints before it folded in). Scaled with the parent link's length.
    origin_xyz: [f64; 3],
    /// Joint origin rotation, parent frame ← joint frame at q = 0.
    origin_rot: [[f64; 3]; 3],
    /// Unit joint axis in the link frame.
    axis: [f64; 3],
    /// Nominal mass.
    mass: f64,
    /// Nominal centre of mass in the link frame.
    com: [f64; 3],
    /// Nominal inertia about the centre of mass, link-frame axes.
    inertia: [[f64; 3]; 3],
    /// Nominal length.
    length: f64,
}

/// A planar or spatial serial arm of k revolute joints read from URDF.
///
/// State `[q1..qk, dq1..dqk]`, controls `[tau1..tauk]` (joint torques). Parameters θ, in order:
/// `l1, m1, …, lk, mk, wq1..wqk, wdq1..wdqk, wu, g` — for k = 2 exactly
/// [`ArmClosedForm::PARAMS`].
///
/// **Lengths and masses are physical values**, with defaults read from the URDF. Link i's
/// length is the distance from joint i to joint i+1 (the `<origin xyz>` of joint i+1); for the
/// last link it is, in order of preference, the distance to the origin of a fixed tip frame
/// (fixed joints after the last revolute one), the far end of the axis of the first
/// `<cylinder>`/`<capsule>` in its `<visual>` then `<collision>` geometry, or twice its centre
/// of mass offset. Changing `l_i` and `m_i` scales link i geometrically about its joint
/// (uniform-rod model): with `s = l_i / l_i⁰` and `μ = m_i / m_i⁰`, the centre of mass, the
/// next joint's origin and the tip scale by `s`, the inertia tensor about the centre of mass by
/// `μ s²`. A uniform rod stays the uniform rod of the new length and mass, so the bundled
/// two-link URDF equals [`ArmClosedForm`] for every θ. Non-positive `l_i`, `m_i` are not
/// checked at evaluation time (they give a meaningless model).
///
/// **Gravity** of magnitude `g` (the last parameter) acts along a model setting,
/// [`UrdfArm::gravity_direction`], by default world −y ([`UrdfArm::GRAVITY_THESIS`]): the
/// bundled arms move in the x–y plane with joints about +z, as in the thesis's Fig. A.1, where
/// q1 = π/2 points straight up. For a URDF in the ROS convention use
/// [`UrdfArm::with_gravity_direction`] with [`UrdfArm::GRAVITY_ROS`].
///
/// **Cost** `Σ wq_i (q_i − q_goal,i)² + Σ wdq_i q̇_i² + wu ‖τ‖²` with goal `[π/2, 0, …, 0]`
/// (first joint to π/2, the others straight); the final cost drops the `wu` term. Defaults
/// `wq = 1`, `wdq = 0.5`, `wu = 0.01`, `g = 0`, those of [`ArmClosedForm::DEFAULTS`].
///
/// **What the URDF may contain**: the whole tree must be one unbranched path. Revolute and
/// continuous joints move it (their `<limit>` and `<dynamics>` are ignored: no position limits,
/// no friction). Fixed joints are allowed before the first revolute joint (the links there are
/// static and their inertia is ignored) and after the last one (tip frames; any `<inertial>`
/// they carry is merged rigidly into the last moving link and scales with it). Every moving
/// link needs an `<inertial>` with positive mass; prismatic, floating, planar and spherical
/// joints are rejected, and so is a fixed joint between two revolute ones.
#[derive(Clone, Debug)]
pub struct UrdfArm {
    info: ModelInfo,
    robot: String,
    chain: Vec<ChainLink>,
    /// Tip point in the last link's frame, nominal.
    tip: [f64; 3],
    /// Unit gravity direction in the world (root link) frame.
    gravity: [f64; 3],
    defaults: Vec<f64>,
    /// The chain in plane coordinates when its joint axes are parallel (the dynamics then run
    /// in 2-D); `None`: the 3-D recursion.
    planar: Option<PlanarChain>,
}

impl UrdfArm {
    /// Gravity along world −y: the thesis's planar arm (joints about z) in a vertical plane.
    pub const GRAVITY_THESIS: [f64; 3] = [0.0, -1.0, 0.0];
    /// Gravity along world −z: the ROS / URDF convention.
    pub const GRAVITY_ROS: [f64; 3] = [0.0, 0.0, -1.0];

    /// Loads and validates a URDF file (see [`UrdfArm`] for what it may contain).
    pub fn from_file(path: &Path) -> Result<Self, UrdfArmError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| UrdfArmError::Io {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::from_str(&text, &file)
    }

    /// Parses and validates URDF text; `name_for_errors` (usually the file name) heads every
    /// error message.
    pub fn from_str(text: &str, name_for_errors: &str) -> Result<Self, UrdfArmError> {
        Loader {
            file: name_for_errors,
            text,
        }
        .load()
    }

    /// The bundled two-link arm (`assets/two_link_arm.urdf`): equal to [`ArmClosedForm`].
    pub fn two_link_default() -> UrdfArm {
        Self::bundled(
            include_str!("../assets/two_link_arm.urdf"),
            "two_link_arm.urdf",
        )
    }

    /// The bundled two-link arm of Appendix A.2 as chapter 2 uses it
    /// (`assets/two_link_arm_appendix_a2.urdf`): inertia 0.5 kg·m² about each link's centre of
    /// mass instead of the thin rods' m l²/12.
    pub fn two_link_appendix_a2() -> UrdfArm {
        Self::bundled(
            include_str!("../assets/two_link_arm_appendix_a2.urdf"),
            "two_link_arm_appendix_a2.urdf",
        )
    }

    /// The bundled three-link arm (`assets/three_link_arm.urdf`): lengths 1, 0.8, 0.6 m, masses
    /// 1, 0.8, 0.5 kg.
    pub fn three_link_default() -> UrdfArm {
        Self::bundled(
            include_str!("../assets/three_link_arm.urdf"),
            "three_link_arm.urdf",
        )
    }

    /// The bundled planar human of the squat experiments (`assets/squat_human.urdf`): shank,
    /// thigh and head-arms-trunk of a 75 kg, 1.75 m person after Winter's anthropometric table.
    pub fn squat_human() -> UrdfArm {
        Self::bundled(
            include_str!("../assets/squat_human.urdf"),
            "squat_human.urdf",
        )
    }

    fn bundled(text: &str, name: &str) -> UrdfArm {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/");
        match Self::from_str(text, &format!("{path}{name}")) {
            Ok(arm) => arm,
            Err(e) => panic!("bundled URDF is invalid: {e}"),
        }
    }

    /// The same arm with gravity along `dir` (world frame; normalized here).
    ///
    /// # Panics
    /// If `dir` is zero or not finite.
    pub fn with_gravity_direction(mut self, dir: [f64; 3]) -> Self {
        let norm = dot(dir, dir).sqrt();
        assert!(
            norm.is_finite() && norm > 0.0,
            "gravity direction {dir:?} must be a non-zero vector"
        );
        self.gravity = dir.map(|v| v / norm);
        self
    }

    /// Whether the joint axes are parallel, so that the dynamics run in the plane.
    pub fn is_planar(&self) -> bool {
        self.planar.is_some()
    }

    /// The same arm with its dynamics computed by the general 3-D recursion even when it is
    /// planar (to cross-check the planar one).
    pub fn with_spatial_recursion(mut self) -> Self {
        self.planar = None;
        self
    }

    /// Unit direction of gravity in the world frame.
    pub fn gravity_direction(&self) -> [f64; 3] {
        self.gravity
    }

    /// Number of moving joints k.
    pub fn dof(&self) -> usize {
        self.chain.len()
    }

    /// The `<robot name>` of the URDF.
    pub fn robot_name(&self) -> &str {
        &self.robot
    }

    /// Names of the moving joints, base to tip.
    pub fn joint_names(&self) -> Vec<&str> {
        self.chain.iter().map(|c| c.joint.as_str()).collect()
    }

    /// Names of the moving links, base to tip.
    pub fn link_names(&self) -> Vec<&str> {
        self.chain.iter().map(|c| c.link.as_str()).collect()
    }

    /// Default θ: lengths and masses from the URDF, then the cost weights and `g = 0`.
    pub fn defaults(&self) -> &[f64] {
        &self.defaults
    }

    /// The goal state `[π/2, 0, …, 0]` of the cost.
    pub fn goal(&self) -> Vec<f64> {
        let mut x = vec![0.0; 2 * self.dof()];
        x[0] = FRAC_PI_2;
        x
    }

    /// World positions of the k joints followed by the tip (k + 1 points), generic so it can
    /// serve as a differentiable end-effector observation map.
    pub fn forward_kinematics<D: Scalar>(&self, q: &[D], p: &[D]) -> Vec<[D; 3]> {
        let body = self.bodies(q, p);
        let frames = self.world_frames(&body);
        let mut points: Vec<[D; 3]> = frames.iter().map(|(_, pos)| *pos).collect();
        let (rot, pos) = frames[self.dof() - 1];
        points.push(add(pos, mat_vec(&rot, body.tip)));
        points
    }

    /// Start and end point of each link in the world frame (for drawing): joint i to joint
    /// i+1, the last link to the tip.
    pub fn link_segments(&self, q: &[f64], params: &[f64]) -> Vec<([f64; 3], [f64; 3])> {
        let points = self.forward_kinematics(q, params);
        points.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// The moving links at parameters θ (lengths and masses scaled as in the dynamics), for
    /// building the same chain in a physics engine.
    pub fn links_at(&self, p: &[f64]) -> Vec<LinkData> {
        let body = self.bodies(&vec![0.0; self.dof()], p);
        (0..self.dof())
            .map(|i| LinkData {
                origin_xyz: body.pos[i],
                origin_rot: body.rot[i],
                axis: self.chain[i].axis,
                mass: body.mass[i],
                com: body.com[i],
                inertia: body.inertia[i],
            })
            .collect()
    }

    /// The gravity acceleration vector `g · dir` in the world frame at parameters θ.
    pub fn gravity_vector(&self, p: &[f64]) -> [f64; 3] {
        self.gravity_acceleration(p)
    }

    /// Joint-space mass matrix `M(q)`, row-major k×k (of a planar chain by the composite-rigid-
    /// body algorithm, else by inverse dynamics with unit accelerations).
    pub fn mass_matrix<D: Scalar>(&self, q: &[D], p: &[D]) -> Vec<D> {
        match &self.planar {
            Some(chain) => {
                let mut links = Joints::new();
                self.planar_links(chain, q, p, &mut links);
                let mut m = vec![D::from(0.0); self.dof() * self.dof()];
                planar::mass_matrix(&links, &mut m);
                m
            }
            None => self.mass_matrix_of(&self.bodies(q, p)).to_vec(),
        }
    }

    /// Inverse dynamics `τ = M(q)q̈ + C(q, q̇)q̇ + g(q)` (recursive Newton–Euler).
    pub fn inverse_dynamics<D: Scalar>(&self, q: &[D], dq: &[D], ddq: &[D], p: &[D]) -> Vec<D> {
        match &self.planar {
            Some(chain) => {
                let mut links = Joints::new();
                self.planar_links(chain, q, p, &mut links);
                let mut tau = vec![D::from(0.0); self.dof()];
                let gravity = self.planar_gravity(chain, p);
                planar::rnea(&links, Some(dq), Some(ddq), gravity, &mut tau);
                tau
            }
            None => {
                let body = self.bodies(q, p);
                let gravity = self.gravity_acceleration(p);
                self.rnea(&body, Some(dq), Some(ddq), gravity).to_vec()
            }
        }
    }

    /// Total mechanical energy `½ q̇ᵀ M(q) q̇ + V(q)`, with `V = −Σ m_i g·c_i` (c_i: world centre
    /// of mass of link i, zero at the root's origin height); conserved under zero torque.
    pub fn energy<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        let k = self.dof();
        let (q, dq) = x.split_at(k);
        let body = self.bodies(q, p);
        let m = self.mass_matrix_of(&body);
        let mut kinetic = D::from(0.0);
        for i in 0..k {
            for j in 0..k {
                kinetic += dq[i] * m[i * k + j] * dq[j];
            }
        }
        let down = self.gravity_acceleration(p);
        let mut potential = D::from(0.0);
        for (i, (rot, pos)) in self.world_frames(&body).iter().enumerate() {
            let com = add(*pos, mat_vec(rot, body.com[i]));
            potential -= body.mass[i] * dot(down, com);
        }
        kinetic * 0.5 + potential
    }

    /// Index of θ entries.
    fn wq(&self, i: usize) -> usize {
        2 * self.dof() + i
    }
    fn wdq(&self, i: usize) -> usize {
        3 * self.dof() + i
    }
    fn wu(&self) -> usize {
        4 * self.dof()
    }
    fn g(&self) -> usize {
        4 * self.dof() + 1
    }

    /// Gravity acceleration vector `g · dir` in the world frame.
    fn gravity_acceleration<D: Scalar>(&self, p: &[D]) -> [D; 3] {
        let g = p[self.g()];
        self.gravity.map(|v| g * v)
    }

    /// Joint transforms and scaled inertial data at `q`, θ.
    fn bodies<D: Scalar>(&self, q: &[D], p: &[D]) -> Bodies<D> {
        let mut body = Bodies {
            rot: Joints::new(),
            pos: Joints::new(),
            mass: Joints::new(),
            com: Joints::new(),
            inertia: Joints::new(),
            tip: [D::from(0.0); 3],
        };
        let mut parent_scale = D::from(1.0); // the base is not scaled
        for (i, link) in self.chain.iter().enumerate() {
            let s = p[2 * i] / link.length;
            let mass = p[2 * i + 1];
            body.rot.push(const_mat_mul(
                &link.origin_rot,
                &axis_rotation(&link.axis, q[i]),
            ));
            body.pos.push(link.origin_xyz.map(|v| parent_scale * v));
            body.com.push(link.com.map(|v| s * v));
            let factor = mass / link.mass * s * s;
            body.inertia
                .push(link.inertia.map(|row| row.map(|v| factor * v)));
            body.mass.push(mass);
            parent_scale = s;
        }
        body.tip = self.tip.map(|v| parent_scale * v);
        body
    }

    /// World rotation and origin of each link frame.
    fn world_frames<D: Scalar>(&self, body: &Bodies<D>) -> Joints<([[D; 3]; 3], [D; 3])> {
        let mut frames: Joints<([[D; 3]; 3], [D; 3])> = Joints::new();
        for (rot, pos) in body.rot.iter().zip(&body.pos) {
            let frame = match frames.last() {
                None => (*rot, *pos),
                Some((r_prev, p_prev)) => {
                    (mat_mul(r_prev, rot), add(*p_prev, mat_vec(r_prev, *pos)))
                }
            };
            frames.push(frame);
        }
        frames
    }

    /// Recursive Newton–Euler: joint torques for velocities `dq` and accelerations `ddq` (None
    /// means zero, skipping their terms) under gravity acceleration `gravity` (world frame).
    /// Link quantities live in link frames; gravity enters as an upward base acceleration.
    fn rnea<D: Scalar>(
        &self,
        body: &Bodies<D>,
        dq: Option<&[D]>,
        ddq: Option<&[D]>,
        gravity: [D; 3],
    ) -> Joints<D> {
        let k = self.dof();
        let zero = [D::from(0.0); 3];
        let mut force = Joints::new();
        let mut moment = Joints::new();
        let (mut w, mut dw, mut dv) = (zero, zero, gravity.map(|v| -v));
        // Without joint velocities every angular velocity is zero: the terms in ω are skipped.
        let spinning = dq.is_some();
        for (i, link) in self.chain.iter().enumerate() {
            let axis = &link.axis;
            let (rot, pos) = (&body.rot[i], body.pos[i]);
            // Acceleration of this joint's origin, from the parent's motion, then in this frame.
            let mut dv_parent = add(dv, cross(dw, pos));
            if spinning {
                dv_parent = add(dv_parent, cross(w, cross(w, pos)));
            }
            dv = mat_t_vec(rot, dv_parent);
            dw = mat_t_vec(rot, dw);
            if let Some(dq) = dq {
                let w_in = mat_t_vec(rot, w);
                let spin = scale_const(axis, dq[i]);
                w = add(w_in, spin);
                dw = add(dw, cross(w_in, spin));
            }
            if let Some(ddq) = ddq {
                dw = add(dw, scale_const(axis, ddq[i]));
            }
            let c = body.com[i];
            let inertia = &body.inertia[i];
            let mut a_com = add(dv, cross(dw, c));
            let mut n = mat_vec(inertia, dw);
            if spinning {
                a_com = add(a_com, cross(w, cross(w, c)));
                n = add(n, cross(w, mat_vec(inertia, w)));
            }
            force.push(scale(a_com, body.mass[i]));
            moment.push(n);
        }
        let mut tau: Joints<D> = (0..k).map(|_| D::from(0.0)).collect();
        let (mut f_child, mut n_child) = (zero, zero);
        for i in (0..k).rev() {
            let (f_in, n_in, arm) = if i + 1 < k {
                let rot = &body.rot[i + 1];
                (
                    mat_vec(rot, f_child),
                    mat_vec(rot, n_child),
                    body.pos[i + 1],
                )
            } else {
                (zero, zero, zero)
            };
            let f = add(force[i], f_in);
            let n = add(
                add(moment[i], n_in),
                add(cross(body.com[i], force[i]), cross(arm, f_in)),
            );
            tau[i] = dot_const(&self.chain[i].axis, n);
            (f_child, n_child) = (f, n);
        }
        tau
    }

    /// `M(q)` column by column: RNEA with a unit acceleration, no velocity, no gravity.
    fn mass_matrix_of<D: Scalar>(
        &self,
        body: &Bodies<D>,
    ) -> ArrayVec<D, { MAX_JOINTS * MAX_JOINTS }> {
        let zero = [D::from(0.0); 3];
        let k = self.dof();
        let mut m = (0..k * k).map(|_| D::from(0.0)).collect::<ArrayVec<_, _>>();
        by_columns(
            k,
            |unit, col| col.copy_from_slice(&self.rnea(body, None, Some(unit), zero)),
            &mut m,
        );
        m
    }

    /// The in-plane part of the gravity acceleration, in the base's plane coordinates.
    fn planar_gravity<D: Scalar>(&self, chain: &PlanarChain, p: &[D]) -> [D; 2] {
        let g = p[self.g()];
        chain.in_plane(self.gravity).map(|v| g * v)
    }

    /// The links in plane coordinates at `q`, θ, scaled as [`Self::bodies`] scales them.
    fn planar_links<D: Scalar>(
        &self,
        chain: &PlanarChain,
        q: &[D],
        p: &[D],
        links: &mut Joints<ScaledLink<D>>,
    ) {
        let mut parent_scale = D::from(1.0);
        for (i, link) in self.chain.iter().enumerate() {
            let s = p[2 * i] / link.length;
            let mass = p[2 * i + 1];
            let factor = mass / link.mass * s * s;
            links.push(chain.scaled(i, parent_scale, s, factor, mass, q[i]));
            parent_scale = s;
        }
    }

    /// The shared part of the stage and final costs.
    fn state_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        let k = self.dof();
        let mut c = D::from(0.0);
        for i in 0..k {
            let e = if i == 0 { x[0] - FRAC_PI_2 } else { x[i] };
            c += p[self.wq(i)] * e * e + p[self.wdq(i)] * x[k + i] * x[k + i];
        }
        c
    }
}

/// One moving link of a [`UrdfArm`] at given parameters (see [`UrdfArm::links_at`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LinkData {
    /// Joint origin in the parent link's frame (the world frame for the first joint).
    pub origin_xyz: [f64; 3],
    /// Rotation parent frame ← link frame at q = 0 (row-major).
    pub origin_rot: [[f64; 3]; 3],
    /// Unit joint axis in the link frame.
    pub axis: [f64; 3],
    /// Mass \[kg\].
    pub mass: f64,
    /// Centre of mass in the link frame.
    pub com: [f64; 3],
    /// Inertia about the centre of mass, link-frame axes (row-major).
    pub inertia: [[f64; 3]; 3],
}

/// Per-evaluation kinematic and inertial data of the chain, in scalar `D`.
struct Bodies<D> {
    /// Rotation parent frame ← link frame.
    rot: Joints<[[D; 3]; 3]>,
    /// Joint origin in the parent frame.
    pos: Joints<[D; 3]>,
    mass: Joints<D>,
    /// Centre of mass in the link frame.
    com: Joints<[D; 3]>,
    /// Inertia about the centre of mass, link-frame axes.
    inertia: Joints<[[D; 3]; 3]>,
    /// Tip in the last link's frame.
    tip: [D; 3],
}

impl Model for UrdfArm {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D], dxdt: &mut [D]) {
        let k = self.dof();
        let (q, dq) = x.split_at(k);
        let zero = D::from(0.0);
        // Filled in place: collected, the matrix (3.2 kB of hyper-duals) was copied out of
        // `collect` on every derivative pass.
        let mut m = ArrayVec::<D, { MAX_JOINTS * MAX_JOINTS }>::new();
        m.extend((0..k * k).map(|_| zero));
        let mut rhs = Joints::new();
        rhs.extend((0..k).map(|_| zero));
        match &self.planar {
            Some(chain) => {
                let mut links = Joints::new();
                self.planar_links(chain, q, p, &mut links);
                let gravity = self.planar_gravity(chain, p);
                planar::rnea(&links, Some(dq), None, gravity, &mut rhs);
                planar::mass_matrix(&links, &mut m);
            }
            None => {
                let body = self.bodies(q, p);
                let gravity = self.gravity_acceleration(p);
                rhs.copy_from_slice(&self.rnea(&body, Some(dq), None, gravity));
                m = self.mass_matrix_of(&body);
            }
        }
        for (r, &t) in rhs.iter_mut().zip(u) {
            *r = t - *r;
        }
        solve_spd(&mut m, &mut rhs);
        dxdt[..k].copy_from_slice(dq);
        dxdt[k..].copy_from_slice(&rhs);
    }
    fn stage_cost<D: Scalar>(&self, _s: Stage, x: &[D], u: &[D], p: &[D]) -> D {
        let effort = u.iter().fold(D::from(0.0), |acc, &t| acc + t * t);
        self.state_cost(x, p) + p[self.wu()] * effort
    }
    fn final_cost<D: Scalar>(&self, x: &[D], p: &[D]) -> D {
        self.state_cost(x, p)
    }
}

/// Fills the k×k matrix `m` (row-major) with the columns `column(e_j, ·)` writes: the mass
/// matrix from an inverse dynamics with unit accelerations.
fn by_columns<D: Scalar>(k: usize, mut column: impl FnMut(&[D], &mut [D]), m: &mut [D]) {
    let mut unit: Joints<D> = (0..k).map(|_| D::from(0.0)).collect();
    let mut col = unit.clone();
    for j in 0..k {
        unit[j] = D::from(1.0);
        column(&unit, &mut col);
        for (i, &v) in col.iter().enumerate() {
            m[i * k + j] = v;
        }
        unit[j] = D::from(0.0);
    }
}

/// Solves `A y = b` in place (`b` becomes `y`) for symmetric positive definite `A` (row-major
/// k×k, only its lower triangle read) by LDLᵀ: no square roots, and pivoting is unnecessary
/// for a mass matrix.
fn solve_spd<D: Scalar>(a: &mut [D], b: &mut [D]) {
    let k = b.len();
    // Factor: strictly lower part of `a` becomes L, the diagonal becomes D.
    for j in 0..k {
        for i in j..k {
            let mut v = a[i * k + j];
            for l in 0..j {
                v -= a[i * k + l] * a[j * k + l] * a[l * k + l];
            }
            a[i * k + j] = if i == j { v } else { v / a[j * k + j] };
        }
    }
    for i in 0..k {
        for l in 0..i {
            let s = a[i * k + l] * b[l];
            b[i] -= s;
        }
    }
    for i in 0..k {
        b[i] /= a[i * k + i];
    }
    for i in (0..k).rev() {
        for l in i + 1..k {
            let s = a[l * k + i] * b[l];
            b[i] -= s;
        }
    }
}

// --- small generic 3-vector / 3×3 helpers (row-major arrays) ---

pub(crate) fn add<D: Scalar>(a: [D; 3], b: [D; 3]) -> [D; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub(crate) fn scale<D: Scalar>(a: [D; 3], s: D) -> [D; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub(crate) fn dot<D: Scalar>(a: [D; 3], b: [D; 3]) -> D {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A constant vector times a `D` scalar (products with `f64` cost a fraction of dual ones).
fn scale_const<D: Scalar>(a: &[f64; 3], s: D) -> [D; 3] {
    [s * a[0], s * a[1], s * a[2]]
}

/// `a · b` for a constant `a`.
fn dot_const<D: Scalar>(a: &[f64; 3], b: [D; 3]) -> D {
    b[0] * a[0] + b[1] * a[1] + b[2] * a[2]
}

pub(crate) fn cross<D: Scalar>(a: [D; 3], b: [D; 3]) -> [D; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn mat_vec<D: Scalar>(m: &[[D; 3]; 3], v: [D; 3]) -> [D; 3] {
    m.map(|row| dot(row, v))
}

/// `mᵀ v`.
pub(crate) fn mat_t_vec<D: Scalar>(m: &[[D; 3]; 3], v: [D; 3]) -> [D; 3] {
    std::array::from_fn(|j| m[0][j] * v[0] + m[1][j] * v[1] + m[2][j] * v[2])
}

fn mat_mul<D: Scalar>(a: &[[D; 3]; 3], b: &[[D; 3]; 3]) -> [[D; 3]; 3] {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j])
    })
}

/// Constant matrix times a `D` matrix (scaling by `f64` is far cheaper than dual products).
fn const_mat_mul<D: Scalar>(a: &[[f64; 3]; 3], b: &[[D; 3]; 3]) -> [[D; 3]; 3] {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| b[0][j] * a[i][0] + b[1][j] * a[i][1] + b[2][j] * a[i][2])
    })
}

/// Rotation by angle `q` about the unit axis `a` (Rodrigues).
fn axis_rotation<D: Scalar>(a: &[f64; 3], q: D) -> [[D; 3]; 3] {
    let (s, c) = (q.sin(), q.cos());
    let v = D::from(1.0) - c;
    let skew = [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]];
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let diagonal = if i == j { c } else { D::from(0.0) };
            diagonal + s * skew[i][j] + v * (a[i] * a[j])
        })
    })
}

// --- loading ---

/// An f64 rigid transform `(R, t)`: `x ↦ R x + t`.
type Transform = ([[f64; 3]; 3], [f64; 3]);

const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn compose(a: &Transform, b: &Transform) -> Transform {
    (mat_mul(&a.0, &b.0), add(a.1, mat_vec(&a.0, b.1)))
}

/// URDF `rpy`: fixed-axis roll about x, then pitch about y, then yaw about z: `Rz Ry Rx`.
fn rpy_matrix(rpy: [f64; 3]) -> [[f64; 3]; 3] {
    let rx = axis_rotation(&[1.0, 0.0, 0.0], rpy[0]);
    let ry = axis_rotation(&[0.0, 1.0, 0.0], rpy[1]);
    let rz = axis_rotation(&[0.0, 0.0, 1.0], rpy[2]);
    mat_mul(&rz, &mat_mul(&ry, &rx))
}

fn pose_transform(pose: &Pose) -> Transform {
    (rpy_matrix(pose.rpy.0), pose.xyz.0)
}

fn transpose(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[j][i]))
}

pub(crate) fn norm(v: [f64; 3]) -> f64 {
    dot(v, v).sqrt()
}

/// A body's mass, centre of mass and inertia about it, all in one frame.
#[derive(Clone, Copy)]
struct Inertial {
    mass: f64,
    com: [f64; 3],
    inertia: [[f64; 3]; 3],
}

impl Inertial {
    /// Rigid union of two bodies (parallel-axis theorem).
    fn merge(self, other: Inertial) -> Inertial {
        let mass = self.mass + other.mass;
        let com =
            std::array::from_fn(|i| (self.mass * self.com[i] + other.mass * other.com[i]) / mass);
        let shifted = |b: &Inertial| {
            let d = [b.com[0] - com[0], b.com[1] - com[1], b.com[2] - com[2]];
            let dd = dot(d, d);
            let parallel: [[f64; 3]; 3] = std::array::from_fn(|i| {
                std::array::from_fn(|j| b.mass * (if i == j { dd } else { 0.0 } - d[i] * d[j]))
            });
            std::array::from_fn(|i| std::array::from_fn(|j| b.inertia[i][j] + parallel[i][j]))
        };
        let (a, b): ([[f64; 3]; 3], [[f64; 3]; 3]) = (shifted(&self), shifted(&other));
        Inertial {
            mass,
            com,
            inertia: std::array::from_fn(|i| std::array::from_fn(|j| a[i][j] + b[i][j])),
        }
    }

    /// The body expressed in a parent frame, `x_parent = R x + t`.
    fn transformed(self, tf: &Transform) -> Inertial {
        let (r, t) = tf;
        let inertia = mat_mul(&mat_mul(r, &self.inertia), &transpose(r));
        Inertial {
            mass: self.mass,
            com: add(*t, mat_vec(r, self.com)),
            inertia,
        }
    }
}

/// Turns one URDF text into a [`UrdfArm`]; `file` names it in errors.
struct Loader<'a> {
    file: &'a str,
    text: &'a str,
}

impl Loader<'_> {
    fn chain_error(&self, reason: String) -> UrdfArmError {
        UrdfArmError::NotSerialChain {
            file: self.file.to_string(),
            reason,
        }
    }

    fn bad_value(&self, element: String, reason: &str) -> UrdfArmError {
        UrdfArmError::BadValue {
            file: self.file.to_string(),
            element,
            reason: reason.to_string(),
        }
    }

    fn load(&self) -> Result<UrdfArm, UrdfArmError> {
        let robot = urdf_rs::read_from_string(self.text).map_err(|e| UrdfArmError::Parse {
            file: self.file.to_string(),
            message: e.to_string(),
        })?;
        let path = self.serial_path(&robot.links, &robot.joints)?;
        let links: HashMap<&str, &Link> =
            robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        let moving =
            |j: &Joint| matches!(j.joint_type, JointType::Revolute | JointType::Continuous);
        for j in &path {
            if !matches!(
                j.joint_type,
                JointType::Revolute | JointType::Continuous | JointType::Fixed
            ) {
                return Err(self.unsupported(j));
            }
        }
        let Some(first) = path.iter().position(|j| moving(j)) else {
            return Err(self.chain_error("it has no revolute or continuous joint".into()));
        };
        let last = path.iter().rposition(|j| moving(j)).unwrap_or(first);
        if let Some(j) = path[first..=last].iter().find(|j| !moving(j)) {
            return Err(self.unsupported(j));
        }
        let k = last - first + 1;
        if k > MAX_JOINTS {
            return Err(self.bad_value(
                "<robot>".into(),
                &format!("{k} moving joints; the engine supports at most {MAX_JOINTS}"),
            ));
        }
        let inertial_present = inertial_presence(self.text);

        // Fixed joints before the first revolute one: a static transform of its origin.
        let base = path[..first].iter().fold((IDENTITY, [0.0; 3]), |acc, j| {
            compose(&acc, &pose_transform(&j.origin))
        });
        // Fixed joints after the last one: the tip frame and bodies rigidly attached to link k.
        let mut tip_frame: Option<(Transform, &str)> = None;
        let mut tip_bodies = Vec::new();
        for j in &path[last + 1..] {
            let prev = tip_frame.map_or((IDENTITY, [0.0; 3]), |(tf, _)| tf);
            let tf = compose(&prev, &pose_transform(&j.origin));
            let link = links[j.child.link.as_str()];
            if inertial_present.get(link.name.as_str()) != Some(&false)
                && link.inertial.mass.value != 0.0
            {
                tip_bodies.push(self.inertial(link)?.transformed(&tf));
            }
            tip_frame = Some((tf, j.child.link.as_str()));
        }

        let mut chain = Vec::with_capacity(k);
        let mut tip = [0.0; 3];
        for (i, j) in path[first..=last].iter().enumerate() {
            let link = links[j.child.link.as_str()];
            if inertial_present.get(link.name.as_str()) == Some(&false) {
                return Err(UrdfArmError::MissingInertial {
                    file: self.file.into(),
                    link: link.name.clone(),
                });
            }
            let mut body = self.inertial(link)?;
            let origin = if i == 0 {
                compose(&base, &pose_transform(&j.origin))
            } else {
                pose_transform(&j.origin)
            };
            let axis = j.axis.xyz.0;
            let axis_norm = norm(axis);
            if !(axis_norm.is_finite() && axis_norm > 0.0) {
                return Err(self.bad_value(
                    format!("<joint name=\"{}\"><axis xyz>", j.name),
                    &format!("must be a non-zero vector, got {axis:?}"),
                ));
            }
            let (length, source_of) = if i + 1 < k {
                let next = path[first + i + 1];
                (
                    norm(next.origin.xyz.0),
                    format!("distance to joint `{}`, its <origin xyz>", next.name),
                )
            } else {
                for b in &tip_bodies {
                    body = body.merge(*b);
                }
                let (point, source_of) = self.tip_point(link, tip_frame, &body)?;
                tip = point;
                (norm(point), source_of)
            };
            if !(length.is_finite() && length > 0.0) {
                return Err(UrdfArmError::BadLength {
                    file: self.file.into(),
                    link: link.name.clone(),
                    source_of,
                    value: length,
                });
            }
            chain.push(ChainLink {
                joint: j.name.clone(),
                link: link.name.clone(),
                origin_xyz: origin.1,
                origin_rot: origin.0,
                axis: axis.map(|v| v / axis_norm),
                mass: body.mass,
                com: body.com,
                inertia: body.inertia,
                length,
            });
        }
        Ok(UrdfArm::assemble(robot.name.clone(), chain, tip))
    }

    /// The links of the tree in path order, checking that it is one unbranched path.
    fn serial_path<'r>(
        &self,
        links: &'r [Link],
        joints: &'r [Joint],
    ) -> Result<Vec<&'r Joint>, UrdfArmError> {
        let mut names: HashSet<&str> = HashSet::new();
        for l in links {
            if !names.insert(l.name.as_str()) {
                return Err(self.chain_error(format!("<link name=\"{}\"> appears twice", l.name)));
            }
        }
        let mut parent_joint: HashMap<&str, &Joint> = HashMap::new();
        let mut child_joints: HashMap<&str, Vec<&Joint>> = HashMap::new();
        for j in joints {
            for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !names.contains(name.as_str()) {
                    return Err(self.chain_error(format!(
                        "<joint name=\"{}\"> names <{role} link=\"{name}\">, which is not a <link>",
                        j.name
                    )));
                }
            }
            if let Some(other) = parent_joint.insert(j.child.link.as_str(), j) {
                return Err(self.chain_error(format!(
                    "<link name=\"{}\"> is the child of both <joint name=\"{}\"> and <joint name=\"{}\">",
                    j.child.link, other.name, j.name
                )));
            }
            child_joints
                .entry(j.parent.link.as_str())
                .or_default()
                .push(j);
        }
        let roots: Vec<&str> = links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !parent_joint.contains_key(n))
            .collect();
        let root = match roots.as_slice() {
            [root] => *root,
            [] => {
                return Err(self
                    .chain_error("every link has a parent joint: the joints form a cycle".into()))
            }
            many => {
                return Err(self.chain_error(format!(
                    "links {} have no parent joint: one root link is needed",
                    many.iter()
                        .map(|n| format!("`{n}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )))
            }
        };
        let mut path = Vec::new();
        let mut at = root;
        loop {
            match child_joints.get(at).map(Vec::as_slice).unwrap_or_default() {
                [] => break,
                [j] => {
                    path.push(*j);
                    at = j.child.link.as_str();
                }
                many => {
                    return Err(self.chain_error(format!(
                        "<link name=\"{at}\"> branches into joints {}",
                        many.iter()
                            .map(|j| format!("`{}`", j.name))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )))
                }
            }
        }
        if path.len() + 1 != links.len() {
            return Err(self.chain_error(format!(
                "{} of {} links are not on the path from the root link `{root}`",
                links.len() - path.len() - 1,
                links.len()
            )));
        }
        Ok(path)
    }

    fn unsupported(&self, j: &Joint) -> UrdfArmError {
        let kind = match j.joint_type {
            JointType::Revolute => "revolute",
            JointType::Continuous => "continuous",
            JointType::Prismatic => "prismatic",
            JointType::Fixed => "fixed",
            JointType::Floating => "floating",
            JointType::Planar => "planar",
            JointType::Spherical => "spherical",
        };
        UrdfArmError::UnsupportedJoint {
            file: self.file.into(),
            joint: j.name.clone(),
            kind: kind.into(),
        }
    }

    /// A link's `<inertial>` in its own frame, checked.
    fn inertial(&self, link: &Link) -> Result<Inertial, UrdfArmError> {
        let inertial = &link.inertial;
        let mass = inertial.mass.value;
        if !(mass.is_finite() && mass > 0.0) {
            return Err(UrdfArmError::BadMass {
                file: self.file.into(),
                link: link.name.clone(),
                value: mass,
            });
        }
        let i = &inertial.inertia;
        let tensor = [
            [i.ixx, i.ixy, i.ixz],
            [i.ixy, i.iyy, i.iyz],
            [i.ixz, i.iyz, i.izz],
        ];
        let origin = pose_transform(&inertial.origin);
        if tensor
            .iter()
            .flatten()
            .chain(&origin.1)
            .any(|v| !v.is_finite())
            || [i.ixx, i.iyy, i.izz].iter().any(|&v| v < 0.0)
        {
            return Err(self.bad_value(
                format!("<link name=\"{}\"><inertial>", link.name),
                "the inertia must be finite with non-negative ixx, iyy, izz, and the origin finite",
            ));
        }
        // The URDF inertia is about the centre of mass in the <inertial><origin> frame.
        Ok(Inertial {
            mass,
            com: [0.0; 3],
            inertia: tensor,
        }
        .transformed(&origin))
    }

    /// The tip of the last link in its frame, and where it came from.
    fn tip_point(
        &self,
        link: &Link,
        tip_frame: Option<(Transform, &str)>,
        body: &Inertial,
    ) -> Result<([f64; 3], String), UrdfArmError> {
        if let Some(((_, t), name)) = tip_frame {
            return Ok((t, format!("distance to the fixed tip frame `{name}`")));
        }
        let shapes = link
            .visual
            .iter()
            .map(|v| (&v.origin, &v.geometry, "visual"))
            .chain(
                link.collision
                    .iter()
                    .map(|c| (&c.origin, &c.geometry, "collision")),
            );
        for (origin, geometry, kind) in shapes {
            let (shape, length) = match geometry {
                Geometry::Cylinder { length, .. } => ("cylinder", *length),
                Geometry::Capsule { length, .. } => ("capsule", *length),
                _ => continue,
            };
            let source_of = format!("<{kind}><geometry><{shape} length>");
            if !(length.is_finite() && length > 0.0) {
                return Err(UrdfArmError::BadLength {
                    file: self.file.into(),
                    link: link.name.clone(),
                    source_of,
                    value: length,
                });
            }
            // The shape's axis is its local z; take the end farther from the joint.
            let (r, centre) = pose_transform(origin);
            let half = mat_vec(&r, [0.0, 0.0, 0.5 * length]);
            let ends = [add(centre, half), add(centre, half.map(|v| -v))];
            let tip = if norm(ends[0]) >= norm(ends[1]) {
                ends[0]
            } else {
                ends[1]
            };
            return Ok((tip, format!("far end of its {source_of}")));
        }
        Ok((
            body.com.map(|v| 2.0 * v),
            "twice its <inertial><origin> distance".into(),
        ))
    }
}

impl UrdfArm {
    fn assemble(robot: String, chain: Vec<ChainLink>, tip: [f64; 3]) -> UrdfArm {
        let k = chain.len();
        let mut params = Vec::with_capacity(4 * k + 2);
        let mut defaults = Vec::with_capacity(4 * k + 2);
        for (i, link) in chain.iter().enumerate() {
            params.push(format!("l{}", i + 1));
            params.push(format!("m{}", i + 1));
            defaults.extend([link.length, link.mass]);
        }
        let weights = &ArmClosedForm::DEFAULTS[4..];
        for (prefix, value) in [("wq", weights[0]), ("wdq", weights[2])] {
            for i in 0..k {
                params.push(format!("{prefix}{}", i + 1));
                defaults.push(value);
            }
        }
        params.extend(["wu".to_string(), "g".to_string()]);
        defaults.extend([weights[4], weights[5]]);
        let states: Vec<String> = (1..=k)
            .map(|i| format!("q{i}"))
            .chain((1..=k).map(|i| format!("dq{i}")))
            .collect();
        let controls: Vec<String> = (1..=k).map(|i| format!("tau{i}")).collect();
        let info = ModelInfo {
            states,
            controls,
            params,
        };
        let frames: Vec<LinkFrame<'_>> = chain
            .iter()
            .map(|link| LinkFrame {
                origin_xyz: &link.origin_xyz,
                origin_rot: &link.origin_rot,
                axis: &link.axis,
                com: &link.com,
                inertia: &link.inertia,
            })
            .collect();
        let planar = PlanarChain::of(&frames);
        UrdfArm {
            info,
            robot,
            chain,
            tip,
            gravity: Self::GRAVITY_THESIS,
            defaults,
            planar,
        }
    }
}

/// For each `<link name>` in the raw text, whether it has an `<inertial>` child. urdf-rs fills a
/// missing `<inertial>` with zeros, so only the text tells a missing one from a zero mass.
fn inertial_presence(text: &str) -> HashMap<String, bool> {
    let mut clean = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("<!--") {
        clean.push_str(&rest[..start]);
        rest = rest[start..]
            .find("-->")
            .map_or("", |end| &rest[start + end + 3..]);
    }
    clean.push_str(rest);
    let mut out = HashMap::new();
    let mut rest = clean.as_str();
    while let Some(at) = find_tag(rest, "link") {
        let tail = &rest[at..];
        let Some(end) = tail.find('>') else { break };
        let start_tag = &tail[..end];
        let (has, next) = if start_tag.ends_with('/') {
            (false, end + 1)
        } else {
            let close = tail.find("</link").unwrap_or(tail.len());
            (
                find_tag(&tail[end..close], "inertial").is_some(),
                close.max(end + 1),
            )
        };
        if let Some(name) = attribute(start_tag, "name") {
            out.insert(name, has);
        }
        rest = &tail[next..];
    }
    out
}

/// Position of the start tag `<tag` (followed by whitespace, `/` or `>`).
fn find_tag(text: &str, tag: &str) -> Option<usize> {
    let pattern = format!("<{tag}");
    let mut from = 0;
    while let Some(pos) = text[from..].find(&pattern) {
        let at = from + pos;
        match text[at + pattern.len()..].chars().next() {
            Some(c) if c.is_whitespace() || c == '/' || c == '>' => return Some(at),
            _ => from = at + pattern.len(),
        }
    }
    None
}

/// The value of `name="…"` (or single quotes) in a start tag.
fn attribute(tag: &str, name: &str) -> Option<String> {
    let mut from = 0;
    while let Some(pos) = tag[from..].find(name) {
        let at = from + pos;
        from = at + name.len();
        let before_ok = tag[..at]
            .chars()
            .next_back()
            .is_some_and(char::is_whitespace);
        let after = tag[from..].trim_start();
        if before_ok && after.starts_with('=') {
            let value = after[1..].trim_start();
            let quote = value.chars().next()?;
            if quote == '"' || quote == '\'' {
                return value[1..]
                    .find(quote)
                    .map(|end| value[1..1 + end].to_string());
            }
        }
    }
    None
}

//! Physics-engine checks of the environments with rapier3d (f64 build): a dynamics
//! cross-check, simulating the same initial state and held controls in rapier, and collision
//! queries of the environments' bodies against a scene, with parry (rapier's geometry crate).
//!
//! How each system is built in rapier:
//!
//! * the pendulum, the cart-pole and the arm are **multibodies** (reduced coordinates) on a fixed
//!   ground body, one joint per degree of freedom — revolute joints, and for the cart-pole's cart
//!   a prismatic joint along x. Joint torques (forces) are applied as equal and opposite torques
//!   (forces) on the two bodies a joint connects, which is exactly the generalized force `u_i` on
//!   that joint. The arm's links, joint frames, axes, masses, centres of mass and inertia
//!   tensors come from [`UrdfArm::links_at`] (the same scaled data the RNEA uses), so the URDF is
//!   turned into the multibody here (rapier3d-urdf needs the f32 build). Rapier's default
//!   joint damping (0.1 on angular joints) is replaced by the model's (the pendulum's `d`,
//!   zero elsewhere).
//! * The REF pendulum is a uniform rod (inertia `m l²/3` about the pivot) with the gravity torque
//!   `m g l sin q` of a point mass at the tip; in rapier that is a uniform rod of mass `m` with
//!   **gravity scale 2** (`2 m g · l/2 = m g l`). The cart-pole's pole is a point mass `m_p` at
//!   distance `l`.
//! * The quadrotor and the rocket are free **rigid bodies** with the model's mass and diagonal
//!   inertia (gyroscopic forces on), with the body-frame thrust and torques of the model turned
//!   into world-frame forces and torques at every rapier step.
//!
//! Rapier integrates with a first-order (symplectic Euler) scheme, so each control step `dt` is
//! split into `⌈dt / RAPIER_STEP⌉` equal substeps; a deviation from the analytic model that halves
//! when the substep halves is integrator error, not a modelling difference.
//!
//! Principal inertias are floored at `1e-6` of the body's scale (`m‖c‖²`, `tr I` or `m·(0.1 m)²`):
//! rapier treats a zero principal inertia as a locked axis and inverts the world inertia, which
//! a thin rod (`I_xx = 0`) or a point mass would make singular. The floor changes a pendulum's or
//! pole's joint inertia by at most 1e-6 relative.

use crate::geometry::{body_to_world, unit_quaternion};
use crate::UrdfArm;
use oclab_core::scene::{Body, Clearance, Geometry, PhysicsChecks, Role, SceneObject, Shape};
use rapier3d_f64::parry;
use rapier3d_f64::parry::shape::Shape as ParryShape;
use rapier3d_f64::prelude::*;
use std::sync::Arc;

/// Largest rapier time step [s]: each control step is split into `⌈dt / RAPIER_STEP⌉` substeps.
pub const RAPIER_STEP: f64 = 1e-4;

/// Most rapier substeps one simulation may take (bounds the run time of a check).
const MAX_SUBSTEPS: usize = 20_000_000;

fn v3(a: [f64; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

fn arr(v: Vector) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// A rapier rotation from a scalar-first quaternion.
fn rotation(q: [f64; 4]) -> Rotation {
    Rotation::from_xyzw(q[1], q[2], q[3], q[0]).normalize()
}

/// A rapier rotation from a row-major rotation matrix.
fn rotation_of_matrix(m: &[[f64; 3]; 3]) -> Rotation {
    let col = |j: usize| Vector::new(m[0][j], m[1][j], m[2][j]);
    Rotation::from_mat3(&Matrix::from_cols(col(0), col(1), col(2))).normalize()
}

/// Checks the inputs of a simulation: sizes and finiteness.
fn check_inputs(
    x0: &[f64],
    controls: &[Vec<f64>],
    params: &[f64],
    (n, m, r): (usize, usize, usize),
    dt: f64,
    max_step: f64,
) -> Result<(usize, f64), String> {
    if x0.len() != n {
        return Err(format!(
            "initial state has {} entries, expected {n}",
            x0.len()
        ));
    }
    if params.len() < r {
        return Err(format!("{} parameters, expected {r}", params.len()));
    }
    if let Some((k, u)) = controls.iter().enumerate().find(|(_, u)| u.len() != m) {
        return Err(format!("control {k} has {} entries, expected {m}", u.len()));
    }
    let finite = |v: &[f64]| v.iter().all(|a| a.is_finite());
    if !finite(x0) || !finite(params) || !controls.iter().all(|u| finite(u)) {
        return Err("non-finite initial state, control or parameter".into());
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(format!("time step must be positive, got {dt}"));
    }
    if !(max_step > 0.0 && max_step.is_finite()) {
        return Err(format!("rapier step must be positive, got {max_step}"));
    }
    let per_step = (dt / max_step).ceil().max(1.0);
    if per_step * controls.len() as f64 > MAX_SUBSTEPS as f64 {
        return Err(format!(
            "{} steps of {dt} s need more than {MAX_SUBSTEPS} rapier steps of {max_step} s",
            controls.len()
        ));
    }
    Ok((per_step as usize, dt / per_step))
}

/// A world with no colliders (pure dynamics) and the given gravity and step.
fn world(gravity: [f64; 3], h: f64) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = v3(gravity);
    world.integration_parameters.dt = h;
    world
}

/// Mass properties with principal inertias floored (see the module docs).
fn mass_properties(mass: f64, com: [f64; 3], inertia: &[[f64; 3]; 3]) -> MassProperties {
    let trace = inertia[0][0] + inertia[1][1] + inertia[2][2];
    let offset = com.iter().map(|c| c * c).sum::<f64>();
    let floor = 1e-6 * trace.max(mass * offset).max(mass * 1e-2);
    let mut m = *inertia;
    for (i, row) in m.iter_mut().enumerate() {
        row[i] += floor;
    }
    let col = |j: usize| Vector::new(m[0][j], m[1][j], m[2][j]);
    MassProperties::with_inertia_matrix(v3(com), mass, Matrix::from_cols(col(0), col(1), col(2)))
}

// ---------------------------------------------------------------------------------------------
// Multibody chains: pendulum, cart-pole, arm.

/// How a chain joint moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// About the axis.
    Revolute,
    /// Along the axis (only as the first joint: its force pair acts at the two centres of mass).
    Prismatic,
}

/// One link of a serial chain and the joint that carries it.
#[derive(Clone, Debug)]
pub struct ChainLink {
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Joint origin in the parent link's frame (the world's for the first).
    pub origin: [f64; 3],
    /// Rotation parent frame ← link frame at zero joint coordinate (row-major).
    pub origin_rot: [[f64; 3]; 3],
    /// Unit joint axis in the link frame.
    pub axis: [f64; 3],
    /// Mass [kg].
    pub mass: f64,
    /// Centre of mass in the link frame.
    pub com: [f64; 3],
    /// Inertia about the centre of mass, link-frame axes (row-major).
    pub inertia: [[f64; 3]; 3],
    /// Multiplier of gravity on this link (2 for the REF pendulum's rod).
    pub gravity_scale: f64,
    /// Viscous joint damping (generalized force `−d q̇`).
    pub damping: f64,
}

const EYE: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A serial chain on a fixed base, simulated as one rapier multibody.
#[derive(Clone, Debug)]
pub struct Chain {
    /// Links, base to tip.
    pub links: Vec<ChainLink>,
    /// Gravity acceleration in the world [m/s²].
    pub gravity: [f64; 3],
}

impl Chain {
    /// Simulates from `x0 = [q, dq]` under generalized forces held over steps of `dt`, with
    /// rapier steps of at most `max_step`; returns `[q, dq]` at the step boundaries (T + 1
    /// states).
    pub fn simulate(
        &self,
        x0: &[f64],
        forces: &[Vec<f64>],
        dt: f64,
        max_step: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        let k = self.links.len();
        let (per_step, h) = check_inputs(x0, forces, &[], (2 * k, k, 0), dt, max_step)?;
        let mut w = world(self.gravity, h);
        let ground = w.insert_body(RigidBodyBuilder::fixed());
        let mut bodies = Vec::with_capacity(k);
        let mut last = None;
        for link in &self.links {
            let body = w.insert_body(
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(mass_properties(link.mass, link.com, &link.inertia))
                    .gravity_scale(link.gravity_scale)
                    .can_sleep(false),
            );
            let axis = v3(link.axis).normalize();
            let align = Rotation::from_rotation_arc(Vector::X, axis);
            let frame1 = Pose::from_parts(
                v3(link.origin),
                rotation_of_matrix(&link.origin_rot) * align,
            );
            let locked = match link.kind {
                JointKind::Revolute => JointAxesMask::LOCKED_REVOLUTE_AXES,
                JointKind::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
            };
            let joint = GenericJointBuilder::new(locked)
                .local_frame1(frame1)
                .local_frame2(Pose::from_rotation(align))
                .build();
            let parent = bodies.last().copied().unwrap_or(ground);
            last = w.insert_multibody_joint(parent, body, joint);
            if last.is_none() {
                return Err("rapier rejected a joint of the chain".into());
            }
            bodies.push(body);
        }
        let handle = last.ok_or("the chain has no links")?;
        {
            let (mb, _) = w
                .multibody_joints
                .get_mut(handle)
                .ok_or("rapier lost the multibody")?;
            // The root is created as a free (6-dof) joint; reading the fixed ground body's type
            // turns it into a fixed one.
            mb.forward_kinematics(&w.bodies, true);
            if mb.ndofs() != k {
                return Err(format!("multibody has {} dofs, expected {k}", mb.ndofs()));
            }
            for (d, link) in mb.damping_mut().iter_mut().zip(&self.links) {
                *d = link.damping;
            }
            mb.apply_displacements(&x0[..k]);
            mb.generalized_velocity_mut().copy_from_slice(&x0[k..]);
            mb.forward_kinematics(&w.bodies, false);
            mb.update_rigid_bodies(&mut w.bodies, true);
        }
        let read = |w: &PhysicsWorld| -> Result<Vec<f64>, String> {
            let (mb, _) = w
                .multibody_joints
                .get(handle)
                .ok_or("rapier lost the multibody")?;
            let mut x = Vec::with_capacity(2 * k);
            for (i, link) in self.links.iter().enumerate() {
                let coords = mb.link(i + 1).ok_or("missing link")?.joint().coords();
                x.push(match link.kind {
                    JointKind::Revolute => coords[3],
                    JointKind::Prismatic => coords[0],
                });
            }
            x.extend(mb.generalized_velocity().iter());
            Ok(x)
        };
        let mut out = vec![read(&w)?];
        for u in forces {
            for _ in 0..per_step {
                for &b in &bodies {
                    w.bodies[b].reset_forces(false);
                    w.bodies[b].reset_torques(false);
                }
                for (i, link) in self.links.iter().enumerate() {
                    let child = bodies[i];
                    let axis = *w.bodies[child].rotation() * v3(link.axis);
                    let load = axis * u[i];
                    let parent = (i > 0).then(|| bodies[i - 1]);
                    match link.kind {
                        JointKind::Revolute => {
                            w.bodies[child].add_torque(load, true);
                            if let Some(p) = parent {
                                w.bodies[p].add_torque(-load, true);
                            }
                        }
                        JointKind::Prismatic => {
                            w.bodies[child].add_force(load, true);
                            if let Some(p) = parent {
                                w.bodies[p].add_force(-load, true);
                            }
                        }
                    }
                }
                w.step();
            }
            let x = read(&w)?;
            if x.iter().any(|v| !v.is_finite()) {
                return Err("rapier's state became non-finite".into());
            }
            out.push(x);
        }
        Ok(out)
    }
}

/// The rod of the pendulum, hinged at the origin about −y (see [`crate::geometry`]).
fn pendulum_chain(p: &[f64]) -> Chain {
    let (l, m, d, g) = (p[0], p[1], p[2], p[6]);
    let across = m * l * l / 12.0;
    Chain {
        links: vec![ChainLink {
            kind: JointKind::Revolute,
            origin: [0.0; 3],
            origin_rot: EYE,
            axis: [0.0, -1.0, 0.0],
            mass: m,
            com: [0.0, 0.0, -l / 2.0],
            inertia: [[across, 0.0, 0.0], [0.0, across, 0.0], [0.0, 0.0, 0.0]],
            gravity_scale: 2.0,
            damping: d,
        }],
        gravity: [0.0, 0.0, -g],
    }
}

/// The cart on a prismatic joint along x, the point-mass pole on a revolute joint about −y.
fn cartpole_chain(p: &[f64]) -> Chain {
    let (mc, mp, l, g) = (p[0], p[1], p[2], p[8]);
    let zero = [[0.0; 3]; 3];
    Chain {
        links: vec![
            ChainLink {
                kind: JointKind::Prismatic,
                origin: [0.0; 3],
                origin_rot: EYE,
                axis: [1.0, 0.0, 0.0],
                mass: mc,
                com: [0.0; 3],
                inertia: zero,
                gravity_scale: 1.0,
                damping: 0.0,
            },
            ChainLink {
                kind: JointKind::Revolute,
                origin: [0.0; 3],
                origin_rot: EYE,
                axis: [0.0, -1.0, 0.0],
                mass: mp,
                com: [0.0, 0.0, -l],
                inertia: zero,
                gravity_scale: 1.0,
                damping: 0.0,
            },
        ],
        gravity: [0.0, 0.0, -g],
    }
}

/// The arm's chain from its URDF data at θ.
fn arm_chain(arm: &UrdfArm, p: &[f64]) -> Chain {
    Chain {
        links: arm
            .links_at(p)
            .into_iter()
            .map(|l| ChainLink {
                kind: JointKind::Revolute,
                origin: l.origin_xyz,
                origin_rot: l.origin_rot,
                axis: l.axis,
                mass: l.mass,
                com: l.com,
                inertia: l.inertia,
                gravity_scale: 1.0,
                damping: 0.0,
            })
            .collect(),
        gravity: arm.gravity_vector(p),
    }
}

// ---------------------------------------------------------------------------------------------
// Free rigid bodies: quadrotor, rocket.

/// The body-frame force and torque `(f_B, τ_B)` a control produces.
pub type Wrench<'a> = dyn Fn(&[f64]) -> ([f64; 3], [f64; 3]) + 'a;

/// A free rigid body with state `[r, v, q (scalar first, body → world), ω_B]`.
#[derive(Clone, Debug)]
pub struct FreeBody {
    /// Mass [kg].
    pub mass: f64,
    /// Principal inertia (body axes) [kg·m²].
    pub inertia: [f64; 3],
    /// Gravity acceleration in the world [m/s²].
    pub gravity: [f64; 3],
}

impl FreeBody {
    /// Simulates under `wrench(u) = (body force, body torque)` (`m` controls) held over steps of
    /// `dt`, with rapier steps of at most `max_step`.
    pub fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        (m, dt, max_step): (usize, f64, f64),
        wrench: &Wrench<'_>,
    ) -> Result<Vec<Vec<f64>>, String> {
        let (per_step, h) = check_inputs(x0, controls, &[], (13, m, 0), dt, max_step)?;
        let mut w = world(self.gravity, h);
        let q0 = unit_quaternion(&x0[6..10]);
        let body = w.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(v3([x0[0], x0[1], x0[2]]), rotation(q0)))
                .linvel(v3([x0[3], x0[4], x0[5]]))
                .angvel(v3(body_to_world(&q0, [x0[10], x0[11], x0[12]])))
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    self.mass,
                    v3(self.inertia),
                ))
                .can_sleep(false),
        );
        let mut previous = q0;
        let mut read = |w: &PhysicsWorld| -> Vec<f64> {
            let rb = &w.bodies[body];
            let rot = *rb.rotation();
            let mut q = [rot.w, rot.x, rot.y, rot.z];
            // q and −q are the same attitude: keep the sign continuous.
            if q.iter().zip(&previous).map(|(a, b)| a * b).sum::<f64>() < 0.0 {
                q = q.map(|v| -v);
            }
            previous = q;
            let w_body = rot.inverse() * rb.angvel();
            let mut x = arr(rb.translation()).to_vec();
            x.extend(arr(rb.linvel()));
            x.extend(q);
            x.extend(arr(w_body));
            x
        };
        let mut out = vec![x0.to_vec()];
        for u in controls {
            let (force, torque) = wrench(u);
            for _ in 0..per_step {
                let rb = &mut w.bodies[body];
                let rot = *rb.rotation();
                rb.reset_forces(false);
                rb.reset_torques(false);
                rb.add_force(rot * v3(force), true);
                rb.add_torque(rot * v3(torque), true);
                w.step();
            }
            let x = read(&w);
            if x.iter().any(|v| !v.is_finite()) {
                return Err("rapier's state became non-finite".into());
            }
            out.push(x);
        }
        Ok(out)
    }
}

// ---------------------------------------------------------------------------------------------
// Collision queries.

/// A parry shape and its pose for a solid (`None` for arrows, which are never collided).
fn parry_shape(shape: &Shape) -> Option<(Box<dyn ParryShape>, Pose)> {
    match shape {
        Shape::Capsule { from, to, radius } => Some((
            Box::new(parry::shape::Capsule::new(v3(*from), v3(*to), *radius)),
            Pose::identity(),
        )),
        Shape::Cuboid {
            center,
            half_extents,
            rotation: q,
        } => Some((
            Box::new(parry::shape::Cuboid::new(v3(*half_extents))),
            Pose::from_parts(v3(*center), rotation(*q)),
        )),
        Shape::Ball { center, radius } => Some((
            Box::new(parry::shape::Ball::new(*radius)),
            Pose::from_translation(v3(*center)),
        )),
        Shape::Cylinder {
            center,
            half_height,
            radius,
            rotation: q,
        } => {
            // parry's cylinder axis is its local y; ours is z: turn y onto z first.
            let y_to_z = Rotation::from_rotation_arc(Vector::Y, Vector::Z);
            Some((
                Box::new(parry::shape::Cylinder::new(*half_height, *radius)),
                Pose::from_parts(v3(*center), rotation(*q) * y_to_z),
            ))
        }
        Shape::Arrow { .. } => None,
    }
}

/// Signed distance between two solids: the gap when apart, minus the penetration depth when
/// they overlap (0 when touching).
fn signed_distance(
    a: &(Box<dyn ParryShape>, Pose),
    b: &(Box<dyn ParryShape>, Pose),
) -> Result<f64, String> {
    let unsupported = |_| "parry cannot measure the distance of this pair of shapes".to_string();
    let d = parry::query::distance(&a.1, a.0.as_ref(), &b.1, b.0.as_ref())
        .map_err(unsupported)?
        .distance;
    if d > 0.0 {
        return Ok(d);
    }
    let contact =
        parry::query::contact(&a.1, a.0.as_ref(), &b.1, b.0.as_ref(), 0.0).map_err(unsupported)?;
    Ok(contact.map_or(0.0, |c| c.dist.min(0.0)))
}

/// Points checked on each step's path by [`clearance`], its end excluded: 8 keeps a fast
/// quadrotor (≈ 1.5 m per step on the gate course of thesis §4.6.1) from jumping over a 0.5 m
/// frame between two nodes.
pub const PATH_SAMPLES: usize = 8;

/// Checks the solids of `geometry` along `states` against `scene`: the smallest signed distance
/// to an obstacle (`+∞` without obstacles), the first step during which a body touches one
/// (distance ≤ 0), and how many gates some body intersected. Waypoints are ignored.
///
/// Between two nodes the path is the straight line in state space (as the waypoint fit of
/// thesis ch. 4 interpolates), checked at [`PATH_SAMPLES`] points per step, so a thin obstacle
/// or gate is not skipped between the nodes of a coarse trajectory.
pub fn clearance(
    geometry: &dyn Geometry,
    states: &[Vec<f64>],
    params: &[f64],
    scene: &[SceneObject],
) -> Result<Clearance, String> {
    let solids = |role: Role| -> Vec<(Box<dyn ParryShape>, Pose)> {
        scene
            .iter()
            .filter(|o| o.role == role)
            .filter_map(|o| parry_shape(&o.shape))
            .collect()
    };
    let obstacles = solids(Role::Obstacle);
    let gates = solids(Role::Gate);
    let mut passed = vec![false; gates.len()];
    let mut out = Clearance {
        min_clearance: f64::INFINITY,
        first_collision: None,
        gates_passed: 0,
    };
    if let Some(k) = states.iter().position(|x| x.iter().any(|v| !v.is_finite())) {
        return Err(format!("state {k} is not finite"));
    }
    let path = states.iter().enumerate().flat_map(|(k, x)| {
        let next = states.get(k + 1).filter(|next| next.len() == x.len());
        let points = if next.is_some() { PATH_SAMPLES } else { 1 };
        (0..points).map(move |j| {
            let a = j as f64 / PATH_SAMPLES as f64;
            let point: Vec<f64> = match next {
                Some(next) if j > 0 => x.iter().zip(next).map(|(p, q)| p + a * (q - p)).collect(),
                _ => x.clone(),
            };
            (k, point)
        })
    });
    for (k, x) in path {
        let bodies: Vec<Body> = geometry.bodies(&x, None, params);
        if bodies.is_empty() {
            return Err(format!(
                "state {k} ({} entries) or the parameters do not fit the environment",
                x.len()
            ));
        }
        for solid in bodies.iter().filter_map(|b| parry_shape(&b.shape)) {
            for obstacle in &obstacles {
                let d = signed_distance(&solid, obstacle)?;
                out.min_clearance = out.min_clearance.min(d);
                if d <= 0.0 && out.first_collision.is_none() {
                    out.first_collision = Some(k);
                }
            }
            for (g, gate) in gates.iter().enumerate() {
                if !passed[g] && signed_distance(&solid, gate)? <= 0.0 {
                    passed[g] = true;
                }
            }
        }
    }
    out.gates_passed = passed.iter().filter(|p| **p).count();
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// The environments' checks.

/// Which system a [`RapierChecks`] simulates.
#[derive(Clone, Debug)]
pub enum System {
    /// The REF pendulum (θ as [`crate::Pendulum::PARAMS`]).
    Pendulum,
    /// The cart-pole (θ as [`crate::CartPole::PARAMS`]).
    CartPole,
    /// A URDF arm (θ as its [`UrdfArm`]).
    Arm(Arc<UrdfArm>),
    /// The quadrotor (θ as [`crate::Quadrotor::PARAMS`]).
    Quadrotor,
    /// The rocket (θ as [`crate::Rocket::PARAMS`]).
    Rocket,
}

/// An environment's [`PhysicsChecks`]: its rapier model and its geometry for collisions.
#[derive(Clone)]
pub struct RapierChecks {
    /// The system.
    pub system: System,
    /// Its bodies (what is collided).
    pub geometry: Arc<dyn Geometry>,
    /// Largest rapier step [s] ([`RAPIER_STEP`] unless changed).
    pub step: f64,
}

impl RapierChecks {
    /// The checks of `system` with bodies from `geometry`.
    pub fn new(system: System, geometry: Arc<dyn Geometry>) -> Self {
        Self {
            system,
            geometry,
            step: RAPIER_STEP,
        }
    }
}

impl PhysicsChecks for RapierChecks {
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        p: &[f64],
        dt: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        let need = |r: usize| {
            if p.len() < r || p.iter().any(|v| !v.is_finite()) {
                Err(format!("expected {r} finite parameters, got {}", p.len()))
            } else {
                Ok(())
            }
        };
        match &self.system {
            System::Pendulum => {
                need(7)?;
                pendulum_chain(p).simulate(x0, controls, dt, self.step)
            }
            System::CartPole => {
                need(9)?;
                // The force drives the cart's joint only; the pole's is passive.
                if let Some((k, u)) = controls.iter().enumerate().find(|(_, u)| u.len() != 1) {
                    return Err(format!("control {k} has {} entries, expected 1", u.len()));
                }
                let forces: Vec<Vec<f64>> = controls.iter().map(|u| vec![u[0], 0.0]).collect();
                cartpole_chain(p).simulate(x0, &forces, dt, self.step)
            }
            System::Arm(arm) => {
                need(arm.defaults().len())?;
                arm_chain(arm, p).simulate(x0, controls, dt, self.step)
            }
            System::Quadrotor => {
                need(12)?;
                let (half_l, c) = (p[4] / 2.0, p[5]);
                let body = FreeBody {
                    mass: p[3],
                    inertia: [p[0], p[1], p[2]],
                    gravity: [0.0, 0.0, -p[11]],
                };
                body.simulate(x0, controls, (4, dt, self.step), &|t| {
                    (
                        [0.0, 0.0, t[0] + t[1] + t[2] + t[3]],
                        [
                            (t[3] - t[1]) * half_l,
                            (t[2] - t[0]) * half_l,
                            (t[0] - t[1] + t[2] - t[3]) * c,
                        ],
                    )
                })
            }
            System::Rocket => {
                need(12)?;
                let half_l = p[4] / 2.0;
                let body = FreeBody {
                    mass: p[3],
                    inertia: [p[0], p[1], p[2]],
                    gravity: [-p[11], 0.0, 0.0],
                };
                // r_T × T with the gimbal at r_T = [−l/2, 0, 0].
                body.simulate(x0, controls, (3, dt, self.step), &|t| {
                    ([t[0], t[1], t[2]], [0.0, half_l * t[2], -half_l * t[1]])
                })
            }
        }
    }
    fn clearance(
        &self,
        states: &[Vec<f64>],
        params: &[f64],
        scene: &[SceneObject],
    ) -> Result<Clearance, String> {
        clearance(self.geometry.as_ref(), states, params, scene)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{
        ArmGeometry, CartPoleGeometry, PendulumGeometry, QuadrotorGeometry, RocketGeometry,
    };
    use crate::quadrotor::quaternion_from_axis_angle;
    use crate::{CartPole, Pendulum, Quadrotor, Rocket};
    use oclab_core::scene::cross_check;
    use oclab_oc::DynModel;
    use std::f64::consts::PI;

    /// `steps` controls of size `m`, entry `f(k, i)`.
    fn controls(m: usize, steps: usize, f: impl Fn(usize, usize) -> f64) -> Vec<Vec<f64>> {
        (0..steps)
            .map(|k| (0..m).map(|i| f(k, i)).collect())
            .collect()
    }

    /// Rapier-vs-model deviation over 1 s (10 held controls of 0.1 s) with rapier steps of
    /// 1e-4 s and 2e-4 s; prints both and returns them.
    fn deviations(
        name: &str,
        model: &dyn DynModel,
        checks: RapierChecks,
        x0: &[f64],
        u: &[Vec<f64>],
        p: &[f64],
    ) -> (f64, f64) {
        let at = |step: f64| {
            let mut c = checks.clone();
            c.step = step;
            cross_check(model, &c, x0, u, p, 0.1, None)
                .unwrap()
                .max_state_deviation
        };
        let (fine, coarse) = (at(1e-4), at(2e-4));
        eprintln!(
            "{name}: rapier vs RK4 model over 1 s, max |Δx|: step 1e-4 {fine:.2e}, step 2e-4 {coarse:.2e} (ratio {:.2})",
            coarse / fine
        );
        (fine, coarse)
    }

    /// The deviation is rapier's first-order integrator error: below `bound` and halving with
    /// the step (ratio near 2), so no modelling difference hides behind it. Measured over 1 s
    /// with steps of 1e-4 s: pendulum 6.9e-5, cart-pole 6.5e-5, two-link arm 7.7e-5, three-link
    /// arm 2.9e-4, quadrotor 2.0e-4, rocket 1.6e-4, each ratio 1.96–2.07; the bounds are about
    /// twice that. (A wrong sign, inertia or gravity scale shows up at 1e-2 or more and does not
    /// shrink with the step.)
    fn assert_first_order(name: &str, (fine, coarse): (f64, f64), bound: f64) {
        assert!(fine < bound, "{name}: deviation {fine:e} ≥ {bound:e}");
        let ratio = coarse / fine;
        assert!((1.7..2.3).contains(&ratio), "{name}: ratio {ratio}");
    }

    #[test]
    fn pendulum_matches_rapier() {
        let p = Pendulum::DEFAULTS;
        let checks = RapierChecks::new(System::Pendulum, Arc::new(PendulumGeometry::default()));
        let u = controls(1, 10, |k, _| 1.5 * (0.7 * k as f64).sin());
        let d = deviations("pendulum", &Pendulum::new(), checks, &[0.5, 1.0], &u, &p);
        assert_first_order("pendulum", d, 1.5e-4);
    }

    #[test]
    fn cartpole_matches_rapier() {
        let p = CartPole::DEFAULTS;
        let checks = RapierChecks::new(System::CartPole, Arc::new(CartPoleGeometry::default()));
        let u = controls(1, 10, |k, _| 2.0 * (0.5 * k as f64).cos());
        let x0 = [0.0, 0.5, 0.2, -0.3];
        let d = deviations("cart-pole", &CartPole::new(), checks, &x0, &u, &p);
        assert_first_order("cart-pole", d, 1.5e-4);
    }

    #[test]
    fn urdf_arm_matches_rapier_multibody() {
        for (name, arm) in [
            ("two-link arm", UrdfArm::two_link_default()),
            ("three-link arm", UrdfArm::three_link_default()),
        ] {
            let arm = Arc::new(arm);
            let k = arm.dof();
            let mut p = arm.defaults().to_vec();
            *p.last_mut().unwrap() = 10.0; // gravity on: the vertical plane
            let checks = RapierChecks::new(
                System::Arm(arm.clone()),
                Arc::new(ArmGeometry::new(arm.clone())),
            );
            let u = controls(k, 10, |t, i| (0.4 * t as f64 + i as f64).sin());
            let mut x0 = vec![0.0; 2 * k];
            x0[..k].copy_from_slice(&[-1.2, 0.5, 0.3][..k]);
            x0[k..].copy_from_slice(&[0.2, -0.4, 0.6][..k]);
            let d = deviations(name, arm.as_ref(), checks, &x0, &u, &p);
            assert_first_order(name, d, 6e-4);
        }
    }

    #[test]
    fn quadrotor_matches_rapier_rigid_body() {
        let mut p = Quadrotor::DEFAULTS;
        p[..3].copy_from_slice(&[0.6, 0.8, 1.2]); // unequal inertias: gyroscopic terms matter
        let checks = RapierChecks::new(System::Quadrotor, Arc::new(QuadrotorGeometry::default()));
        let q = quaternion_from_axis_angle(0.6, [1.0, -2.0, 0.5]);
        let mut x0 = vec![1.0, -2.0, 3.0, 0.5, -0.3, 0.2];
        x0.extend(q);
        x0.extend([0.4, -0.3, 0.5]);
        let u = controls(4, 10, |k, i| 2.5 + 0.3 * (0.9 * k as f64 + i as f64).sin());
        let d = deviations("quadrotor", &Quadrotor::new(), checks, &x0, &u, &p);
        assert_first_order("quadrotor", d, 4e-4);
    }

    #[test]
    fn rocket_matches_rapier_rigid_body() {
        let p = Rocket::DEFAULTS;
        let checks = RapierChecks::new(System::Rocket, Arc::new(RocketGeometry::default()));
        let q = quaternion_from_axis_angle(0.5, [0.0, 1.0, -1.0]);
        let mut x0 = vec![10.0, -8.0, 5.0, -0.5, 0.3, 0.0];
        x0.extend(q);
        x0.extend([0.2, -0.3, 0.25]);
        let u = controls(3, 10, |k, i| match i {
            0 => 10.0 + (0.5 * k as f64).sin(),
            1 => 0.3 * (0.8 * k as f64).cos(),
            _ => -0.2 * (0.6 * k as f64).sin(),
        });
        let d = deviations("rocket", &Rocket::new(), checks, &x0, &u, &p);
        assert_first_order("rocket", d, 4e-4);
    }

    #[test]
    fn bad_simulation_inputs_are_errors() {
        let checks = RapierChecks::new(System::Pendulum, Arc::new(PendulumGeometry::default()));
        let p = Pendulum::DEFAULTS;
        let u = vec![vec![0.0]; 3];
        assert!(checks.simulate(&[0.0], &u, &p, 0.1).is_err());
        assert!(checks
            .simulate(&[0.0, 0.0], &[vec![0.0, 1.0]], &p, 0.1)
            .is_err());
        assert!(checks.simulate(&[0.0, f64::NAN], &u, &p, 0.1).is_err());
        assert!(checks.simulate(&[0.0, 0.0], &u, &p, -0.1).is_err());
        assert!(checks.simulate(&[0.0, 0.0], &u, &p[..3], 0.1).is_err());
        let states = checks.simulate(&[0.0, 0.0], &u, &p, 0.1).unwrap();
        assert_eq!(states.len(), 4);
        // At rest hanging down, with no input, it stays put.
        assert!(
            states.iter().flatten().all(|v| v.abs() < 1e-12),
            "{states:?}"
        );
        assert!(checks.clearance(&[vec![0.0]], &p, &[]).is_err());
    }

    fn object(name: &str, role: Role, center: [f64; 3], half: [f64; 3]) -> SceneObject {
        SceneObject {
            name: name.into(),
            role,
            shape: Shape::Cuboid {
                center,
                half_extents: half,
                rotation: [1.0, 0.0, 0.0, 0.0],
            },
        }
    }

    #[test]
    fn pendulum_tip_clearance_to_a_box_is_exact() {
        let g = PendulumGeometry::default();
        let p = Pendulum::DEFAULTS;
        // Rod tip at z = −1 hanging down, radius 0.05; the box's top face at z = −1.3.
        let floor = object("floor", Role::Obstacle, [0.0, 0.0, -1.5], [0.5, 0.5, 0.2]);
        let states = vec![vec![0.3, 0.0], vec![0.0, 0.0], vec![PI, 0.0]];
        let c = clearance(&g, &states, &p, std::slice::from_ref(&floor)).unwrap();
        eprintln!("pendulum clearance to the box: {:.15}", c.min_clearance);
        assert!((c.min_clearance - 0.25).abs() < 1e-12, "{c:?}");
        assert_eq!((c.first_collision, c.gates_passed), (None, 0));
        // Raised by 0.3 m the box's top is at −1.0: 5 cm of the rod's end sink into it.
        let raised = object("floor", Role::Obstacle, [0.0, 0.0, -1.2], [0.5, 0.5, 0.2]);
        let c = clearance(&g, &states, &p, &[raised]).unwrap();
        assert!((c.min_clearance + 0.05).abs() < 1e-9, "{c:?}");
        assert_eq!(c.first_collision, Some(0));
        // A sphere beside the upright tip and no obstacle at all.
        let ball = SceneObject {
            name: "ball".into(),
            role: Role::Obstacle,
            shape: Shape::Ball {
                center: [1.0, 0.0, 1.0],
                radius: 0.5,
            },
        };
        let c = clearance(&g, &[vec![PI, 0.0]], &p, &[ball]).unwrap();
        assert!((c.min_clearance - 0.45).abs() < 1e-12, "{c:?}");
        let c = clearance(&g, &states, &p, &[]).unwrap();
        assert_eq!(c.min_clearance, f64::INFINITY);
    }

    #[test]
    fn quadrotor_flies_through_a_gate() {
        let g = QuadrotorGeometry::default();
        let p = Quadrotor::DEFAULTS; // l = 0.4: rotors at ±0.2 m, discs of radius 0.08 m
                                     // A gate in the plane x = 0: posts (obstacles) whose inner faces are at y = ±0.9, and
                                     // the opening between them (the gate volume).
        let scene = [
            object(
                "left post",
                Role::Obstacle,
                [0.0, 1.0, 1.5],
                [0.1, 0.1, 1.5],
            ),
            object(
                "right post",
                Role::Obstacle,
                [0.0, -1.0, 1.5],
                [0.1, 0.1, 1.5],
            ),
            object("opening", Role::Gate, [0.0, 0.0, 1.5], [0.05, 0.8, 1.0]),
        ];
        let fly = |y: f64| -> Vec<Vec<f64>> {
            (0..=12)
                .map(|k| {
                    let mut x = vec![0.0; 13];
                    x[..3].copy_from_slice(&[-3.0 + 0.5 * k as f64, y, 1.5]);
                    x[6] = 1.0;
                    x
                })
                .collect()
        };
        let c = clearance(&g, &fly(0.0), &p, &scene).unwrap();
        eprintln!("quadrotor through the gate: {c:?}");
        // Rotor 4's disc reaches y = 0.28: 0.62 m from the post.
        assert!((c.min_clearance - 0.62).abs() < 1e-6, "{c:?}");
        assert_eq!((c.first_collision, c.gates_passed), (None, 1));
        // 0.7 m to the side the disc (to y = 0.98) cuts into the left post at x = 0.
        let c = clearance(&g, &fly(0.7), &p, &scene).unwrap();
        assert!((c.min_clearance + 0.08).abs() < 1e-6, "{c:?}");
        // The disc (radius 0.08) reaches the post's face at x = −0.1 between the nodes at
        // x = −0.5 and x = 0: during step 5.
        assert_eq!((c.first_collision, c.gates_passed), (Some(5), 1));
        // Flying above the gate passes nothing and hits nothing.
        let high: Vec<Vec<f64>> = fly(0.0)
            .into_iter()
            .map(|mut x| {
                x[2] = 4.0;
                x
            })
            .collect();
        let c = clearance(&g, &high, &p, &scene).unwrap();
        assert_eq!((c.first_collision, c.gates_passed), (None, 0));
    }

    #[test]
    fn the_path_between_nodes_is_checked() {
        let g = QuadrotorGeometry::default();
        let p = Quadrotor::DEFAULTS; // reaches 0.28 m from its centre
        let level = |x: f64| {
            let mut s = vec![0.0; 13];
            s[..3].copy_from_slice(&[x, 0.0, 1.5]);
            s[6] = 1.0;
            s
        };
        // Two nodes 2 m apart, neither within 0.7 m of x = 0, where a 4 cm thin gate and,
        // behind it, a thin wall stand.
        let states = [level(-1.0), level(1.0)];
        let gate = object("opening", Role::Gate, [0.0, 0.0, 1.5], [0.02, 1.0, 1.0]);
        let c = clearance(&g, &states, &p, std::slice::from_ref(&gate)).unwrap();
        assert_eq!((c.first_collision, c.gates_passed), (None, 1), "{c:?}");
        let wall = object("wall", Role::Obstacle, [0.0, 0.0, 1.5], [0.02, 1.0, 1.0]);
        let c = clearance(&g, &states, &p, &[wall]).unwrap();
        assert_eq!(c.first_collision, Some(0), "{c:?}");
        assert!(c.min_clearance < 0.0, "{c:?}");
        // One node alone is still checked.
        let c = clearance(&g, &states[..1], &p, &[gate]).unwrap();
        assert_eq!((c.first_collision, c.gates_passed), (None, 0), "{c:?}");
    }

    #[test]
    fn rotated_cylinders_and_rocket_capsules_collide_where_expected() {
        let g = RocketGeometry::default();
        let p = Rocket::DEFAULTS; // l = 1: body from x = −0.5 to 0.5 about r, radius 0.05
        let mut x = vec![0.0; 13];
        x[..3].copy_from_slice(&[2.0, 0.0, 0.0]);
        x[6] = 1.0;
        // A landing pad: a cylinder of radius 1, 0.2 m high, its axis along world x (turned
        // from z by −90° about y), top face at x = 1.
        let pad = SceneObject {
            name: "pad".into(),
            role: Role::Obstacle,
            shape: Shape::Cylinder {
                center: [0.9, 0.0, 0.0],
                half_height: 0.1,
                radius: 1.0,
                rotation: quaternion_from_axis_angle(-PI / 2.0, [0.0, 1.0, 0.0]),
            },
        };
        let c = clearance(&g, &[x.clone()], &p, std::slice::from_ref(&pad)).unwrap();
        eprintln!("rocket tail to pad: {c:?}");
        assert!((c.min_clearance - 0.5).abs() < 1e-6, "{c:?}");
        x[0] = 1.4;
        let c = clearance(&g, &[x], &p, &[pad]).unwrap();
        assert!((c.min_clearance + 0.1).abs() < 1e-6, "{c:?}");
        assert_eq!(c.first_collision, Some(0));
    }
}

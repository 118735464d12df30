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
//!   tensors come from the arm crate's `UrdfArm::links_at` (the same scaled data the RNEA uses), so the URDF is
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
use oclab_core::scene::{Body, Clearance, Geometry, PhysicsChecks, Role, SceneObject, Shape};
use rapier3d_f64::parry;
use rapier3d_f64::parry::shape::Shape as ParryShape;
use rapier3d_f64::prelude::*;
use std::sync::Arc;

/// Largest rapier time step \[s\]: each control step is split into `⌈dt / RAPIER_STEP⌉` substeps.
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
// Multibody chains (the pendulum, the cart-pole, the arm).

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
    /// Mass \[kg\].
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

/// The 3×3 identity (row-major).
pub const EYE: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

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

// ---------------------------------------------------------------------------------------------
// Free rigid bodies (the quadrotor, the rocket).

/// The body-frame force and torque `(f_B, τ_B)` a control produces.
pub type Wrench<'a> = dyn Fn(&[f64]) -> ([f64; 3], [f64; 3]) + 'a;

/// A free rigid body with state `[r, v, q (scalar first, body → world), ω_B]`.
#[derive(Clone, Debug)]
pub struct FreeBody {
    /// Mass \[kg\].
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

/// A system rapier simulates: an environment's model rebuilt as a rapier multibody
/// ([`Chain`]) or rigid body ([`FreeBody`]) at θ.
pub trait RapierModel: Send + Sync {
    /// How many parameters θ has (shorter θ is refused before [`RapierModel::simulate`]).
    fn params(&self) -> usize;
    /// The states at the step boundaries (T + 1) from `x0` under `controls`, each held over a
    /// step of `dt`, at θ = `p`, with rapier steps of at most `max_step`.
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        p: &[f64],
        dt: f64,
        max_step: f64,
    ) -> Result<Vec<Vec<f64>>, String>;
}

/// An environment's [`PhysicsChecks`]: its rapier model and its geometry for collisions.
#[derive(Clone)]
pub struct RapierChecks {
    /// The system.
    pub system: Arc<dyn RapierModel>,
    /// Its bodies (what is collided).
    pub geometry: Arc<dyn Geometry>,
    /// Largest rapier step \[s\] ([`RAPIER_STEP`] unless changed).
    pub step: f64,
}

impl RapierChecks {
    /// The checks of `system` with bodies from `geometry`.
    pub fn new(system: Arc<dyn RapierModel>, geometry: Arc<dyn Geometry>) -> Self {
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
        let r = self.system.params();
        if p.len() < r || p.iter().any(|v| !v.is_finite()) {
            return Err(format!("expected {r} finite parameters, got {}", p.len()));
        }
        self.system.simulate(x0, controls, p, dt, self.step)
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

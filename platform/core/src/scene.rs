//! What an environment looks like and what is around it: bodies placed from a state (for
//! rerun and collision checks), scene objects declared in a manifest, and the physics checks an
//! environment offers.

use serde::Serialize;

/// A solid, in world coordinates.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Shape {
    /// A segment with a radius (links, rods, a rocket body).
    Capsule {
        /// One end.
        from: [f64; 3],
        /// The other end.
        to: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// A box.
    Cuboid {
        /// Centre.
        center: [f64; 3],
        /// Half the side lengths, in the box's frame.
        half_extents: [f64; 3],
        /// Orientation, quaternion scalar first.
        rotation: [f64; 4],
    },
    /// A ball.
    Ball {
        /// Centre.
        center: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// A cylinder whose axis is the frame's z axis.
    Cylinder {
        /// Centre.
        center: [f64; 3],
        /// Half the height.
        half_height: f64,
        /// Radius.
        radius: f64,
        /// Orientation, quaternion scalar first.
        rotation: [f64; 4],
    },
    /// A force or thrust vector (drawn, never collided).
    Arrow {
        /// Where it acts.
        origin: [f64; 3],
        /// Its direction and size.
        vector: [f64; 3],
    },
}

/// A named part of a system.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Body {
    /// Name, used as the rerun entity name, e.g. `link1`.
    pub name: String,
    /// Its solid in world coordinates.
    pub shape: Shape,
}

/// How an environment's bodies are placed from a state.
pub trait Geometry: Send + Sync {
    /// The bodies in state `x` with controls `u` (if known) and parameters `p`.
    fn bodies(&self, x: &[f64], u: Option<&[f64]>, p: &[f64]) -> Vec<Body>;
    /// The world axis that points up (against gravity): what a 3-D viewer keeps upright.
    fn up(&self) -> Axis {
        Axis::Z
    }
}

/// A world coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// The x axis.
    X,
    /// The y axis.
    Y,
    /// The z axis.
    Z,
}

/// What a scene object is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Must not be touched (walls, floors).
    Obstacle,
    /// Should be passed through.
    Gate,
    /// A point of interest (drawn only).
    Waypoint,
}

/// An object of the scene declared in a manifest (`[[env.scene]]`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneObject {
    /// Name (for logs and rerun).
    pub name: String,
    /// Its role.
    pub role: Role,
    /// Its solid.
    pub shape: Shape,
}

/// The outcome of a collision check of a trajectory against the scene.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Clearance {
    /// Smallest distance between a body and an obstacle over the trajectory (negative: depth
    /// of penetration).
    pub min_clearance: f64,
    /// First step `k` during which a body touches an obstacle (on the path from state `k` to
    /// state `k + 1`, or at the last state).
    pub first_collision: Option<usize>,
    /// Gates some body passed through (intersected somewhere on the path).
    pub gates_passed: usize,
}

/// Physics-engine checks an environment offers (implemented with rapier3d in `oclab-env-kit`).
pub trait PhysicsChecks: Send + Sync {
    /// Simulates `x0` under `controls` (zero-order hold over steps of `dt`) in the physics
    /// engine and returns the states at the step boundaries (length T+1).
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        params: &[f64],
        dt: f64,
    ) -> Result<Vec<Vec<f64>>, String>;
    /// Checks the bodies along `states` against `scene`.
    fn clearance(
        &self,
        states: &[Vec<f64>],
        params: &[f64],
        scene: &[SceneObject],
    ) -> Result<Clearance, String>;
}

/// The outcome of a dynamics cross-check (see [`cross_check`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CrossCheck {
    /// Largest `|x_physics − x_model|` over every state entry and step, against the model
    /// integrated with RK4 in substeps of at most [`CROSS_CHECK_RK4_STEP`].
    pub max_state_deviation: f64,
    /// Largest `|x_physics − x_plan|` against the given trajectory's states (which carry the
    /// run's own discretization error), if states were given.
    pub max_plan_deviation: Option<f64>,
}

/// Largest RK4 substep of the analytic reference in [`cross_check`] \[s\]: small enough that the
/// reference's own error (O(h⁴)) is far below any physics-engine deviation.
pub const CROSS_CHECK_RK4_STEP: f64 = 1e-3;

/// Simulates `x0` under `controls` (held over steps of `dt`) both in the physics engine and with
/// the analytic `model` (RK4, fine substeps) and compares them; with `plan` (T + 1 states, e.g.
/// the trajectory a method produced) the physics states are compared with it as well.
pub fn cross_check(
    model: &dyn oclab_oc::DynModel,
    physics: &dyn PhysicsChecks,
    x0: &[f64],
    controls: &[Vec<f64>],
    params: &[f64],
    dt: f64,
    plan: Option<&[Vec<f64>]>,
) -> Result<CrossCheck, String> {
    let info = model.info();
    if x0.len() != info.n() || params.len() != info.r() {
        return Err(format!(
            "state/parameters of sizes {}/{} do not fit the model ({}/{})",
            x0.len(),
            params.len(),
            info.n(),
            info.r()
        ));
    }
    if controls.iter().any(|u| u.len() != info.m()) {
        return Err(format!("every control needs {} entries", info.m()));
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(format!("time step must be positive, got {dt}"));
    }
    let simulated = physics.simulate(x0, controls, params, dt)?;
    if simulated.len() != controls.len() + 1 {
        return Err(format!(
            "the physics engine returned {} states for {} controls",
            simulated.len(),
            controls.len()
        ));
    }
    let substeps = (dt / CROSS_CHECK_RK4_STEP).ceil().max(1.0) as usize;
    let disc = oclab_oc::Discretization::rk4(dt / substeps as f64);
    let worst = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0_f64, f64::max)
    };
    let mut x = x0.to_vec();
    let mut max_state_deviation = worst(&simulated[0], &x);
    for (k, (u, sim)) in controls.iter().zip(&simulated[1..]).enumerate() {
        for i in 0..substeps {
            let s = disc.stage(k * substeps + i);
            x = model.step(&disc, s, &x, u, params).as_slice().to_vec();
        }
        max_state_deviation = max_state_deviation.max(worst(sim, &x));
    }
    let max_plan_deviation = plan.map(|states| {
        simulated
            .iter()
            .zip(states)
            .map(|(s, p)| worst(s, p))
            .fold(0.0_f64, f64::max)
    });
    if !max_state_deviation.is_finite() {
        return Err("the deviation is not finite (the simulation diverged)".into());
    }
    Ok(CrossCheck {
        max_state_deviation,
        max_plan_deviation,
    })
}

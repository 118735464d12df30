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
    /// First state index at which a body touches an obstacle.
    pub first_collision: Option<usize>,
    /// Gates some body passed through (intersected at some state).
    pub gates_passed: usize,
}

/// Physics-engine checks an environment offers (implemented with rapier3d in `oclab-envs`).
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

//! An environment with its state vector reordered (e.g. the arm's `[q1, dq1, q2, dq2]` of
//! thesis §2.4 instead of `[q1, q2, dq1, dq2]`): the model, its derivatives, geometry, physics
//! checks and observations all read and write states in the new order, around the original
//! implementation.

use nalgebra::{DMatrix, DVector};
use oclab_core::scene::{Body, Clearance, Geometry, PhysicsChecks, SceneObject};
use oclab_core::BuiltEnv;
use oclab_oc::{
    Discretization, DynModel, DynObservation, FinalDerivs, ModelInfo, ObservationJacobian, Stage,
    StageDerivs, StageExpansion, StageJacobian,
};
use std::sync::Arc;

/// A state permutation: new state `i` is original state `order[i]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Order(Arc<[usize]>);

impl Order {
    /// The permutation `order` (new state i = original state `order[i]`).
    ///
    /// # Panics
    /// If `order` is not a permutation of `0..order.len()` (fixed by the environment's code).
    pub fn new(order: Vec<usize>) -> Self {
        let mut seen = vec![false; order.len()];
        for &i in &order {
            assert!(
                i < order.len() && !seen[i],
                "{order:?} is not a permutation"
            );
            seen[i] = true;
        }
        Self(order.into())
    }

    /// `[q1, dq1, q2, dq2, …]` of a state `[q1 … qk, dq1 … dqk]`.
    pub fn interleaved(joints: usize) -> Self {
        Self::new((0..joints).flat_map(|j| [j, joints + j]).collect())
    }

    /// The original-order vector of a new-order one.
    fn original(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; x.len()];
        for (i, &o) in self.0.iter().enumerate() {
            out[o] = x[i];
        }
        out
    }

    /// The new-order vector of an original-order one.
    fn reorder(&self, x: &[f64]) -> Vec<f64> {
        self.0.iter().map(|&o| x[o]).collect()
    }

    fn vector(&self, v: &DVector<f64>) -> DVector<f64> {
        DVector::from_vec(self.reorder(v.as_slice()))
    }

    /// Rows permuted (a state-indexed first axis).
    fn rows(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(self.0[i], j)])
    }

    /// Rows and columns permuted (`P m Pᵀ`).
    fn both(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(self.0[i], self.0[j])])
    }

    /// Columns permuted (a state-indexed second axis).
    fn columns(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, self.0[j])])
    }

    /// `env` with its states in this order: model, x0, geometry, physics and observations.
    pub fn apply(&self, env: BuiltEnv) -> BuiltEnv {
        let mut info = env.model.info().clone();
        info.states = self.reorder_names(&info.states);
        let mut out = BuiltEnv::new(
            Arc::new(Reordered {
                inner: env.model,
                order: self.clone(),
                info,
            }),
            env.params,
            self.reorder(&env.x0),
            env.horizon,
            env.dt,
        );
        if let Some(g) = env.geometry {
            out = out.with_geometry(Arc::new(Reordered {
                inner: g,
                order: self.clone(),
                info: (),
            }));
        }
        if let Some(p) = env.physics {
            out = out.with_physics(Arc::new(Reordered {
                inner: p,
                order: self.clone(),
                info: (),
            }));
        }
        for (name, obs) in env.observations {
            out = out.with_observation(
                &name,
                Arc::new(Reordered {
                    inner: obs,
                    order: self.clone(),
                    info: (),
                }),
            );
        }
        out.initial_guess = env.initial_guess;
        out
    }

    fn reorder_names(&self, names: &[String]) -> Vec<String> {
        self.0.iter().map(|&o| names[o].clone()).collect()
    }
}

/// `inner` with its states in `order` (`info` holds the model's renamed states).
struct Reordered<T, I> {
    inner: T,
    order: Order,
    info: I,
}

impl DynModel for Reordered<Arc<dyn DynModel>, ModelInfo> {
    fn info(&self) -> &ModelInfo {
        &self.info
    }
    fn dynamics(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64> {
        let dx = self.inner.dynamics(s, &self.order.original(x), u, p);
        self.order.vector(&dx)
    }
    fn step(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
    ) -> DVector<f64> {
        let next = self.inner.step(disc, s, &self.order.original(x), u, p);
        self.order.vector(&next)
    }
    fn stage_cost(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> f64 {
        self.inner.stage_cost(s, &self.order.original(x), u, p)
    }
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64 {
        self.inner.final_cost(&self.order.original(x), p)
    }
    fn stage_derivs(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        lam_next: &[f64],
        wrt: &[usize],
    ) -> StageDerivs {
        let o = &self.order;
        let d = self
            .inner
            .stage_derivs(disc, s, &o.original(x), u, p, &o.original(lam_next), wrt);
        StageDerivs {
            f: o.vector(&d.f),
            cost: d.cost,
            fx: o.both(&d.fx),
            fu: o.rows(&d.fu),
            fp: o.rows(&d.fp),
            cx: o.vector(&d.cx),
            cu: d.cu,
            hxx: o.both(&d.hxx),
            hxu: o.rows(&d.hxu),
            huu: d.huu,
            hxp: o.rows(&d.hxp),
            hup: d.hup,
        }
    }
    fn stage_expansions(
        &self,
        disc: &Discretization,
        x: &[DVector<f64>],
        u: &[DVector<f64>],
        p: &[f64],
        depth: oclab_oc::ExpansionOrder,
        out: &mut [StageExpansion],
    ) {
        // The inner model's one-pass expansions at the original-order states, permuted: the
        // trait's default would cost n + 1 derivative passes per stage.
        let o = &self.order;
        let original: Vec<DVector<f64>> = x
            .iter()
            .map(|x| DVector::from_vec(o.original(x.as_slice())))
            .collect();
        self.inner
            .stage_expansions(disc, &original, u, p, depth, out);
        let n = self.info.n();
        let z = n + self.info.m();
        // z index of new coordinate a: the permuted state, controls unchanged.
        let zi = |a: usize| if a < n { o.0[a] } else { a };
        for e in out.iter_mut() {
            e.f = o.vector(&e.f);
            e.fx = o.both(&e.fx);
            e.fu = o.rows(&e.fu);
            e.cx = o.vector(&e.cx);
            e.czz = DVector::from_fn(z * z, |k, _| e.czz[zi(k % z) + z * zi(k / z)]);
            if depth.has_dynamics_hessians() {
                let fzz = &e.fzz;
                e.fzz = DMatrix::from_fn(z * z, n, |k, i| fzz[(zi(k % z) + z * zi(k / z), o.0[i])]);
            }
        }
    }
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs {
        let o = &self.order;
        let d = self.inner.final_derivs(&o.original(x), p, wrt);
        FinalDerivs {
            cost: d.cost,
            hx: o.vector(&d.hx),
            hxx: o.both(&d.hxx),
            hxp: o.rows(&d.hxp),
        }
    }
    fn stage_jacobian(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
        wrt: &[usize],
    ) -> StageJacobian {
        let o = &self.order;
        let d = self
            .inner
            .stage_jacobian(disc, s, &o.original(x), u, p, wrt);
        StageJacobian {
            f: o.vector(&d.f),
            cost: d.cost,
            cx: o.vector(&d.cx),
            cu: d.cu,
            fx: o.both(&d.fx),
            fu: o.rows(&d.fu),
            fp: o.rows(&d.fp),
        }
    }
}

impl Geometry for Reordered<Arc<dyn Geometry>, ()> {
    fn bodies(&self, x: &[f64], u: Option<&[f64]>, p: &[f64]) -> Vec<Body> {
        self.inner.bodies(&self.order.original(x), u, p)
    }
    fn up(&self) -> oclab_core::scene::Axis {
        self.inner.up()
    }
}

impl PhysicsChecks for Reordered<Arc<dyn PhysicsChecks>, ()> {
    fn simulate(
        &self,
        x0: &[f64],
        controls: &[Vec<f64>],
        params: &[f64],
        dt: f64,
    ) -> Result<Vec<Vec<f64>>, String> {
        let states = self
            .inner
            .simulate(&self.order.original(x0), controls, params, dt)?;
        Ok(states.iter().map(|x| self.order.reorder(x)).collect())
    }
    fn clearance(
        &self,
        states: &[Vec<f64>],
        params: &[f64],
        scene: &[SceneObject],
    ) -> Result<Clearance, String> {
        let original: Vec<Vec<f64>> = states.iter().map(|x| self.order.original(x)).collect();
        self.inner.clearance(&original, params, scene)
    }
}

impl DynObservation for Reordered<Arc<dyn DynObservation>, ()> {
    fn names(&self) -> Vec<String> {
        self.inner.names()
    }
    fn observe(&self, x: &[f64], p: &[f64]) -> DVector<f64> {
        self.inner.observe(&self.order.original(x), p)
    }
    fn jacobian(&self, x: &[f64], p: &[f64]) -> ObservationJacobian {
        let j = self.inner.jacobian(&self.order.original(x), p);
        ObservationJacobian {
            y: j.y,
            gx: self.order.columns(&j.gx),
            gp: j.gp,
        }
    }
}

//! The default batched methods of [`DynModel`] (for hand-written implementations) agree with
//! the one-pass versions every [`crate::Model`] gets.

use crate::alloc_tests::{model, problem, Pendulum};
use crate::derivs::{
    DynModel, ExpansionOrder, FinalDerivs, ParamBlocks, StageDerivs, StageExpansion, StageJacobian,
};
use crate::discretize::Discretization;
use crate::model::{ModelInfo, Stage};
use crate::{ddp, optimal_sensitivity, DdpOptions, Problem};
use nalgebra::DVector;

/// Implements only the required per-stage methods, by delegation.
struct HandWritten(Pendulum);

impl DynModel for HandWritten {
    fn info(&self) -> &ModelInfo {
        DynModel::info(&self.0)
    }
    fn dynamics(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> DVector<f64> {
        DynModel::dynamics(&self.0, s, x, u, p)
    }
    fn step(
        &self,
        disc: &Discretization,
        s: Stage,
        x: &[f64],
        u: &[f64],
        p: &[f64],
    ) -> DVector<f64> {
        DynModel::step(&self.0, disc, s, x, u, p)
    }
    fn stage_cost(&self, s: Stage, x: &[f64], u: &[f64], p: &[f64]) -> f64 {
        DynModel::stage_cost(&self.0, s, x, u, p)
    }
    fn final_cost(&self, x: &[f64], p: &[f64]) -> f64 {
        DynModel::final_cost(&self.0, x, p)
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
        self.0.stage_derivs(disc, s, x, u, p, lam_next, wrt)
    }
    fn final_derivs(&self, x: &[f64], p: &[f64], wrt: &[usize]) -> FinalDerivs {
        self.0.final_derivs(x, p, wrt)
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
        self.0.stage_jacobian(disc, s, x, u, p, wrt)
    }
}

#[test]
fn default_batched_methods_agree_with_the_one_pass_versions() {
    let fast = model();
    let slow = HandWritten(model());
    let horizon = 12;
    let pf = problem(&fast, horizon);
    let ps = Problem {
        model: &slow,
        ..pf.clone()
    };
    let sol = ddp::solve(&pf, None, &DdpOptions::default()).unwrap();
    let (x, u, p) = (&sol.traj.x[..horizon], &sol.traj.u[..], &pf.params);
    for order in [
        ExpansionOrder::Exact,
        ExpansionOrder::GaussNewton,
        ExpansionOrder::First,
        ExpansionOrder::Hessians,
    ] {
        let mut a = vec![StageExpansion::zeros(2, 2); horizon];
        let mut b = a.clone();
        fast.stage_expansions(&pf.disc, x, u, p, order, &mut a);
        slow.stage_expansions(&pf.disc, x, u, p, order, &mut b);
        for (a, b) in a.iter().zip(&b) {
            assert!((&a.f - &b.f).amax() <= 1e-14);
            assert!((&a.fx - &b.fx).amax() <= 1e-14 && (&a.fu - &b.fu).amax() <= 1e-14);
            assert!((&a.czz - &b.czz).amax() <= 1e-12);
            assert!(
                (&a.fzz - &b.fzz).amax() <= 1e-10,
                "{}",
                (&a.fzz - &b.fzz).amax()
            );
        }
    }
    let wrt = [0, 1, 2];
    let mut a = vec![ParamBlocks::zeros(2, 2, 3); horizon];
    let mut b = a.clone();
    fast.param_blocks(&pf.disc, x, u, p, &sol.costate, &wrt, &mut a);
    slow.param_blocks(&pf.disc, x, u, p, &sol.costate, &wrt, &mut b);
    for (a, b) in a.iter().zip(&b) {
        assert!((&a.fp - &b.fp).amax() <= 1e-14);
        assert!((&a.hxp - &b.hxp).amax() <= 1e-14 && (&a.hup - &b.hup).amax() <= 1e-14);
    }
    // The solver and the auxiliary system through the defaults reach the same answers.
    let sol_slow = ddp::solve(&ps, None, &DdpOptions::default()).unwrap();
    assert!((sol.cost - sol_slow.cost).abs() <= 1e-10 * sol.cost.abs());
    let sa = optimal_sensitivity(&pf, &sol, &wrt).unwrap();
    let sb = optimal_sensitivity(&ps, &sol, &wrt).unwrap();
    for (a, b) in sa.dx.iter().zip(&sb.dx) {
        assert!((a - b).amax() <= 1e-8 * (1.0 + a.amax()));
    }
}

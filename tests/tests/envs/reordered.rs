//! Tests of the environments' `reordered` code (moved from `plugins/envs`, whose crates build no test binary).

use nalgebra::{DMatrix, DVector};
use oclab_core::BuiltEnv;
use oclab_core::ParamSpec;
use oclab_envs::kit::reordered::*;
use oclab_envs::UrdfArm;
use oclab_oc::{Discretization, DynModel, ExpansionOrder, StageExpansion};
use std::sync::Arc;

/// The permuted one-pass expansions equal the per-stage derivatives of the permuted model
/// (which the environment-walking test checks against finite differences): value, first
/// derivatives, the cost Hessian and each dynamics Hessian `H_zz(e_i) − H_zz(0)`.
#[test]
fn reordered_expansions_match_the_reordered_stage_derivatives() {
    let arm = UrdfArm::two_link_appendix_a2();
    let mut theta = arm.defaults().to_vec();
    *theta.last_mut().unwrap() = 9.8;
    let params = arm
        .info()
        .params
        .iter()
        .zip(&theta)
        .map(|(n, v)| ParamSpec::new(n, *v, ""))
        .collect();
    let env = BuiltEnv::new(Arc::new(arm), params, vec![0.0; 4], 10, 0.01);
    let env = Order::interleaved(2).apply(env);
    let model = env.model.as_ref();
    assert_eq!(model.info().states, ["q1", "dq1", "q2", "dq2"]);
    let disc = Discretization::euler(0.01);
    let x = vec![DVector::from_column_slice(&[0.3, -0.2, 1.1, 0.4])];
    let u = vec![DVector::from_column_slice(&[2.0, -1.5])];
    let mut out = vec![StageExpansion::zeros(4, 2)];
    model.stage_expansions(&disc, &x, &u, &theta, ExpansionOrder::Exact, &mut out);
    let e = &out[0];
    let s = disc.stage(0);
    let hessian = |lam: &[f64]| {
        let d = model.stage_derivs(&disc, s, x[0].as_slice(), u[0].as_slice(), &theta, lam, &[]);
        let mut h = DMatrix::zeros(6, 6);
        h.view_mut((0, 0), (4, 4)).copy_from(&d.hxx);
        h.view_mut((0, 4), (4, 2)).copy_from(&d.hxu);
        h.view_mut((4, 0), (2, 4)).tr_copy_from(&d.hxu);
        h.view_mut((4, 4), (2, 2)).copy_from(&d.huu);
        (d, h)
    };
    let (d, h0) = hessian(&[0.0; 4]);
    let close = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .all(|(p, q)| (p - q).abs() <= 1e-9 * (1.0 + q.abs()))
    };
    assert!(close(e.f.as_slice(), d.f.as_slice()));
    assert!(close(e.fx.as_slice(), d.fx.as_slice()));
    assert!(close(e.fu.as_slice(), d.fu.as_slice()));
    assert!(close(e.cx.as_slice(), d.cx.as_slice()));
    assert!(
        close(e.czz.as_slice(), h0.as_slice()),
        "{:?}\n{:?}",
        e.czz,
        h0
    );
    for i in 0..4 {
        let mut lam = [0.0; 4];
        lam[i] = 1.0;
        let hi = hessian(&lam).1 - &h0;
        assert!(close(e.fzz.column(i).as_slice(), hi.as_slice()), "∂²f_{i}");
    }
}

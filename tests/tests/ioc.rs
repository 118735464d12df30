//! Chapter 2's recovery matrix on the `lqr` environment (spec ch. 2 §4.1, tests T2 and T5).

use oclab_envs::Lqr;
use oclab_methods::ioc::recovery_matrices;
use oclab_oc::{solve, DdpOptions, Discretization, DynModel, Problem};
use std::sync::OnceLock;

/// E1's optimal trajectory (x0 = [2, −2], T = 50 free end) with its costates, and the indices
/// of the weights q1, q2, r in θ.
fn e1() -> (Problem<'static>, oclab_oc::Solution, Vec<usize>) {
    static MODEL: OnceLock<Lqr> = OnceLock::new();
    let model = MODEL.get_or_init(Lqr::new);
    let problem = Problem::new(
        model,
        Discretization::euler(1.0),
        Lqr::DEFAULTS.to_vec(),
        Lqr::X0.to_vec(),
        Lqr::HORIZON,
    )
    .unwrap();
    let sol = solve(&problem, None, &DdpOptions::default()).unwrap();
    let info = DynModel::info(model);
    let weights = ["q1", "q2", "r"]
        .iter()
        .map(|w| info.param_index(w).unwrap())
        .collect();
    (problem, sol, weights)
}

#[test]
fn e1_recovery_rank_reaches_r_plus_n_minus_1_at_l_4_and_the_kernel_holds_the_weights() {
    let (problem, sol, weights) = e1();
    let hs = recovery_matrices(
        problem.model,
        &problem.disc,
        &problem.params,
        &weights,
        &sol.traj,
        0,
        50,
    );
    let ranks: Vec<usize> = hs.iter().map(|h| h.rank(1e-10)).collect();
    println!("rank H(0, l), l = 1..: {:?}", &ranks[..10]);
    for (i, &rank) in ranks.iter().enumerate() {
        let l = i + 1;
        assert_eq!(rank, l.min(4), "rank H(0, {l})");
    }
    let s = hs[3].normalized_singular_values();
    println!("normalized singular values of H(0, 4): {s:?}");
    for l in [4, 5, 10, 25, 50] {
        let w = hs[l - 1].kernel_weights();
        let err = (&w - nalgebra::DVector::from_column_slice(&[0.1, 0.3, 0.6])).amax();
        assert!(err <= 1e-8, "ω̂ at l = {l}: {w:?}");
    }
    // Below the bound the kernel has dimension ≥ 2: one kernel vector is not the weights.
    let w = hs[2].kernel_weights();
    assert!((&w - nalgebra::DVector::from_column_slice(&[0.1, 0.3, 0.6])).amax() > 1e-3);
}

#[test]
fn the_true_weights_and_the_future_costate_are_in_the_kernel_of_every_segment() {
    // H(t, l)·[ω; λ_{t+l+1}] = 0 with the solver's costates (spec T2), for segments anywhere.
    let (problem, sol, weights) = e1();
    let omega: Vec<f64> = weights.iter().map(|&i| problem.params[i]).collect();
    for t in [0, 5, 20, 40] {
        let hs = recovery_matrices(
            problem.model,
            &problem.disc,
            &problem.params,
            &weights,
            &sol.traj,
            t,
            50 - t,
        );
        for (i, h) in hs.iter().enumerate() {
            let l = i + 1;
            // costate[k] = λ_{k+1}.
            let lam = &sol.costate[t + l];
            let z: Vec<f64> = omega.iter().chain(lam.iter()).copied().collect();
            let z = nalgebra::DVector::from_vec(z);
            let hm = h.matrix();
            let residual = (&hm * &z).norm() / (hm.norm() * z.norm());
            assert!(
                residual <= 1e-10,
                "t {t}, l {l}: ‖Hz‖/‖H‖‖z‖ = {residual:e}"
            );
        }
    }
}

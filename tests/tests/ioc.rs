//! Chapter 2's recovery matrix on the `lqr` environment (spec ch. 2 §4.1, tests T2 and T5).

use oclab_envs::Lqr;
use oclab_methods::ioc::{compressed_recovery_matrices, recovery_matrices};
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

#[test]
fn the_compressed_recovery_matrix_has_the_plain_ones_spectrum_and_kernel() {
    // Spec §2.5, T1b: S(t, l) with SᵀS ∝ HᵀH, from t = 3 for l = 1..40, against the plain H.
    let (problem, sol, weights) = e1();
    let args = (
        problem.model,
        &problem.disc,
        &problem.params[..],
        &weights[..],
        &sol.traj,
    );
    let plain = recovery_matrices(args.0, args.1, args.2, args.3, args.4, 3, 40);
    let compressed = compressed_recovery_matrices(args.0, args.1, args.2, args.3, args.4, 3, 40);
    for (i, (h, s)) in plain.iter().zip(&compressed).enumerate() {
        let l = i + 1;
        assert_eq!(s.matrix().shape(), (5, 5), "S is square at every l");
        let (a, b) = (
            h.normalized_singular_values(),
            s.normalized_singular_values(),
        );
        for (x, y) in a.iter().zip(&b) {
            assert!(
                (x - y).abs() <= 1e-12,
                "l {l}: singular values {a:?} vs {b:?}"
            );
        }
        assert_eq!(h.rank(1e-10), s.rank(1e-10), "l {l}");
        // (Below l = 4 two singular values are at rounding level, and κ is their ratio.)
        if l >= 4 {
            let d = (h.kernel_weights() - s.kernel_weights()).amax();
            assert!(d <= 1e-9, "l {l}: kernels differ by {d:e}");
            assert!(s.rank_index() > 1e6, "l {l}: κ {}", s.rank_index());
        }
    }
}

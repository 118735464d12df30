//! Chapter 2's recovery matrix on the `lqr` environment (spec ch. 2 §4, tests T1–T8) and the
//! experiments of `experiments/ioc/` run as users run them.

use crate::harness::{run_file, run_with, Ran};
use oclab_core::Registry;
use oclab_envs::Lqr;
use oclab_methods::ioc::{
    compressed_recovery_matrices, recovery_matrices, weight_error, Form, Jacobians, WeightSolver,
};
use oclab_oc::{solve, DdpOptions, Discretization, DynModel, Problem};
use rand::{Rng, SeedableRng};
use std::sync::OnceLock;

/// The weights of the kernel's null vector (the authors' solver), Σω = 1.
fn null_vector(h: &oclab_methods::ioc::Recovery) -> nalgebra::DVector<f64> {
    WeightSolver::NullVector
        .solve(&h.matrix(), h.h1.ncols())
        .unwrap()
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    registry
}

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
        let w = null_vector(&hs[l - 1]);
        let err = (&w - nalgebra::DVector::from_column_slice(&[0.1, 0.3, 0.6])).amax();
        assert!(err <= 1e-8, "ω̂ at l = {l}: {w:?}");
    }
    // Below the bound the kernel has dimension ≥ 2: one kernel vector is not the weights.
    let w = null_vector(&hs[2]);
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
            let d = (null_vector(h) - null_vector(s)).amax();
            assert!(d <= 1e-9, "l {l}: kernels differ by {d:e}");
            assert!(s.rank_index() > 1e6, "l {l}: κ {}", s.rank_index());
        }
    }
}

/// `values[l − 1]` for l = 1, 2, … of a per-l series (checks the steps are 1, 2, …).
fn by_length(ran: &Ran, label: &str, name: &str) -> Vec<f64> {
    let series = ran.series(label, name);
    for (i, (step, _)) in series.iter().enumerate() {
        assert_eq!(
            *step,
            i as u64 + 1,
            "{label} {name}: steps are the lengths l"
        );
    }
    series.iter().map(|r| r.1).collect()
}

#[test]
fn e01_rank_weights_and_verdict_of_the_lqr_recovery_matrix() {
    let ran = run_file(
        &registry(),
        "experiments/ioc/e01_lqr_minimal_observation.toml",
    );
    let ranks = by_length(&ran, "ioc.recovery", "rank");
    assert_eq!(ranks.len(), 50);
    for (i, &rank) in ranks.iter().enumerate() {
        assert_eq!(rank, (i + 1).min(4) as f64, "rank H(0, {})", i + 1);
    }
    let errors = by_length(&ran, "ioc.recovery", "weight_error");
    let worst = errors[3..].iter().copied().fold(0.0, f64::max);
    println!(
        "E1: e_ω over l = 4..50 at most {worst:.2e}; l = 1..3: {:?}",
        &errors[..3]
    );
    assert!(worst <= 1e-8, "e_ω {worst:e}");
    assert!(
        errors[..3].iter().all(|&e| e > 1e-3),
        "below the bound: {:?}",
        &errors[..3]
    );
    // ω̂ is logged only where it is unique (l ≥ 4).
    assert_eq!(ran.series("ioc.recovery", "theta/q1")[0].0, 4);
    assert_eq!(ran.series("ioc.recovery", "l_min"), vec![(0, 4.0)]);
    let verdict = ran.stop_reason("ioc.recovery");
    assert!(verdict.starts_with("identifiable from l = 4"), "{verdict}");
}

#[test]
fn e02_an_irrelevant_feature_raises_the_rank_and_a_dependent_one_caps_it() {
    let ran = run_file(&registry(), "experiments/ioc/e02_lqr_extra_features.toml");
    let ranks = |label: &str| by_length(&ran, label, "rank");
    // (a): the bound r + n − 1 = 5 reached at l = 5 and kept.
    assert_eq!(
        ranks("lqr_u3/t5"),
        [1.0, 2.0, 3.0, 4.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
    );
    // (d): two equivalent weightings, never above 4 (Lemma 2.2.4), and said so.
    assert_eq!(ranks("lqr_2u2/t5").iter().copied().fold(0.0, f64::max), 4.0);
    for t in ["t5", "t28", "t30"] {
        let label = format!("lqr_2u2/{t}");
        assert!(ranks(&label).iter().all(|&r| r <= 4.0), "{label}");
        let verdict = ran.stop_reason(&label);
        assert!(
            verdict.starts_with("not identifiable: the rank stays at"),
            "{verdict}"
        );
        assert!(
            ran.series(&label, "theta/q1").is_empty(),
            "{label}: no estimate"
        );
    }
    // (b), (c): a plateau at 4 from l = 4 to 5 at least (relative tolerance 1e-10) …
    for label in ["lqr_u3/t28", "lqr_u3/t30"] {
        let r = ranks(label);
        assert_eq!((r[3], r[4]), (4.0, 4.0), "{label}: {r:?}");
        assert!(r.windows(2).all(|w| w[1] >= w[0]), "{label}: {r:?}");
    }
    // … and with the authors' absolute tolerance 1e-15 on H, the thesis's exact plateaus:
    // rank 5 first at l = 9 (t = 28) and l = 7 (t = 30).
    let first_five = |label: &str| ranks(label).iter().position(|&r| r == 5.0).map(|i| i + 1);
    assert_eq!(first_five("lqr_u3/t28.abs"), Some(9));
    assert_eq!(first_five("lqr_u3/t30.abs"), Some(7));
}

#[test]
fn e02_the_plateaus_end_with_the_relative_tolerance_too() {
    // Spec T6: (b) and (c) reach rank 5 by l ≤ 20 with the relative tolerance 1e-10.
    let model = oclab_envs::lqr::Lqr::with_extra_feature(oclab_envs::lqr::ExtraFeature::Cubic);
    let mut params = Lqr::DEFAULTS.to_vec();
    params.push(0.0);
    let problem = Problem::new(
        &model,
        Discretization::euler(1.0),
        params,
        Lqr::X0.to_vec(),
        51,
    )
    .unwrap();
    let opts = DdpOptions {
        tolerance: 1e-13,
        ..DdpOptions::default()
    };
    let sol = solve(&problem, None, &opts).unwrap();
    for t in [28, 30] {
        let jacobians = Jacobians::new(
            &model,
            &problem.disc,
            &problem.params,
            &[6, 7, 8, 9],
            &sol.traj,
        );
        let ranks: Vec<usize> = jacobians
            .growth(t, Form::Plain)
            .up_to(20)
            .map(|h| h.rank(1e-10))
            .collect();
        println!("E2 t = {t}, relative tolerance: {ranks:?}");
        assert!(ranks.contains(&5), "t = {t}: {ranks:?}");
        assert!(ranks.iter().all(|&r| r <= 5));
    }
}

#[test]
fn e03_the_recovery_matrix_beats_inverse_kkt_on_incomplete_data() {
    let ran = run_file(
        &registry(),
        "experiments/ioc/e03_lqr_versus_inverse_kkt.toml",
    );
    for t in [0, 2, 40] {
        let e = by_length(&ran, &format!("recovery.t{t}"), "weight_error");
        assert_eq!(e.len(), 50 - t);
        let worst = e[3..].iter().copied().fold(0.0, f64::max);
        assert!(
            worst <= 1e-6,
            "recovery, t = {t}: e_ω up to {worst:e} for l ≥ 4"
        );
        let kkt = by_length(&ran, &format!("kkt.t{t}"), "weight_error");
        // Exact only when the segment reaches the free end (t + l = T = 50).
        assert!(
            kkt[kkt.len() - 1] <= 1e-8,
            "kkt t = {t} at t + l = T: {:e}",
            kkt[kkt.len() - 1]
        );
        println!(
            "E3 t = {t}: inverse KKT e_ω at l = 10, 20, 30: {:?}",
            [9, 19, 29].map(|i| kkt.get(i))
        );
    }
    let kkt2 = by_length(&ran, "kkt.t2", "weight_error");
    assert!(
        kkt2[..44].iter().all(|&e| e >= 0.1),
        "kkt t = 2, l ≤ 44: {:?}",
        &kkt2[..44]
    );
    let kkt40 = by_length(&ran, "kkt.t40", "weight_error");
    assert!(
        kkt40[..9].iter().all(|&e| e >= 0.1),
        "kkt t = 40, l ≤ 9: {kkt40:?}"
    );
    let kkt0 = by_length(&ran, "kkt.t0", "weight_error");
    assert!(
        (0.005..=0.05).contains(&kkt0[29]),
        "kkt t = 0, l = 30: {}",
        kkt0[29]
    );
}

#[test]
fn e04_a_segment_of_the_infinite_horizon_trajectory_gives_the_weights_from_l_4() {
    let ran = run_file(&registry(), "experiments/ioc/e04_lqr_infinite_horizon.toml");
    let ranks = by_length(&ran, "ioc.recovery", "rank");
    assert_eq!(ranks.len(), 25);
    for (i, &rank) in ranks.iter().enumerate() {
        assert_eq!(rank, (i + 1).min(4) as f64, "rank H(8, {})", i + 1);
    }
    let e = by_length(&ran, "ioc.recovery", "weight_error");
    let worst = e[3..].iter().copied().fold(0.0, f64::max);
    // The second closed-loop mode (0.149^k) has decayed to 2e-7 by t = 8, so σ₂(H̄) ≈ 5e-8 and
    // rounding is amplified to ~1e-9 (measured 1.7e-9 at most).
    println!("E4: e_ω over l = 4..25 at most {worst:.2e}");
    assert!(worst <= 1e-8, "{worst:e}");
}

/// A random LTI system `x⁺ = Ax + Bu` with random weights and a random initial state, as θ
/// and x0.
fn random_lqr(rng: &mut impl Rng) -> (Vec<f64>, Vec<f64>) {
    let mut theta: Vec<f64> = (0..6).map(|_| rng.random_range(-1.2..1.2)).collect();
    theta.extend((0..3).map(|_| rng.random_range(0.05..1.0)));
    let x0 = vec![rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)];
    (theta, x0)
}

#[test]
fn on_random_lti_systems_the_rank_never_decreases_never_exceeds_r_plus_n_minus_1_and_recovers_omega(
) {
    // Lemmas 2.2.3 and 2.2.4 and the noise-free target, over 40 random systems and weights,
    // both forms of H: the rank is non-decreasing in l and ≤ r + n − 1 = 4; whenever it
    // reaches 4 on a well-conditioned segment (σ₂(H̄) ≥ 1e-6, the error is ~ε/σ₂) ω̂ has
    // e_ω ≤ 1e-8.
    let model = Lqr::new();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(18);
    let opts = DdpOptions {
        tolerance: 1e-13,
        ..DdpOptions::default()
    };
    let (mut recovered, mut systems) = (0, 0);
    while systems < 40 {
        let (theta, x0) = random_lqr(&mut rng);
        let a = nalgebra::Matrix2::new(theta[0], theta[1], theta[2], theta[3]);
        let radius = a
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max);
        if a.determinant().abs() < 0.05 || radius > 1.1 {
            // Lemma 2.2.3 needs an invertible ∂f/∂x; and where A grows the trajectory, H/‖H‖_F's
            // small singular values shrink against its largest, so a relative tolerance can
            // lose a rank the exact matrix keeps (E1's A has |λ| = 1).
            continue;
        }
        systems += 1;
        let truth = nalgebra::DVector::from_column_slice(&theta[6..9]);
        let problem = Problem::new(&model, Discretization::euler(1.0), theta, x0, 40).unwrap();
        let sol = solve(&problem, None, &opts).unwrap();
        let jacobians = Jacobians::new(
            &model,
            &problem.disc,
            &problem.params,
            &[6, 7, 8],
            &sol.traj,
        );
        for form in [Form::Plain, Form::Compressed] {
            for t in [0, 7, 20] {
                let mut last = 0;
                for (i, h) in jacobians.growth(t, form).up_to(15).enumerate() {
                    let rank = h.rank(1e-10);
                    assert!(
                        rank >= last,
                        "{form:?} t {t} l {}: rank fell {last} → {rank}",
                        i + 1
                    );
                    assert!(
                        rank <= 4,
                        "{form:?} t {t} l {}: rank {rank} > r + n − 1",
                        i + 1
                    );
                    last = rank;
                    if rank == 4 && h.normalized_singular_values()[1] >= 1e-6 {
                        let w = WeightSolver::LeastSquares.solve(&h.matrix(), 3).unwrap();
                        let e = weight_error(&w, &truth, true);
                        assert!(e <= 1e-8, "{form:?} t {t} l {}: e_ω {e:e}", i + 1);
                        recovered += 1;
                    }
                }
            }
        }
    }
    println!("{recovered} well-conditioned identifiable segments recovered");
    assert!(recovered > 500, "the property was exercised: {recovered}");
}

#[test]
fn degenerate_inputs_get_a_verdict_or_an_error_never_an_estimate() {
    let run = |env: &str, method: &str| {
        let text = format!(
            "name = \"ioc-degenerate\"\n[leaderboard]\nmetric = \"weight_error\"\n[[env]]\n{env}\n[env.data]\nsource = \"optimal\"\ntolerance = 1e-13\n[[method]]\n{method}\n"
        );
        run_with(&registry(), &text, true)
    };
    // An uncontrollable system (B = 0): H = 0, nothing identifiable.
    let ran = run(
        "name = \"lqr\"\nlearn = [\"q1\", \"q2\", \"r\"]\nparams = { b1 = 0.0, b2 = 0.0 }",
        "name = \"ioc.recovery\"",
    );
    let verdict = ran.stop_reason("ioc.recovery");
    assert!(verdict.starts_with("not identifiable"), "{verdict}");
    assert!(ran.series("ioc.recovery", "theta/q1").is_empty());
    assert!(ran
        .store
        .params(&ran.key("ioc.recovery"))
        .unwrap()
        .iter()
        .all(|p| p.0 != oclab_core::store::ParamKind::Final));
    // Fewer observations than the bound ⌈(r + n − 1)/m⌉ = 4.
    let ran = run(
        "name = \"lqr\"\nlearn = [\"q1\", \"q2\", \"r\"]",
        "name = \"ioc.recovery\"\nsettings = { max_length = 3 }",
    );
    let verdict = ran.stop_reason("ioc.recovery");
    assert!(
        verdict.starts_with("not identifiable: too few observations"),
        "{verdict}"
    );
    // A segment outside the data, and a learned parameter that is not a cost weight: errors
    // naming the setting or the parameter.
    for (env, method, want) in [
        (
            "name = \"lqr\"\nlearn = [\"q1\", \"q2\", \"r\"]",
            "name = \"ioc.recovery\"\nsettings = { start = 50 }",
            "settings.start = 50",
        ),
        (
            "name = \"lqr\"\nlearn = [\"q1\", \"q2\", \"r\"]",
            "name = \"ioc.kkt\"\nsettings = { start = 10, max_length = 41 }",
            "settings.max_length = 41",
        ),
        (
            "name = \"lqr\"\nlearn = [\"q1\", \"a11\"]",
            "name = \"ioc.recovery\"",
            "`a11` enters the dynamics",
        ),
    ] {
        let ran = run(env, method);
        let run = ran
            .store
            .find_run(&ran.manifest.runs[0].key(oclab_core::identity::CODE_VERSION))
            .unwrap();
        assert_eq!(run.status.to_string(), "failed", "{method}");
        let error = run.error.unwrap_or_default();
        assert!(error.contains(want), "{error}");
    }
}

/// The `[[env]]` of the chapter-2 arm experiments (E5–E9): the Appendix A.2 arm, torque
/// features `features`, the fixed-end trajectory of E5, noise `noise` on states and controls.
fn arm_env(features: &str, learn: &str, noise: f64) -> String {
    format!(
        r#"[[env]]
name = "arm"
options = {{ inertia = "appendix_a2", cost = "features", features = "{features}" }}
params = {{ g = 9.8 }}
x0 = [0.0, 0.0, 0.0, 0.0]
horizon = 101
dt = 0.01
learn = {learn}

[env.data]
source = "optimal"
goal = [1.5707963267948966, -1.5707963267948966, 0.0, 0.0]
tolerance = 1e-12
noise = {noise:e}
noise_controls = true
"#
    )
}

/// Mean over the runs of `method` (all seeds) at each value of the one sweep, by sweep value
/// in the manifest's order, of the final value of `metric`.
fn mean_by_sweep(ran: &Ran, method: &str, metric: &str) -> Vec<(String, f64)> {
    let mut out: Vec<(String, Vec<f64>)> = Vec::new();
    for run in ran
        .manifest
        .runs
        .iter()
        .filter(|r| r.method.label == method)
    {
        let key = run.key(oclab_core::identity::CODE_VERSION);
        let value = ran
            .store
            .metrics(&key, Some(metric))
            .unwrap()
            .last()
            .map_or(f64::NAN, |r| r.value);
        let point = run.sweep.join(", ");
        match out.iter_mut().find(|(p, _)| *p == point) {
            Some((_, v)) => v.push(value),
            None => out.push((point, vec![value])),
        }
    }
    out.into_iter()
        .map(|(p, v)| (p, v.iter().sum::<f64>() / v.len() as f64))
        .collect()
}

#[test]
fn e05_noise_free_arm_l_min_sits_at_its_bound_and_the_weights_are_exact() {
    let ran = run_file(&registry(), "experiments/ioc/e05_arm_trajectory.toml");
    let l_min = ran.series("ioc.incremental", "l_min");
    assert_eq!(l_min.len(), 98, "starts 0 … 97 (t = 98 runs out of data)");
    // Spec T9: never below ⌈(r+n−1)/m⌉ = 3, and at it for most starts.
    assert!(l_min.iter().all(|r| r.1 >= 3.0));
    let at_bound = l_min.iter().filter(|r| r.1 == 3.0).count();
    assert!(
        at_bound >= 85,
        "{at_bound} of 98 starts at the bound: {l_min:?}"
    );
    // Within 100× the data's own PMP tolerance (1e-12): measured 1.6e-11 at most.
    let worst = ran.values_max("ioc.incremental", "weight_error");
    println!("E5: e_ω at most {worst:.2e}, {at_bound} starts at l_min = 3");
    assert!(worst <= 1e-10, "{worst:e}");
}

#[test]
fn irrelevant_features_get_zero_weight_and_never_shorten_l_min_on_noise_free_data() {
    // Spec T10, on E5's noise-free trajectory.
    let text = format!(
        "name = \"ioc-t10\"\n[leaderboard]\nmetric = \"mean_weight_error\"\n{}\n[[method]]\nname = \"ioc.incremental\"\nsettings = {{ accept = \"rank\" }}\n[[sweep]]\ntarget = \"arm\"\nsetting = \"options.features\"\nvalues = [\"torque\", \"torque5\", \"torque7\"]\n",
        arm_env("torque", "[\"w_*\"]", 0.0)
    );
    let ran = run_with(&registry(), &text, false);
    let runs = &ran.manifest.runs;
    let series = |i: usize, name: &str| -> Vec<(u64, f64)> {
        let key = runs[i].key(oclab_core::identity::CODE_VERSION);
        ran.store
            .metrics(&key, Some(name))
            .unwrap()
            .iter()
            .map(|r| (r.step, r.value))
            .collect()
    };
    let base = series(0, "l_min");
    for (i, extra) in [
        (1, vec!["tau1_cu", "tau2_cu"]),
        (
            2,
            vec!["tau1_cu", "tau2_cu", "tau1_tau2_sq", "tau1_sq_tau2"],
        ),
    ] {
        let l = series(i, "l_min");
        for (t, v) in &l {
            let before = base
                .iter()
                .find(|b| b.0 == *t)
                .map_or(f64::INFINITY, |b| b.1);
            assert!(
                *v >= before,
                "r = {}: l_min({t}) = {v} < {before}",
                3 + extra.len()
            );
        }
        for name in extra {
            let w = series(i, &format!("theta/w_{name}"));
            let worst = w.iter().map(|r| r.1.abs()).fold(0.0, f64::max);
            assert!(worst <= 1e-8, "ω̂ of the irrelevant {name}: up to {worst:e}");
        }
    }
}

#[test]
fn e06_l_min_grows_with_the_noise_while_the_error_stays_small() {
    // Spec S1 on 3 noise levels × 3 seeds, with the authors' conventions for Table 2.1.
    let method = "[[method]]\nname = \"ioc.incremental\"\nsettings = { gamma = 45.0, min_rows_factor = 2, authors_length_count = true, solver = \"bounded\" }\n";
    let text = format!(
        "name = \"ioc-s1\"\nseeds = [0, 1, 2]\n[leaderboard]\nmetric = \"mean_weight_error\"\n{}\n{method}[[sweep]]\ntarget = \"arm\"\nsetting = \"data.noise\"\nvalues = [1e-5, 1e-3, 1e-2]\n",
        arm_env("torque", "[\"w_*\"]", 0.0)
    );
    let ran = run_with(&registry(), &text, false);
    let fraction = mean_by_sweep(&ran, "ioc.incremental", "mean_l_min_fraction");
    let error = mean_by_sweep(&ran, "ioc.incremental", "mean_weight_error");
    println!("S1: mean l_min/T {fraction:?}\n    mean e_ω {error:?}");
    assert!(
        (0.07..=0.09).contains(&fraction[0].1),
        "σ = 1e-5: {}",
        fraction[0].1
    );
    assert!(fraction.windows(2).all(|w| w[1].1 > w[0].1), "{fraction:?}");
    assert!(error.iter().all(|e| e.1 <= 0.03), "{error:?}");
}

#[test]
fn e07_e08_e09_trends_more_features_longer_windows_kappa_grows_with_l_larger_gamma_smaller_error() {
    let env = arm_env("torque", "[\"w_*\"]", 1e-4);
    // S2: l_min grows with the number of candidate features, the error stays small.
    let text = format!(
        "name = \"ioc-s2\"\nseeds = [0, 1, 2]\n[leaderboard]\nmetric = \"mean_weight_error\"\n{env}\n[[method]]\nname = \"ioc.incremental\"\nsettings = {{ min_rows_factor = 2, authors_length_count = true }}\n[[sweep]]\ntarget = \"arm\"\nsetting = \"options.features\"\nvalues = [\"torque\", \"torque5\", \"torque7\"]\n"
    );
    let ran = run_with(&registry(), &text, false);
    let fraction = mean_by_sweep(&ran, "ioc.incremental", "mean_l_min_fraction");
    let error = mean_by_sweep(&ran, "ioc.incremental", "mean_weight_error");
    println!("S2: {fraction:?} {error:?}");
    assert!(fraction.windows(2).all(|w| w[1].1 > w[0].1), "{fraction:?}");
    assert!(error.iter().all(|e| e.1 <= 0.03), "{error:?}");

    // S3: κ(0, l) grows with l and falls with σ.
    let env = arm_env("torque", "[\"w_*\"]", 1e-3);
    let text = format!(
        "name = \"ioc-s3\"\nseeds = [0, 1, 2]\n[leaderboard]\nmetric = \"kappa\"\n{env}\n[[method]]\nname = \"ioc.recovery\"\nsettings = {{ form = \"compressed\" }}\n[[sweep]]\ntarget = \"arm\"\nsetting = \"data.noise\"\nvalues = [1e-3, 1e-2]\n"
    );
    let ran = run_with(&registry(), &text, false);
    let median_kappa = |noise: &str, l: u64| -> f64 {
        let mut v: Vec<f64> = ran
            .manifest
            .runs
            .iter()
            .filter(|r| r.sweep.join("").contains(noise))
            .map(|r| {
                let key = r.key(oclab_core::identity::CODE_VERSION);
                let rows = ran.store.metrics(&key, Some("kappa")).unwrap();
                rows.iter().find(|m| m.step == l).map_or(0.0, |m| m.value)
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for noise in ["0.001", "0.01"] {
        let k: Vec<f64> = [20, 30, 50, 75, 100]
            .iter()
            .map(|&l| median_kappa(noise, l))
            .collect();
        println!("S3 σ = {noise}: median κ at l = 20, 30, 50, 75, 100: {k:?}");
        assert!(k.windows(2).all(|w| w[1] > w[0]), "σ = {noise}: {k:?}");
    }
    for l in [20, 50, 100] {
        assert!(
            median_kappa("0.001", l) > median_kappa("0.01", l),
            "l = {l}"
        );
    }

    // S4: a larger γ, a longer l_min and a smaller error (10× from γ = 10 to 500).
    let text = format!(
        "name = \"ioc-s4\"\nseeds = [0, 1, 2]\n[leaderboard]\nmetric = \"mean_weight_error\"\n{env}\n[[method]]\nname = \"ioc.incremental\"\nsettings = {{ solver = \"null_vector\" }}\n[[sweep]]\ntarget = \"ioc.incremental\"\nsetting = \"gamma\"\nvalues = [10.0, 100.0, 500.0]\n"
    );
    let ran = run_with(&registry(), &text, false);
    let fraction = mean_by_sweep(&ran, "ioc.incremental", "mean_l_min_fraction");
    let error = mean_by_sweep(&ran, "ioc.incremental", "mean_weight_error");
    println!("S4: {fraction:?} {error:?}");
    assert!(
        fraction.windows(2).all(|w| w[1].1 >= w[0].1),
        "{fraction:?}"
    );
    assert!(error[2].1 * 10.0 <= error[0].1, "{error:?}");
}

#[test]
fn multiphase_recovers_three_phases_and_beats_the_windowed_kkt_baseline() {
    // Spec T14 on E10 shortened to 3 × 300 steps of 3 ms (the same motion and weights, noise-free).
    let text = r#"
name = "ioc-t14"
[leaderboard]
metric = "mean_weight_error"

[[env]]
name = "arm"
options = { inertia = "appendix_a2", cost = "features", features = "torque2" }
params = { g = 9.8 }
x0 = [0.0, 0.0, 0.0, 0.0]
dt = 0.003
learn = ["w_tau1_sq", "w_tau2_sq"]

[env.data]
source = "optimal"
tolerance = 1e-12
phases = [
  { steps = 300, goal = [-0.5235987755982988, -1.0471975511965976, 0.0, 0.0], params = { w_tau1_sq = 0.75, w_tau2_sq = 0.25 } },
  { steps = 300, goal = [0.7853981633974483, 1.5707963267948966, 0.0, 0.0], params = { w_tau1_sq = 0.5, w_tau2_sq = 0.5 } },
  { steps = 300, goal = [-0.5235987755982988, -1.0471975511965976, 0.0, 0.0], params = { w_tau1_sq = 0.2, w_tau2_sq = 0.8 } },
]

[[method]]
name = "ioc.multiphase"
settings = { min_rows_factor = 2, max_length = 300 }

[[method]]
name = "ioc.kkt_window"
settings = { window = 285 }
"#;
    let ran = run_with(&registry(), text, false);
    let starts: Vec<f64> = (1..=3)
        .map(|j| ran.series("ioc.multiphase", &format!("phase_start/{j}"))[0].1)
        .collect();
    println!(
        "T14: phase starts {starts:?}; {}",
        ran.stop_reason("ioc.multiphase")
    );
    assert_eq!(ran.series("ioc.multiphase", "phases_detected")[0].1, 3.0);
    for (got, want) in starts.iter().zip([0.0, 300.0, 600.0]) {
        assert!((got - want).abs() <= 5.0, "phase start {got} vs {want}");
    }
    // Inside each phase, away from its boundaries, the weights exactly.
    let w1 = ran.series("ioc.multiphase", "theta/w_tau1_sq");
    for (range, want) in [(10..285, 0.75), (310..585, 0.5), (610..880, 0.2)] {
        let worst = w1[range.clone()]
            .iter()
            .map(|r| (r.1 - want).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 1e-6, "ω̂1 over {range:?}: off by up to {worst:e}");
    }
    let e = ran.series("ioc.multiphase", "mean_weight_error")[0].1;
    let kkt = ran.series("ioc.kkt_window", "mean_weight_error")[0].1;
    println!("T14: e_ω {e:.3e}, windowed KKT {kkt:.3e}");
    assert!(e <= 0.005, "{e}");
    assert!(kkt >= 10.0 * e, "windowed KKT {kkt} against {e}");
}

#[test]
fn e11_one_segment_identifies_the_weights_and_a_shorter_one_does_not() {
    let ran = run_file(
        &registry(),
        "experiments/ioc/e11_arm_segment_identifiability.toml",
    );
    // Spec T12: rank R([10, 20]) = 3 = r − 1 and its kernel with ω₁ = 1 is [1, 5, 4, 1].
    assert_eq!(
        ran.series("segment.10-20", "segment/10-20/rank"),
        vec![(0, 3.0)]
    );
    let central = ran.series("segment.10-20", "centralized_weight_error")[0].1;
    assert!(central.sqrt() <= 1e-6, "‖ω_c − ω‖ = {:e}", central.sqrt());
    // rank R([10, 12]) = 2: the verdict, no estimate.
    assert_eq!(
        ran.series("segment.10-12", "segment/10-12/rank"),
        vec![(0, 2.0)]
    );
    let verdict = ran.stop_reason("segment.10-12");
    assert!(verdict.starts_with("not identifiable"), "{verdict}");
    assert!(ran.series("segment.10-12", "weight_error").is_empty());
}

#[test]
fn e12_five_processors_agree_on_the_weights_at_the_computed_rate() {
    let ran = run_file(&registry(), "experiments/ioc/e12_arm_distributed.toml");
    // Spec T12: every segment of Table 2.4 effective under convention B, with these ranks.
    for (segment, rank) in [
        ("10-15", 3.0),
        ("20-25", 3.0),
        ("30-31", 0.0),
        ("50-52", 2.0),
        ("61-65", 3.0),
        ("65-66", 0.0),
        ("75-78", 3.0),
        ("90-97", 3.0),
    ] {
        for label in ["ioc.distributed", "normalized"] {
            let effective = ran.series(label, &format!("segment/{segment}/effective"));
            assert_eq!(effective, vec![(0, 1.0)], "{label} [{segment}]");
            let got = ran.series(label, &format!("segment/{segment}/rank"));
            assert_eq!(got, vec![(0, rank)], "{label} [{segment}]");
        }
    }
    // Spec T13: the distance to the centralized solution decays as ρ₂^k (within 10 % of
    // 1 − ρ₂), and the normalized run reaches e_ω ≤ 1e-10.
    for label in ["ioc.distributed", "normalized"] {
        let rho = ran.series(label, "spectral_radius")[0].1;
        let d = ran.series(label, "solution_error");
        let at = |k: u64| d.iter().find(|r| r.0 == k).unwrap().1;
        let (a, b) = (2000, 12000);
        let measured = (at(b) / at(a)).powf(1.0 / (b - a) as f64);
        println!(
            "E12 {label}: ρ₂ = {rho:.7}, measured {measured:.7}, final e_ω {:.3e}",
            ran.series(label, "weight_error").last().unwrap().1
        );
        assert!(
            ((1.0 - measured) - (1.0 - rho)).abs() <= 0.1 * (1.0 - rho),
            "{label}: measured rate {measured} against ρ₂ = {rho}"
        );
    }
    let (_, last) = ran.first_last("normalized", "weight_error");
    assert!(last <= 1e-10, "{last:e}");
}

#[test]
fn ranks_and_weights_do_not_depend_on_the_state_order_the_scale_or_the_feature_order() {
    // Spec T11. State order, on E5's noise-free arm: the interleaved state [q1, dq1, q2, dq2]
    // (thesis §2.4) gives the same l_min(t) and ω̂(t) as [q1, q2, dq1, dq2].
    let run = |order: &str, goal: &str| {
        let text = format!(
            r#"name = "ioc-t11"
[leaderboard]
metric = "mean_weight_error"
[[env]]
name = "arm"
options = {{ inertia = "appendix_a2", cost = "features", features = "torque", state_order = "{order}" }}
params = {{ g = 9.8 }}
x0 = [0.0, 0.0, 0.0, 0.0]
horizon = 101
dt = 0.01
learn = ["w_tau1_sq", "w_tau2_sq", "w_tau1_tau2"]
[env.data]
source = "optimal"
goal = {goal}
tolerance = 1e-12
[[method]]
name = "ioc.incremental"
settings = {{ accept = "rank" }}
"#
        );
        let ran = run_with(&registry(), &text, false);
        let l = ran.series("ioc.incremental", "l_min");
        let w = ran.series("ioc.incremental", "theta/w_tau1_sq");
        (l, w)
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    let (l_a, w_a) = run(
        "joints_first",
        &format!("[{half_pi}, {}, 0.0, 0.0]", -half_pi),
    );
    let (l_b, w_b) = run(
        "interleaved",
        &format!("[{half_pi}, 0.0, {}, 0.0]", -half_pi),
    );
    assert_eq!(l_a, l_b, "l_min(t), state order");
    for (a, b) in w_a.iter().zip(&w_b) {
        assert!(
            (a.1 - b.1).abs() <= 1e-9,
            "t = {}: ω̂1 {} vs {}",
            a.0,
            a.1,
            b.1
        );
    }

    // Scale: c·H has the same κ, ranks and ω̂.
    let (problem, sol, weights) = e1();
    let hs = recovery_matrices(
        problem.model,
        &problem.disc,
        &problem.params,
        &weights,
        &sol.traj,
        3,
        12,
    );
    for h in &hs {
        let scaled = oclab_methods::ioc::Recovery {
            h1: &h.h1 * 7.3,
            h2: &h.h2 * 7.3,
        };
        assert_eq!(h.rank(1e-10), scaled.rank(1e-10));
        let (k, ks) = (h.rank_index(), scaled.rank_index());
        assert!(k == ks || ((k - ks) / k).abs() <= 1e-9, "κ {k} vs {ks}");
        let w = WeightSolver::LeastSquares.solve(&h.matrix(), 3);
        let ws = WeightSolver::LeastSquares.solve(&scaled.matrix(), 3);
        if let (Ok(w), Ok(ws)) = (w, ws) {
            assert!((w - ws).amax() <= 1e-12);
        }
    }

    // Feature order: learning [r, q1, q2] permutes ω̂.
    let text = |learn: &str| {
        format!(
        "name = \"ioc-t11-order\"\n[leaderboard]\nmetric = \"weight_error\"\n[[env]]\nname = \"lqr\"\nlearn = {learn}\n[env.data]\nsource = \"optimal\"\ntolerance = 1e-13\n[[method]]\nname = \"ioc.recovery\"\n"
    )
    };
    let a = run_with(&registry(), &text("[\"q1\", \"q2\", \"r\"]"), false);
    let b = run_with(&registry(), &text("[\"r\", \"q1\", \"q2\"]"), false);
    for name in ["theta/q1", "theta/q2", "theta/r", "rank"] {
        let (x, y) = (
            a.series("ioc.recovery", name),
            b.series("ioc.recovery", name),
        );
        assert_eq!(x.len(), y.len(), "{name}");
        for (p, q) in x.iter().zip(&y) {
            assert!(
                (p.1 - q.1).abs() <= 1e-12,
                "{name} at l = {}: {} vs {}",
                p.0,
                p.1,
                q.1
            );
        }
    }
}

/// The final value of `metric` of every run of `method`, with the run's sweep point.
fn finals(ran: &Ran, method: &str, metric: &str) -> Vec<(String, f64)> {
    ran.manifest
        .runs
        .iter()
        .filter(|r| r.method.label == method)
        .map(|run| {
            let key = run.key(oclab_core::identity::CODE_VERSION);
            let rows = ran.store.metrics(&key, Some(metric)).unwrap();
            let value = rows.last().map_or(f64::NAN, |r| r.value);
            (run.sweep.join(", "), value)
        })
        .collect()
}

#[test]
fn e13_synthetic_squats_segment_at_their_phase_boundaries_with_their_weights() {
    let ran = run_file(&registry(), "experiments/ioc/e13_squat_segmentation.toml");
    // Noise-free (the first sweep point): every phase start found to within 3 steps, and inside
    // every phase (away from the windows that reach into the next) the phase's weights.
    let label = "multiphase.0.8";
    let truth = [0, 100, 200, 280, 380, 480, 560, 660, 760];
    assert_eq!(ran.series(label, "phases_detected")[0].1, 9.0);
    for (j, want) in truth.iter().enumerate() {
        let got = ran.series(label, &format!("phase_start/{}", j + 1))[0].1;
        assert!(
            (got - *want as f64).abs() <= 3.0,
            "phase {j}: {got} vs {want}"
        );
    }
    let w = ran.series(label, "theta/w_acceleration");
    for (j, start) in truth.iter().enumerate() {
        let end = truth.get(j + 1).copied().unwrap_or(840);
        let want = if j % 3 == 2 { 0.58 } else { 0.98 };
        for &(t, got) in &w[start + 2..end - 62] {
            assert!(
                (got - want).abs() <= 1e-6,
                "ω̂_acc({t}) = {got}, phase {want}"
            );
        }
    }
    let accuracy = finals(&ran, label, "segmentation_accuracy");
    let balanced = finals(&ran, label, "balanced_accuracy");
    let kkt = finals(&ran, "kkt_window.0.8", "segmentation_accuracy");
    println!("E13: accuracy {accuracy:?}, balanced {balanced:?}, windowed KKT {kkt:?}");
    assert!(accuracy[0].1 >= 0.95 && balanced[0].1 >= 0.95);
    // The windowed KKT baseline segments worse; noise makes both formulas drop.
    assert!(kkt[0].1 + 0.1 <= accuracy[0].1);
    assert!(accuracy.windows(2).all(|w| w[1].1 < w[0].1), "{accuracy:?}");
    let active = ran.series(label, "mean_theta_active/w_acceleration")[0].1;
    assert!((active - 0.98).abs() <= 0.01, "{active}");
}

#[test]
fn e14_the_rest_of_a_synthetic_motion_is_predicted_from_its_first_steps() {
    let ran = run_file(&registry(), "experiments/ioc/e14_squat_prediction.toml");
    let runs = |metric| finals(&ran, "ioc.predict", metric);
    let (l_min, error, weights) = (
        runs("l_min"),
        runs("prediction_error"),
        runs("weight_error"),
    );
    assert_eq!(l_min.len(), 24);
    for ((point, l), ((_, e), (_, w))) in l_min.iter().zip(error.iter().zip(&weights)) {
        if point.ends_with("data.noise = 0.0") {
            // Exact data: T_c = ⌈(r + n)/m⌉ = ⌈13/3⌉ (the first square H), the weights to
            // rounding and the prediction to the solves' tolerance.
            assert_eq!(*l, 5.0, "{point}");
            assert!(*w <= 1e-10 && *e <= 1e-6, "{point}: e_ω {w:e}, e {e:e}");
        } else {
            assert!(*w <= 0.1 && *e <= 0.05, "{point}: e_ω {w:e}, e {e:e}");
        }
    }
    // The final trajectory: the observed start, then the prediction, as long as the data.
    let key = ran.key("ioc.predict");
    let path = ran
        .results
        .join("runs")
        .join(oclab_core::identity::run_id(&key))
        .join("trajectories.mcap");
    let file = oclab_core::trajlog::read_trajectories(&path).unwrap();
    let last = file.on(oclab_core::trajlog::Channel::Final).last().unwrap();
    assert_eq!(last.x.len(), 25);
}

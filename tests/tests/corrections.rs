//! Chapter 5, learning from directional corrections (spec ch. 5 §3.9): the cut of a correction
//! against finite differences, and the experiments of `experiments/corrections/` run as users
//! run them.

use crate::harness::{run_file, run_with, Ran};
use nalgebra::DVector;
use oclab_core::store::RunStatus;
use oclab_core::{Registry, SettingValue, Settings};
use oclab_methods::corrections::{Correction, ReducedGradient};
use oclab_oc::{Discretization, Problem};
use rand::{Rng, SeedableRng};

fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    registry
}

#[test]
fn the_reduced_gradient_is_affine_in_the_weights_and_matches_finite_differences() {
    // Spec T5-1: ∇_u J(u, θ) = Gθ + g for random controls and weights, states re-simulated;
    // G and g do not depend on θ (one map serves every θ); T5-9: cuts of rounds add.
    let registry = registry();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    for name in ["pendulum", "arm", "quadrotor"] {
        let env = registry.env(name).unwrap();
        let mut options = Settings::defaults(&env.options());
        for (key, value) in [("cost", "features"), ("features", "poly")] {
            options
                .0
                .insert(key.into(), SettingValue::Text(value.into()));
        }
        let built = env.build(&options).unwrap();
        let model = built.model.as_ref();
        let learn: Vec<usize> = (0..built.params.len())
            .filter(|&i| built.params[i].name.starts_with("w_"))
            .collect();
        let disc = Discretization::euler(built.dt);
        let horizon = 6;
        let m = model.info().m();
        let hover = built.cold_start(&built.x0.clone(), 1);
        let base: Vec<f64> = built.params.iter().map(|p| p.default).collect();
        let controls: Vec<DVector<f64>> = (0..horizon)
            .map(|_| {
                let mut u = DVector::from_fn(m, |_, _| rng.random_range(-0.5..0.5));
                if let Some(h) = &hover {
                    u += &h[0];
                }
                u
            })
            .collect();
        let mut params = base.clone();
        for &i in &learn {
            params[i] = rng.random_range(0.1..2.0);
        }
        let problem = Problem::new(model, disc, params.clone(), built.x0.clone(), horizon).unwrap();
        let traj = problem.rollout(&controls).unwrap();
        // The map is built at the defaults' weights and evaluated at `params`' weights.
        let map = ReducedGradient::along(model, &disc, &base, &learn, &traj);
        let theta = DVector::from_iterator(learn.len(), learn.iter().map(|&i| params[i]));
        let grad = map.gradient(&theta);
        let cost = |u: &[DVector<f64>]| problem.cost(&problem.rollout(u).unwrap());
        let mut worst: f64 = 0.0;
        for t in 0..horizon {
            for j in 0..m {
                let h = 1e-6 * (1.0 + controls[t][j].abs());
                let (mut up, mut down) = (controls.clone(), controls.clone());
                up[t][j] += h;
                down[t][j] -= h;
                let fd = (cost(&up) - cost(&down)) / (2.0 * h);
                let err = (grad[t][j] - fd).abs() / (1.0 + fd.abs());
                worst = worst.max(err);
            }
        }
        println!("{name}: reduced gradient against central differences, worst {worst:.1e}");
        assert!(worst < 1e-6, "{name}: {worst:e}");
        let a = |t: usize, v: f64| Correction {
            t,
            a: DVector::from_element(m, v),
        };
        let (one, two) = (map.cut(&[a(1, 1.0)]), map.cut(&[a(4, -1.0)]));
        let both = map.cut(&[a(1, 1.0), a(4, -1.0)]);
        assert!((&both.h - (&one.h + &two.h)).amax() <= 1e-12 * (1.0 + both.h.amax()));
        assert!((both.b - one.b - two.b).abs() <= 1e-12 * (1.0 + both.b.abs()));
    }
}

/// The final value of `metric` of every run of `label`, by seed.
fn finals(ran: &Ran, label: &str, metric: &str) -> Vec<f64> {
    ran.manifest
        .runs
        .iter()
        .filter(|r| r.method.label == label)
        .map(|run| {
            let key = run.key(oclab_core::identity::CODE_VERSION);
            let rows = ran.store.metrics(&key, Some(metric)).unwrap();
            rows.iter()
                .max_by_key(|r| r.step)
                .map_or(f64::NAN, |r| r.value)
        })
        .collect()
}

/// Every run of `label`: θ* satisfies every cut (`cut/h/<w>`, `cut/b`, spec T5-3), the cut passed
/// through the guess (T5-2), and with the MVE rule `log det B` stays below the volume bound.
fn check_cuts(ran: &Ran, label: &str, names: &[&str], truth: &[f64], mve: bool) {
    for run in ran.manifest.runs.iter().filter(|r| r.method.label == label) {
        let key = run.key(oclab_core::identity::CODE_VERSION);
        let series = |name: &str| ran.series_of(&key, name);
        let b = series("cut/b");
        assert!(!b.is_empty(), "{label}: no cuts");
        let h: Vec<Vec<(u64, f64)>> = names
            .iter()
            .map(|n| series(&format!("cut/h/{n}")))
            .collect();
        for (i, (step, b)) in b.iter().enumerate() {
            let value: f64 = h.iter().zip(truth).map(|(h, t)| h[i].1 * t).sum::<f64>() + b;
            assert!(
                value < 0.0,
                "{label} seed {}: cut {step} excludes θ*",
                run.seed
            );
        }
        assert!(series("cut/residual").iter().all(|r| r.1 <= 1e-6));
        if mve {
            let (logdet, bound) = (series("log_det_B"), series("log_volume_bound"));
            for (d, v) in logdet.iter().zip(&bound) {
                assert!(
                    d.1 <= v.1,
                    "{label}: log det B = {} above {} at {}",
                    d.1,
                    v.1,
                    d.0
                );
            }
        }
    }
}

#[test]
fn the_pendulum_learns_theta_from_simulated_corrections_with_every_centre_rule() {
    // Spec T5-7 and T5-12 (Fig. 5.5): K = 55 rounds; the MVE rule ends within 0.05 of θ* on
    // every seed and 50 times closer than it started; every rule keeps θ* in every cut.
    let ran = run_file(
        &registry(),
        "experiments/corrections/pendulum_simulated.toml",
    );
    let names = ["w_q_sq", "w_q", "w_dq_sq", "w_u_sq"];
    assert_eq!(ran.series("corrections.mve", "K")[0].1, 55.0);
    let start = ran.series("corrections.mve", "theta_error")[0].1;
    assert!(
        (start - 4.0).abs() < 1e-9,
        "θ_1 is the box centre: e_θ = {start}"
    );
    for rule in ["mve", "chebyshev", "analytic", "gravity"] {
        let label = format!("corrections.{rule}");
        let errors = finals(&ran, &label, "theta_error");
        println!("pendulum, {rule}: e_θ(K) by seed {errors:?}");
        check_cuts(&ran, &label, &names, &[0.5; 4], rule == "mve");
        if rule != "chebyshev" {
            assert!(
                errors.iter().all(|&e| e < 0.05 && e < start / 50.0),
                "{rule}: {errors:?}"
            );
        }
    }
}

#[test]
fn the_pendulum_learns_another_theta_inside_the_box() {
    // θ* is any point of Ω₀, set like any parameter (`--set` works the same way).
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../experiments/corrections/pendulum_simulated.toml"
    ))
    .unwrap()
    .replace(
        "learn = [",
        "params = { w_q_sq = 1.2, w_q = 2.0, w_dq_sq = 0.3, w_u_sq = 0.8 }\nlearn = [",
    );
    let text = text
        .split("[[method]]")
        .take(2)
        .collect::<Vec<_>>()
        .join("[[method]]");
    let ran = run_with(&registry(), &text, false);
    let errors = finals(&ran, "corrections.mve", "theta_error");
    println!("pendulum, θ* = [1.2, 2, 0.3, 0.8]: e_θ(K) by seed {errors:?}");
    assert!(errors.iter().all(|&e| e < 0.05), "{errors:?}");
    check_cuts(
        &ran,
        "corrections.mve",
        &["w_q_sq", "w_q", "w_dq_sq", "w_u_sq"],
        &[1.2, 2.0, 0.3, 0.8],
        true,
    );
}

#[test]
fn the_arm_learns_theta_from_simulated_corrections() {
    // Spec T5-7 (Figs. 5.6–5.7): K = 83 rounds, every seed within 0.05 of θ* = 1 (the
    // manifest's MVE rule; its other rules take 40 s more and are in REPRODUCTION.md).
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../experiments/corrections/arm_simulated.toml"
    ))
    .unwrap();
    let text = text
        .split("[[method]]")
        .take(2)
        .collect::<Vec<_>>()
        .join("[[method]]");
    let ran = run_with(&registry(), &text, false);
    assert_eq!(ran.series("corrections.mve", "K")[0].1, 83.0);
    let errors = finals(&ran, "corrections.mve", "theta_error");
    println!("arm: e_θ(K) by seed {errors:?}");
    assert!(errors.iter().all(|&e| e < 0.05), "{errors:?}");
    let names = ["w_q1_sq", "w_q1", "w_q2_sq", "w_q2", "w_u_sq"];
    check_cuts(&ran, "corrections.mve", &names, &[1.0; 5], true);
}

#[test]
fn the_arm_game_replays_table_5_2() {
    // Spec T5-8: the key strokes of Table 5.2 give its θ_2 … θ_4 to two decimals (and the
    // replica's costs and cut offsets along the way, spec §3.8.4).
    let ran = run_file(
        &registry(),
        "experiments/corrections/arm_game_table_5_2.toml",
    );
    let label = "corrections";
    let table = [
        [0.50, 0.00, 0.50, 0.00, 0.25],
        [0.50, 0.00, 0.50, -1.50, 0.25],
        [0.50, 0.00, 0.34, -2.03, 0.25],
        [0.50, 1.48, 0.36, -2.00, 0.25],
    ];
    let names = ["w_q1_sq", "w_q1", "w_q2_sq", "w_q2", "w_u_sq"];
    for (j, name) in names.iter().enumerate() {
        let theta = ran.series(label, &format!("theta/{name}"));
        for (k, row) in table.iter().enumerate() {
            let got = theta[k].1;
            assert!(
                (got - row[j]).abs() <= 0.005 + 1e-12,
                "θ_{}[{name}] = {got}, Table 5.2 {}",
                k + 1,
                row[j]
            );
        }
    }
    let cost = ran.series(label, "cost");
    let b = ran.series(label, "cut/b");
    for (got, want) in [
        (cost[0].1, 21.917),
        (cost[1].1, -28.975),
        (cost[2].1, -115.14),
    ] {
        assert!((got - want).abs() < 0.01, "J = {got}, replica {want}");
    }
    for (got, want) in [(b[0].1, 1.007), (b[1].1, 3.349)] {
        assert!((got - want).abs() < 0.001, "b = {got}, replica {want}");
    }
    assert!(
        ran.stop_reason(label).contains("accepted"),
        "{}",
        ran.stop_reason(label)
    );
    ran.assert_trajectories(label, 1);
}

#[test]
fn bad_settings_and_scripts_fail_with_the_field_or_line() {
    let arm = |settings: &str| {
        format!(
            "name = \"corrections-bad\"\n[[env]]\nname = \"arm\"\noptions = {{ cost = \"features\", features = \"poly\" }}\nparams = {{ g = 0.0 }}\nhorizon = 20\ndt = 0.2\nlearn = [\"w_q1_sq\", \"w_q1\", \"w_q2_sq\", \"w_q2\", \"w_u_sq\"]\n[[method]]\nname = \"corrections\"\nsettings = {{ {settings} }}\n"
        )
    };
    let good_box = "lower = [0.0, -3.0, 0.0, -3.0, 0.0], upper = [1.0, 3.0, 1.0, 3.0, 0.5]";
    for (settings, reason) in [
        (
            "lower = [0.0], upper = [1.0]".to_string(),
            "one bound per learned weight (5",
        ),
        (
            "lower = [0.0, 0.0, 0.0, 0.0, 0.0], upper = [1.0, 1.0, 0.0, 1.0, 1.0]".into(),
            "entry 2: the box [0, 0] is empty",
        ),
        (
            "lower = [0.0, 0.0, 0.0, 0.0, 0.0], upper = [0.2, 1.0, 1.0, 1.0, 1.0]".into(),
            "is not inside the box",
        ),
        (
            format!(
                "{good_box}, player = \"script\", keys = \"arm\", script = \"left@3\\nleft@30\""
            ),
            "script line 2: step 30 is outside the horizon (control steps 0 … 19)",
        ),
        (
            format!("{good_box}, player = \"script\", keys = \"arm\", script = \"up+down@3\""),
            "script line 1: the direction `up+down` is zero",
        ),
        (
            format!("{good_box}, player = \"script\", script = \"1,0,0@3\""),
            "has 3 numbers, the robot has 2 controls",
        ),
        (
            format!("{good_box}, player = \"script\", keys = \"arm\", script = \"jump@3\""),
            "`jump` is not a key of the Arm map (up, down, left, right)",
        ),
        (
            format!("{good_box}, earliest = 15, latest = 25"),
            "settings.earliest = 15, latest = 25",
        ),
        // A plan stopped far from optimal gives a cut that misses θ_k (Lemma 5.3.2).
        (
            format!("{good_box}, tolerance = 0.5, starts = \"cold\""),
            "the cut does not pass through θ_k",
        ),
    ] {
        let ran = run_with(&registry(), &arm(&settings), true);
        let run = ran.store.find_run(&ran.key("corrections")).unwrap();
        assert_eq!(run.status, RunStatus::Failed, "{settings}");
        let error = run.error.unwrap_or_default();
        assert!(error.contains(reason), "{settings}:\n{error}");
    }
}

#[test]
fn cutting_planes_beat_trajectory_deformation_from_the_same_corrections() {
    // Spec T5-11 (Fig. 5.9): after 40 rounds the cutting plane is far closer to θ* than the
    // deformation update with the thesis's α = 6e-4, which does not converge; its `minus`
    // sign lowers e_θ at first, the printed `plus` raises it.
    let ran = run_file(
        &registry(),
        "experiments/corrections/pendulum_comparison.toml",
    );
    let mve = finals(&ran, "corrections", "theta_error");
    let minus = finals(&ran, "deformation.minus", "theta_error");
    let plus = finals(&ran, "deformation.plus", "theta_error");
    println!("e_θ after 40 rounds: MVE {mve:?}, deformation − {minus:?}, + {plus:?}");
    for ((m, d), p) in mve.iter().zip(&minus).zip(&plus) {
        assert!(
            *m * 10.0 < *d && *d < *p,
            "MVE {m}, deformation {d} (−) {p} (+)"
        );
    }
    let first = |label| ran.series(label, "theta_error")[1].1;
    assert!(first("deformation.minus") < 4.0 && first("deformation.plus") > 4.0);
}

fn cli(args: &[&str]) -> u8 {
    oclab_cli::run(std::iter::once("oclab").chain(args.iter().copied()))
}

/// The runs of experiment `name` in `results`, in the order they were started.
fn game_runs(results: &std::path::Path, name: &str) -> Vec<oclab_core::store::RunRow> {
    let store = oclab_core::store::Store::open(&results.join("oclab.db")).unwrap();
    let filter = oclab_core::store::RunFilter {
        experiment: Some(name.into()),
        ..Default::default()
    };
    let mut runs = store.list_runs(&filter).unwrap();
    runs.sort_by(|a, b| a.started_at.total_cmp(&b.started_at));
    runs
}

#[test]
fn the_games_are_played_from_scripts_one_run_per_round() {
    // Spec T5-10 and the games of §5.6 driven by recorded key strokes: the arm (Table 5.2's
    // strokes) clears the block after two rounds of corrections, as θ_3 of the table does; the
    // quadrotor's two `up` strokes (Table 5.4, round 1, summed into one cut) take it through
    // the gate with θ_2's θ6 = −4.0 (T5-8b).
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let r = results.to_str().unwrap();
    let keys = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../experiments/corrections/table_5_2.keys"
    );
    assert_eq!(cli(&["play", "arm", "--script", keys, "--results", r]), 0);
    let runs = game_runs(&results, "corrections-game-arm");
    assert_eq!(runs.len(), 3, "rounds 1–3 are runs");
    let store = oclab_core::store::Store::open(&results.join("oclab.db")).unwrap();
    let last = |key: &str, name: &str| {
        let rows = store.metrics(key, Some(name)).unwrap();
        rows.iter().max_by_key(|r| r.step).map(|r| r.value).unwrap()
    };
    assert_eq!(last(&runs[0].key, "collision/collides"), 1.0);
    assert_eq!(last(&runs[2].key, "collision/collides"), 0.0);
    assert!((last(&runs[2].key, "theta/w_q2") + 2.03).abs() < 0.005);

    let quad = dir.path().join("quadrotor.keys");
    let play_quadrotor = || {
        cli(&[
            "play",
            "quadrotor",
            "--script",
            quad.to_str().unwrap(),
            "--results",
            r,
        ])
    };
    std::fs::write(&quad, "up@8 up@20\n").unwrap();
    assert_eq!(play_quadrotor(), 0);
    let runs = game_runs(&results, "corrections-game-quadrotor");
    assert_eq!(runs.len(), 2);
    assert_eq!(last(&runs[0].key, "collision/gates_passed"), 0.0);
    assert_eq!(last(&runs[1].key, "collision/gates_passed"), 1.0);
    let rz = last(&runs[1].key, "theta/w_rz");
    assert!((rz + 4.0).abs() < 0.05, "θ6 = {rz}");
    for (name, value) in [
        ("w_rx_sq", 0.5),
        ("w_rx", 0.0),
        ("w_rz_sq", 0.5),
        ("w_u_sq", 0.25),
    ] {
        assert!(
            (last(&runs[1].key, &format!("theta/{name}")) - value).abs() < 0.01,
            "{name}"
        );
    }

    // A malformed script is refused before any round, naming its line; the help exits 0.
    std::fs::write(&quad, "up@8\nhover@3\n").unwrap();
    assert_eq!(play_quadrotor(), 2);
    assert_eq!(game_runs(&results, "corrections-game-quadrotor").len(), 2);
    assert_eq!(cli(&["play", "--help"]), 0);
}

//! Chapter-4 benchmarks (issue 19): one outer iteration of `sparse_demos` — the warm-started
//! solve of the time-warped problem one learning step away from the last optimum, the
//! auxiliary control system for the learned values, and the fit of the waypoints with its
//! Jacobian — on the pendulum of Table 4.1 (10 steps of 4 RK4 sub-steps), the arm of
//! Table 4.7 (30 steps, the URDF arm with `features = "poly"`) and the quadrotor's two-gate
//! course of Table 4.6 (20 steps of one RK4 step, `features = "poly"`, five waypoints).
//!
//! Run: `cargo bench -p oclab-benches --bench sparse_demos`.

use criterion::{criterion_group, criterion_main, Criterion};
use oclab_core::{BuiltEnv, Registry, SettingValue, Settings};
use oclab_methods::sparse_demos::waypoints::Waypoints;
use oclab_oc::{solve, solve_for_sensitivity, DdpOptions, Discretization, Problem};
use std::f64::consts::{FRAC_PI_2, PI};
use std::hint::black_box;

/// Environment `name` with `time_warp = 1`, `substeps` and the options `extra`.
fn warped(name: &str, substeps: i64, extra: &[(&str, SettingValue)]) -> BuiltEnv {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    let env = registry.env(name).unwrap();
    let mut options = Settings::defaults(&env.options());
    options.0.insert("time_warp".into(), SettingValue::Int(1));
    options
        .0
        .insert("substeps".into(), SettingValue::Int(substeps));
    for (k, v) in extra {
        options.0.insert(k.to_string(), v.clone());
    }
    env.build(&options).unwrap()
}

/// The option `cost = "features"` with the feature set `set`.
fn features(set: &str) -> [(&'static str, SettingValue); 2] {
    [
        ("cost", SettingValue::Text("features".into())),
        ("features", SettingValue::Text(set.into())),
    ]
}

/// θ of `built` with the named values replaced, and the indices of `learn`.
fn theta(built: &BuiltEnv, set: &[(&str, f64)], learn: &[&str]) -> (Vec<f64>, Vec<usize>) {
    let index = |n: &str| built.params.iter().position(|s| s.name == n).unwrap();
    let mut p: Vec<f64> = built.params.iter().map(|s| s.default).collect();
    for (n, v) in set {
        p[index(n)] = *v;
    }
    (p, learn.iter().map(|n| index(n)).collect())
}

#[allow(clippy::too_many_arguments)]
fn iteration(
    c: &mut Criterion,
    name: &str,
    built: &BuiltEnv,
    p: Vec<f64>,
    learn: &[usize],
    x0: Vec<f64>,
    horizon: usize,
    waypoints: &Waypoints,
    observation: &str,
) {
    let observation = built.observations[observation].clone();
    let dt = 1.0 / horizon as f64;
    let opts = DdpOptions {
        tolerance: 1e-10,
        ..DdpOptions::default()
    };
    let problem = |p: &[f64]| {
        Problem::new(
            built.model.as_ref(),
            Discretization::euler(dt),
            p.to_vec(),
            x0.clone(),
            horizon,
        )
        .unwrap()
    };
    let start = solve(
        &problem(&p),
        built.cold_start(&p, horizon).as_deref(),
        &opts,
    )
    .unwrap();
    // One learning step away: every learned value 1 % larger.
    let mut next = p.clone();
    for &i in learn {
        next[i] *= 1.01;
    }
    let at = problem(&next);
    c.bench_function(name, |b| {
        b.iter(|| {
            let solved = solve_for_sensitivity(&at, Some(&start.traj.u), &opts).unwrap();
            let sens = solved.sensitivity(learn).unwrap();
            black_box(waypoints.fit(
                observation.as_ref(),
                &solved.solution.traj.x,
                &next,
                Some((&sens, learn)),
            ))
        })
    });
}

fn outer_iteration(c: &mut Criterion) {
    let pendulum = warped("pendulum", 4, &[]);
    let (p, learn) = theta(
        &pendulum,
        &[
            ("wq", 1.0),
            ("wdq", 1.0),
            ("wu", 0.01),
            ("damping", 0.1),
            ("beta1", 2.0),
        ],
        &["wq", "wdq", "beta1"],
    );
    let table_4_1 = Waypoints::new(
        &[0.1, 0.3, 0.6, 0.7, 1.0],
        &[0.371, 1.372, 2.286, 2.475, 2.785],
        1,
        &[],
        0.1,
        10,
    )
    .unwrap();
    iteration(
        c,
        "sparse_demos_iteration/pendulum_table_4_1",
        &pendulum,
        p,
        &learn,
        vec![0.0, 0.0],
        10,
        &table_4_1,
        "angle",
    );

    let arm = warped("arm", 4, &features("poly"));
    let (p, learn) = theta(
        &arm,
        &[
            ("g", 0.0),
            ("w_q1_sq", 1.0),
            ("w_q1", 1.0),
            ("w_q2_sq", 1.0),
            ("w_q2", 1.0),
            ("w_u_sq", 0.5),
            ("wf_q1_err_sq", 10.0),
            ("wf_q2_err_sq", 10.0),
            ("wf_dq1_sq", 100.0),
            ("wf_dq2_sq", 100.0),
            ("beta1", 5.0),
        ],
        &["w_q1_sq", "w_q1", "w_q2_sq", "w_q2", "beta1"],
    );
    let table_4_7 =
        Waypoints::new(&[0.3], &[-PI / 4.0, 2.0 * PI / 3.0], 2, &[], 1.0 / 30.0, 30).unwrap();
    iteration(
        c,
        "sparse_demos_iteration/arm_table_4_7",
        &arm,
        p,
        &learn,
        vec![-FRAC_PI_2, 0.0, 0.0, 0.0],
        30,
        &table_4_7,
        "joints",
    );

    // experiments/sparse_demos/quadrotor_gates.toml, case (d), at its start.
    let mut options = features("poly").to_vec();
    options.push(("square_factor", SettingValue::Float(0.5)));
    options.push(("goal", SettingValue::FloatList(vec![8.0, 8.0, 0.0])));
    let quadrotor = warped("quadrotor", 1, &options);
    let (p, learn) = theta(
        &quadrotor,
        &[
            ("Jx", 0.5),
            ("Jy", 0.5),
            ("Jz", 1.0),
            ("mass", 1.0),
            ("l", 1.0),
            ("c", 0.02),
            ("g", 10.0),
            ("w_rx_sq", 0.1),
            ("w_rx", 0.1),
            ("w_ry_sq", 0.1),
            ("w_ry", 0.1),
            ("w_rz_sq", 0.1),
            ("w_rz", -1.0),
            ("w_u_sq", 0.1),
            ("wf_r_sq", 1.0),
            ("wf_v_sq", 11.0),
            ("wf_att", 100.0),
            ("wf_w_sq", 10.0),
            ("beta1", 1.0),
        ],
        &[
            "w_rx_sq", "w_rx", "w_ry_sq", "w_ry", "w_rz_sq", "w_rz", "beta1",
        ],
    );
    let table_4_6 = Waypoints::new(
        &[1.0 / 15.0, 0.2, 0.4, 7.0 / 15.0, 10.0 / 15.0],
        &[
            -4.0, -6.0, 4.0, 1.0, -5.0, 3.0, 1.0, -1.0, 4.0, -1.0, 1.0, 4.0, 2.0, 3.0, 4.0,
        ],
        3,
        &[],
        0.05,
        20,
    )
    .unwrap();
    let mut x0 = vec![0.0; 13];
    x0[..6].copy_from_slice(&[-8.0, -8.0, 5.0, 15.5, 5.5, -10.5]);
    x0[6] = 1.0;
    iteration(
        c,
        "sparse_demos_iteration/quadrotor_gates_table_4_6",
        &quadrotor,
        p,
        &learn,
        x0,
        20,
        &table_4_6,
        "position",
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = outer_iteration
}
criterion_main!(benches);

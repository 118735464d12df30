//! Chapter-2 benchmarks (issue 18): the recovery matrix H(t, l) of the Appendix A.2 arm grown
//! for l = 1 … L by the iterative update (compressed and plain) against rebuilding it from
//! scratch for every l, and Algorithm 2 (`ioc::window_estimates`) over E10's size — 3 000
//! steps, l_max = 1 000 — on data where no window passes the rank test, so every start grows
//! its window to l_max (the worst case; optimal data stop far earlier); and one of E10's
//! fixed-end data solves.
//!
//! Run: `cargo bench -p oclab-benches --bench ioc`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::DVector;
use oclab_envs::arm::{ArmFamily, ArmFeatures};
use oclab_envs::kit::features::FeatureModel;
use oclab_envs::UrdfArm;
use oclab_methods::ioc::{window_estimates, Form, Jacobians, RankTest, WeightSolver, Windows};
use oclab_oc::{solve_fixed_end, DdpOptions, DynModel, FixedEndOptions, Problem, Trajectory};
use std::hint::black_box;

/// The chapter-2 arm with the features [τ1², τ2²] (E10's), its θ and the weights' indices.
fn arm() -> (FeatureModel<UrdfArm, ArmFeatures>, Vec<f64>, Vec<usize>) {
    let arm = UrdfArm::two_link_appendix_a2();
    let defaults = arm.defaults().to_vec();
    let kept = vec![0, 1, 2, 3, defaults.len() - 1];
    let features = ArmFeatures {
        family: ArmFamily::Torque(2),
        joints: 2,
    };
    let model = FeatureModel::new(arm, &defaults, &kept, features);
    let theta = model.defaults();
    let weights = vec![kept.len(), kept.len() + 1];
    (model, theta, weights)
}

/// A rollout of `steps` smooth controls from rest (timing only: H does not need optimality).
fn rollout(model: &dyn DynModel, theta: &[f64], steps: usize) -> Trajectory {
    let problem = Problem::new(
        model,
        oclab_oc::Discretization::euler(0.001),
        theta.to_vec(),
        vec![0.0; 4],
        steps,
    )
    .unwrap();
    let controls: Vec<DVector<f64>> = (0..steps)
        .map(|k| {
            let s = k as f64 * 0.001;
            DVector::from_column_slice(&[2.0 * (3.0 * s).sin(), 1.0 * (5.0 * s).cos()])
        })
        .collect();
    problem.rollout(&controls).unwrap()
}

fn recovery_growth(c: &mut Criterion) {
    let (model, theta, weights) = arm();
    let traj = rollout(&model, &theta, 1100);
    let disc = oclab_oc::Discretization::euler(0.001);
    let jac = Jacobians::new(&model, &disc, &theta, &weights, &traj);
    let mut group = c.benchmark_group("recovery_matrix");
    for l in [100, 300, 1000] {
        for (name, form) in [
            ("iterative_compressed", Form::Compressed),
            ("iterative_plain", Form::Plain),
        ] {
            group.bench_with_input(BenchmarkId::new(name, l), &l, |b, &l| {
                b.iter(|| {
                    black_box(
                        jac.growth(0, form)
                            .up_to(l)
                            .map(|h| h.h1[(0, 0)])
                            .sum::<f64>(),
                    )
                })
            });
        }
    }
    for l in [100, 300] {
        // Every H(0, l') for l' = 1 … l built from scratch (O(l²) updates).
        group.bench_with_input(BenchmarkId::new("rebuild_plain", l), &l, |b, &l| {
            b.iter(|| {
                black_box(
                    (1..=l)
                        .map(|k| jac.growth(0, Form::Plain).up_to(k).last().unwrap().h1[(0, 0)])
                        .sum::<f64>(),
                )
            })
        });
    }
    group.bench_function("jacobians_1100_stages", |b| {
        b.iter(|| black_box(Jacobians::new(&model, &disc, &theta, &weights, &traj).len()))
    });
    group.finish();
}

fn multiphase_worst_case(c: &mut Criterion) {
    let (model, theta, weights) = arm();
    let traj = rollout(&model, &theta, 3000);
    let disc = oclab_oc::Discretization::euler(0.001);
    let jac = Jacobians::new(&model, &disc, &theta, &weights, &traj);
    // γ beyond reach: every start grows to l_max (or the end of the data).
    let test = RankTest {
        gamma: f64::INFINITY,
        min_rows_factor: 2,
        zero_tolerance: 1e-12,
        exact_rank: None,
    };
    let windows = Windows::Shortest {
        test,
        max_length: 1000,
    };
    let mut group = c.benchmark_group("multiphase");
    group.sample_size(10);
    group.bench_function("e10_3000_steps_l_max_1000_worst_case", |b| {
        b.iter(|| {
            let found = window_estimates(
                &jac,
                windows,
                Form::Compressed,
                WeightSolver::LeastSquares,
                2,
                |_| Ok(()),
            )
            .unwrap();
            black_box(found.len())
        })
    });
    group.finish();
}

/// E10's data: the first of its three fixed-end phases (1 000 steps of 1 ms from rest to
/// [−π/6, −π/3] at rest, ω = [0.75, 0.25], g = 9.8) solved to E10's tolerance 1e-12, cold.
fn fixed_end_phase(c: &mut Criterion) {
    let (model, mut theta, weights) = arm();
    theta[weights[0] - 1] = 9.8; // g, the last physical parameter kept
    theta[weights[0]] = 0.75;
    theta[weights[1]] = 0.25;
    let problem = Problem::new(
        &model,
        oclab_oc::Discretization::euler(0.001),
        theta,
        vec![0.0; 4],
        1000,
    )
    .unwrap();
    let third = std::f64::consts::FRAC_PI_3;
    let goal = [-0.5 * third, -third, 0.0, 0.0];
    let opts = DdpOptions {
        tolerance: 1e-12,
        ..DdpOptions::default()
    };
    let mut group = c.benchmark_group("fixed_end");
    group.sample_size(10);
    group.bench_function("e10_phase_1000_steps", |b| {
        b.iter(|| {
            let sol =
                solve_fixed_end(&problem, &goal, None, &opts, &FixedEndOptions::default()).unwrap();
            black_box(sol.constraint_residual)
        })
    });
    group.finish();
}

criterion_group! {
    name = ioc;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = recovery_growth, multiphase_worst_case, fixed_end_phase
}
criterion_main!(ioc);

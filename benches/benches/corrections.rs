//! Chapter-5 benchmarks (issue 20): the centre of a cut polytope — the maximum-volume inscribed
//! ellipsoid (the dependency-free barrier method, cold and in the previous ellipsoid's frame)
//! and the Chebyshev ball (clarabel's LP) — on boxes cut through their centres as the
//! cutting-plane loop cuts them, for the pendulum's r = 4, the arm's r = 5 and the quadrotor
//! game's r = 7; and the reduced gradient (the cut's backward sweep) along a 50-step arm plan.
//!
//! Run: `cargo bench -p oclab-benches --bench corrections` (with `--features sdp`, also
//! clarabel's conic program for the MVE, the reference the barrier method is tested against).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::DVector;
use oclab_envs::arm::{ArmFamily, ArmFeatures};
use oclab_envs::kit::features::{Family, FeatureModel};
use oclab_envs::UrdfArm;
use oclab_methods::corrections::{centre, Ellipsoid, Polytope, ReducedGradient};
use oclab_oc::{Discretization, DynModel, Problem};
use std::hint::black_box;

/// The box [0, 4]^r after `cuts` cuts through the successive MVE centres (deterministic
/// directions), and the MVE before the last cut (the frame of the next solve).
fn cut_box(r: usize, cuts: usize) -> (Polytope, Ellipsoid) {
    let mut poly = Polytope::boxed(&vec![0.0; r], &vec![4.0; r]).unwrap();
    let mut e = centre::mve(&poly, None).unwrap();
    for k in 0..cuts {
        let a = DVector::from_fn(r, |i, _| ((k * 7 + i * 3) as f64 * 0.9).sin());
        let c = a.dot(&e.d);
        poly.push(a, c);
        e = centre::mve(&poly, Some(&e)).unwrap();
    }
    let a = DVector::from_fn(r, |i, _| ((cuts * 5 + i) as f64 * 1.3).cos());
    let c = a.dot(&e.d);
    poly.push(a, c);
    (poly, e)
}

fn centres(c: &mut Criterion) {
    let mut group = c.benchmark_group("centre");
    for (r, cuts) in [(4, 10), (4, 50), (5, 80), (7, 20)] {
        let (poly, frame) = cut_box(r, cuts);
        let id = format!("r{r}_cuts{}", cuts + 1);
        group.bench_with_input(BenchmarkId::new("mve_framed", &id), &poly, |b, p| {
            b.iter(|| centre::mve(black_box(p), Some(&frame)).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("mve_cold", &id), &poly, |b, p| {
            b.iter(|| centre::mve(black_box(p), None).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("chebyshev", &id), &poly, |b, p| {
            b.iter(|| centre::chebyshev(black_box(p), Some(&frame)).unwrap())
        });
        // clarabel on the raw problem fails on the small polytopes of late cuts (as the
        // thesis's conic solver did, spec §3.8.1): those are reported, not timed.
        #[cfg(feature = "sdp")]
        match centre::mve_conic(&poly) {
            Ok(_) => {
                group.bench_with_input(BenchmarkId::new("mve_clarabel", &id), &poly, |b, p| {
                    b.iter(|| centre::mve_conic(black_box(p)).unwrap())
                });
            }
            Err(e) => eprintln!("centre/mve_clarabel/{id}: {e}"),
        }
    }
    group.finish();
}

fn reduced_gradient(c: &mut Criterion) {
    let arm = UrdfArm::two_link_default();
    let defaults = arm.defaults().to_vec();
    let kept: Vec<usize> = (0..4).chain([defaults.len() - 1]).collect();
    let features = ArmFeatures {
        family: ArmFamily::Common(Family::Poly),
        joints: 2,
    };
    let model = FeatureModel::new(arm, &defaults, &kept, features);
    let mut theta = model.defaults();
    theta[4] = 0.0; // g = 0: the horizontal arm of chapter 5
    let learn: Vec<usize> = (kept.len()..kept.len() + 5).collect();
    let disc = Discretization::euler(0.2);
    let problem = Problem::new(&model, disc, theta.clone(), vec![0.0; 4], 50).unwrap();
    let controls: Vec<DVector<f64>> = (0..50)
        .map(|t| DVector::from_vec(vec![(t as f64 * 0.2).sin(), (t as f64 * 0.3).cos()]))
        .collect();
    let traj = problem.rollout(&controls).unwrap();
    let dynamic: &dyn DynModel = &model;
    c.bench_function("reduced_gradient/arm_T50", |b| {
        b.iter(|| ReducedGradient::along(dynamic, &disc, black_box(&theta), &learn, &traj))
    });
}

criterion_group!(benches, centres, reduced_gradient);
criterion_main!(benches);

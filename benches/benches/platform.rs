//! Platform benchmarks (issue 21): the runner's overhead per run (a method that does nothing,
//! so what is measured is the run's record, folder, MCAP file and store rows), a sweep of cheap
//! runs with `--jobs 1` against `--jobs 2`, and MCAP trajectory writes (MB/s).
//!
//! Run: `cargo bench -p oclab-benches --bench platform`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use oclab_core::manifest::{self, Manifest};
use oclab_core::runner::{run_manifest, RunOptions};
use oclab_core::trajlog::{Channel, TrajMeta, TrajectoryRecord, TrajectoryWriter};
use oclab_core::{Method, MethodError, Registry, RunContext, SettingSpec, Settings, Task};
use std::hint::black_box;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// A method that returns at once: a run of it costs only the runner.
struct Empty;

impl Method for Empty {
    fn name(&self) -> &'static str {
        "bench.empty"
    }
    fn summary(&self) -> &'static str {
        "does nothing"
    }
    fn settings(&self) -> Vec<SettingSpec> {
        Vec::new()
    }
    fn run(&self, _: &Task, _: &Settings, _: &mut RunContext) -> Result<(), MethodError> {
        Ok(())
    }
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    registry.add_method(Empty);
    registry
}

/// Runs per measured manifest.
const RUNS: usize = 100;

fn manifest(dir: &Path, name: &str, method: &str) -> Manifest {
    let text = format!(
        r#"name = "{name}"

[[env]]
name = "pendulum"
x0 = [1.0, 0.0]
horizon = 20

[[method]]
name = "{method}"

[[sweep]]
kind = "random"
count = {RUNS}
seed = 1
settings = [{{ target = "pendulum", setting = "params.wq", log_uniform = [1.0, 100.0] }}]
"#
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    manifest::load(&path, &registry()).unwrap()
}

/// Every run of `m` into a fresh results folder with `jobs` workers.
fn run_all(m: &Manifest, jobs: usize) {
    let dir = tempfile::tempdir().unwrap();
    let opts = RunOptions {
        results: dir.path().join("results"),
        jobs,
        force: false,
        progress: false,
        shard: None,
        take_over: false,
        plan: None,
    };
    let report = run_manifest(m, &opts, &AtomicBool::new(false)).unwrap();
    assert_eq!(report.finished, RUNS);
    black_box(report);
}

fn runner(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let empty = manifest(dir.path(), "empty", "bench.empty");
    let ddp = manifest(dir.path(), "ddp", "oc.ddp");
    let mut group = c.benchmark_group("runner");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    // Per run: divide by RUNS (criterion reports the whole manifest; Throughput gives runs/s).
    group.throughput(Throughput::Elements(RUNS as u64));
    group.bench_function("empty_method_100_runs_jobs1", |b| {
        b.iter(|| run_all(&empty, 1))
    });
    group.bench_function("pendulum_ddp_100_runs_jobs1", |b| {
        b.iter(|| run_all(&ddp, 1))
    });
    group.bench_function("pendulum_ddp_100_runs_jobs2", |b| {
        b.iter(|| run_all(&ddp, 2))
    });
    group.finish();
}

fn mcap(c: &mut Criterion) {
    // A quadrotor-sized trajectory (13 states, 4 controls, T = 50) with costates, as the
    // learning loops log their iterates.
    let (n, m, horizon) = (13, 4, 50);
    let meta = TrajMeta {
        run_key: "bench".into(),
        env: "quadrotor".into(),
        method: "pdp.ioc".into(),
        dt: 0.1,
        states: (0..n).map(|i| format!("x{i}")).collect(),
        controls: (0..m).map(|i| format!("u{i}")).collect(),
    };
    let row = |len: usize, t: usize| -> Vec<f64> {
        (0..len)
            .map(|i| (t as f64 * 0.37 + i as f64).sin())
            .collect()
    };
    let record = |index: u64| TrajectoryRecord {
        index,
        t: (0..=horizon).map(|t| t as f64 * 0.1).collect(),
        x: (0..=horizon).map(|t| row(n, t)).collect(),
        u: (0..horizon).map(|t| row(m, t)).collect(),
        costate: Some((0..horizon).map(|t| row(n, t + 7)).collect()),
        cost: Some(1.25),
        loss: Some(0.5),
    };
    let records: Vec<TrajectoryRecord> = (0..200).map(record).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    let write = || {
        let mut writer = TrajectoryWriter::create(&path, &meta).unwrap();
        for r in &records {
            writer.write(Channel::Iterate, r).unwrap();
        }
        writer.finish().unwrap();
    };
    write();
    let bytes = std::fs::metadata(&path).unwrap().len();
    eprintln!("mcap/200_quadrotor_iterates: {bytes} bytes per file");
    let mut group = c.benchmark_group("mcap");
    group.throughput(Throughput::Bytes(bytes));
    group.bench_function("write_200_quadrotor_iterates", |b| b.iter(write));
    group.finish();
}

criterion_group!(benches, runner, mcap);
criterion_main!(benches);

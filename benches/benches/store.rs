//! Store benchmarks (issue 21): how fast metric rows are written (the runs' batched logging:
//! 20 metrics per iteration, flushed 500 rows at a time), how fast the leaderboard's query (each
//! run's final metrics) and one metric's series read back, and how many bytes a metric row takes
//! on disk (printed, as `bytes/metric row`).
//!
//! Run: `cargo bench -p oclab-benches --bench store`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use oclab_core::store::{MetricRow, NewRun, Store};
use std::hint::black_box;
use std::path::Path;

/// Metrics a learning iteration logs (loss, θ entries, timings …).
const METRICS: usize = 20;
/// Rows per flush, as the run context batches them.
const BATCH: usize = 500;

fn new_store(dir: &Path, runs: usize) -> (Store, Vec<String>) {
    let store = Store::open(&dir.join("oclab.db")).unwrap();
    store.upsert_experiment("bench", "", "", "").unwrap();
    let keys: Vec<String> = (0..runs).map(|i| format!("{i:064x}")).collect();
    for (i, key) in keys.iter().enumerate() {
        store
            .begin_run(&NewRun {
                key: key.clone(),
                experiment: "bench".into(),
                env: "pendulum".into(),
                method: "pdp.ioc".into(),
                seed: i as u64,
                settings_json: "{}".into(),
                code_version: "bench".into(),
                host: "bench".into(),
                pid: std::process::id(),
            })
            .unwrap();
    }
    (store, keys)
}

/// `iterations` iterations of [`METRICS`] metrics each, in logging order.
fn rows(iterations: usize) -> Vec<MetricRow> {
    let names: Vec<String> = (0..METRICS)
        .map(|j| match j {
            0 => "loss".to_string(),
            1 => "theta_error".to_string(),
            2 => "time/iteration_ms".to_string(),
            _ => format!("theta/w_{j}"),
        })
        .collect();
    (0..iterations)
        .flat_map(|k| {
            names.iter().enumerate().map(move |(j, name)| MetricRow {
                name: name.clone(),
                step: k as u64,
                value: 1.0 / (1.0 + k as f64 + j as f64 * 0.37),
                wall_s: 1e-3 * k as f64 + 1e-5 * j as f64,
            })
        })
        .collect()
}

fn log(store: &Store, key: &str, rows: &[MetricRow]) {
    for batch in rows.chunks(BATCH) {
        store.log_metrics(key, batch).unwrap();
    }
}

fn writes(c: &mut Criterion) {
    let iterations = 1_000;
    let data = rows(iterations);
    let mut group = c.benchmark_group("store");
    group.throughput(Throughput::Elements(data.len() as u64));
    group.sample_size(10);
    group.bench_function("log_metrics_20k_rows", |b| {
        let dir = tempfile::tempdir().unwrap();
        let (store, keys) = new_store(dir.path(), 1);
        b.iter(|| {
            // A fresh run each time: begin_run replaces the old one and its rows.
            store
                .begin_run(&NewRun {
                    key: keys[0].clone(),
                    experiment: "bench".into(),
                    env: "pendulum".into(),
                    method: "pdp.ioc".into(),
                    seed: 0,
                    settings_json: "{}".into(),
                    code_version: "bench".into(),
                    host: "bench".into(),
                    pid: std::process::id(),
                })
                .unwrap();
            log(&store, &keys[0], black_box(&data));
        })
    });
    group.finish();
}

fn reads(c: &mut Criterion) {
    let (runs, iterations) = (20, 2_000);
    let dir = tempfile::tempdir().unwrap();
    let (store, keys) = new_store(dir.path(), runs);
    let data = rows(iterations);
    for key in &keys {
        log(&store, key, &data);
    }
    let path = dir.path().join("oclab.db");
    // Bytes per row of the whole file, runs and indexes included (closing the last connection
    // checkpoints the write-ahead log into it).
    drop(store);
    let bytes = std::fs::metadata(&path).unwrap().len();
    let n = (runs * iterations * METRICS) as f64;
    println!(
        "store: {} metric rows in {bytes} bytes: {:.1} bytes/metric row",
        n as u64,
        bytes as f64 / n
    );
    let store = Store::open(&path).unwrap();
    let mut group = c.benchmark_group("store");
    group.sample_size(10);
    group.bench_function("final_metrics_20_runs", |b| {
        b.iter(|| {
            for key in &keys {
                black_box(store.final_metrics(key).unwrap());
            }
        })
    });
    group.bench_function("one_series_2k_steps", |b| {
        b.iter(|| black_box(store.metrics(&keys[7], Some("loss")).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, writes, reads);
criterion_main!(benches);

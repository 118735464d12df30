//! The benchmarks are in benches/ (`cargo bench -p oclab-benches`).

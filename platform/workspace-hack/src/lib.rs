//! No code. This crate's dependencies turn on, in every oclab build, the features that the rerun
//! recordings (`oclab --features rerun`) turn on in shared dependencies, so that enabling them
//! compiles the rerun crates only, not nalgebra, rapier, faer and oclab a second time. See its
//! `Cargo.toml`.

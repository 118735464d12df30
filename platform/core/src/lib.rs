//! oclab's platform core: everything between a manifest and the files a run leaves behind.
//!
//! * [`plugin`] — the `Environment` and `Method` traits, and the `Task` a method is given;
//! * [`registry`] — name → plugin;
//! * [`manifest`] — TOML experiment manifests, validated with located errors;
//! * [`runner`] — expansion into runs, the thread pool, resume, failure isolation;
//!   [`identity`] — run keys and ids;
//! * [`store`] — the SQLite run store; [`trajlog`] — MCAP trajectory logs;
//! * [`context`] — what a running method logs through; [`data`] — demonstrations;
//! * [`learning`] — the one learning loop every learner runs on, and the gradient optimizers;
//! * [`leaderboard`] — methods ranked over seeds; [`dashboard`] — the static HTML/SVG site.

pub mod budget;
pub mod context;
pub mod dashboard;
pub mod data;
pub mod identity;
pub mod leaderboard;
pub mod learning;
pub mod manifest;
pub mod plugin;
pub mod registry;
pub mod runner;
pub mod scene;
pub mod settings;
pub mod shard;
pub mod slurm;
pub mod store;
pub mod suggest;
pub mod trajlog;

pub use context::{MethodError, RunContext};
pub use plugin::{BuiltEnv, Demo, DemoPhase, Environment, Method, ParamSpec, Task};
pub use registry::Registry;
pub use settings::{SettingKind, SettingSpec, SettingValue, Settings};

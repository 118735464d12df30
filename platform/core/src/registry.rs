//! Name → plugin, for every environment and method the binary was built with.

use crate::plugin::{Environment, Method};
use crate::suggest::did_you_mean;
use std::collections::BTreeMap;
use std::sync::Arc;

/// The plugins known to this build. Plugin crates add theirs with one `register` call each.
#[derive(Default, Clone)]
pub struct Registry {
    envs: BTreeMap<&'static str, Arc<dyn Environment>>,
    methods: BTreeMap<&'static str, Arc<dyn Method>>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }
    /// Adds an environment. Two plugins with one name are a build error, so this panics.
    pub fn add_env(&mut self, env: impl Environment + 'static) {
        let name = env.name();
        assert!(
            self.envs.insert(name, Arc::new(env)).is_none(),
            "environment `{name}` registered twice"
        );
    }
    /// Adds a method (panics on a duplicate name, like [`Registry::add_env`]).
    pub fn add_method(&mut self, method: impl Method + 'static) {
        let name = method.name();
        assert!(
            self.methods.insert(name, Arc::new(method)).is_none(),
            "method `{name}` registered twice"
        );
    }
    /// The environment called `name`.
    pub fn env(&self, name: &str) -> Option<&Arc<dyn Environment>> {
        self.envs.get(name)
    }
    /// The method called `name`.
    pub fn method(&self, name: &str) -> Option<&Arc<dyn Method>> {
        self.methods.get(name)
    }
    /// All environments, by name.
    pub fn envs(&self) -> impl Iterator<Item = &Arc<dyn Environment>> {
        self.envs.values()
    }
    /// All methods, by name.
    pub fn methods(&self) -> impl Iterator<Item = &Arc<dyn Method>> {
        self.methods.values()
    }
    /// "unknown environment `x`; did you mean `y`?" with the list of known ones.
    pub fn unknown_env(&self, name: &str) -> String {
        unknown("environment", name, self.envs.keys().copied())
    }
    /// "unknown method `x`; did you mean `y`?" with the list of known ones.
    pub fn unknown_method(&self, name: &str) -> String {
        unknown("method", name, self.methods.keys().copied())
    }
}

fn unknown<'a>(kind: &str, name: &str, known: impl Iterator<Item = &'a str> + Clone) -> String {
    let hint = did_you_mean(name, known.clone());
    let list: Vec<_> = known.collect();
    format!(
        "unknown {kind} `{name}`{hint} (known: {}; see `oclab plugins`)",
        list.join(", ")
    )
}

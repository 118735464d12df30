//! Fuzz target: the manifest parser and validator (`oclab_fuzz::manifest`), with every plugin
//! (feature `plugins`) or with the example plugin's point mass and methods (CI's build).
#[cfg(feature = "plugins")]
#[path = "../src/plugins.rs"]
#[allow(dead_code)] // each target uses one of its checks
mod plugins;

fn registry() -> oclab_core::Registry {
    #[cfg(feature = "plugins")]
    return plugins::registry();
    #[cfg(not(feature = "plugins"))]
    {
        let mut registry = oclab_core::Registry::new();
        oclab_example_plugin::register(&mut registry);
        registry
    }
}

fn main() {
    // A panic ends the process (a crash for AFL++), so no state outlives one.
    let registry = std::panic::AssertUnwindSafe(registry());
    afl::fuzz!(|data: &[u8]| {
        oclab_fuzz::manifest(data, &registry);
    });
}

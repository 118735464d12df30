//! The checks that need the environment and method plugins (the fuzz crate's feature
//! `plugins`; included with `#[path]` by the targets and by the corpus test): every plugin the
//! CLI registers, for the manifest check, and the arm's URDF loader.

use oclab_core::Registry;

/// Every environment and method plugin, as the CLI registers them.
pub fn registry() -> Registry {
    let mut registry = Registry::new();
    oclab_envs::register(&mut registry);
    oclab_methods::register(&mut registry);
    oclab_example_plugin::register(&mut registry);
    registry
}

/// The arm's URDF loader: any text is an arm or an error naming the file. Returns whether it
/// was accepted.
pub fn urdf(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let arm = oclab_envs::UrdfArm::from_str(text, "fuzz.urdf");
    if let Err(e) = &arm {
        let message = e.to_string();
        assert!(
            message.contains("fuzz.urdf"),
            "an error without its file: {message}"
        );
    }
    arm.is_ok()
}

//! Run identity: a run's key is the SHA-256 of its fully resolved settings and the code
//! version, so the same manifest with the same code resumes instead of recomputing; its id is
//! the key's prefix (its folder name and what users type).

use sha2::{Digest, Sha256};

/// The code version that run keys hash: crate version and git commit.
pub const CODE_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "+", env!("OCLAB_GIT_COMMIT"));

/// The key of a run whose resolved settings serialize (compactly) to `settings_json`, under
/// `code_version`.
pub fn run_key(settings_json: &str, code_version: &str) -> String {
    let digest = Sha256::digest(format!("{code_version}\n{settings_json}").as_bytes());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// The short id of a run key: its folder name and what users type.
pub fn run_id(key: &str) -> &str {
    &key[..12.min(key.len())]
}

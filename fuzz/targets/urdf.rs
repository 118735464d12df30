//! Fuzz target: the arm's URDF loader (`plugins::urdf`; feature `plugins`).
#[path = "../src/plugins.rs"]
#[allow(dead_code)] // each target uses one of its checks
mod plugins;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        plugins::urdf(data);
    });
}

//! Fuzz target: the trajectory-log reader (`oclab_fuzz::mcap`).
fn main() {
    // The reader takes a path, as `replay` does: each input goes through one scratch file.
    let dir = std::env::temp_dir().join(format!("oclab-fuzz-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    let scratch = dir.join("fuzz.mcap");
    afl::fuzz!(|data: &[u8]| {
        oclab_fuzz::mcap(data, &scratch);
    });
}

//! Fuzz target: the dashboard's metric plots (`oclab_fuzz::plot`).
fn main() {
    afl::fuzz!(|data: &[u8]| {
        oclab_fuzz::plot(data);
    });
}

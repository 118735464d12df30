//! Memory budgets checked before a run starts: a horizon whose solver data cannot fit in the
//! machine's available memory is refused when the manifest is read, instead of aborting on an
//! allocation mid-run.

/// Bytes the engine keeps per stage of an `n`-state, `m`-control problem: states, controls,
/// costates and gains of the current and the candidate trajectory, and the stage expansion
/// with its dynamics Hessians (`n (n + m)²` for exact DDP), in f64.
pub fn stage_bytes(n: usize, m: usize) -> u64 {
    let (n, m) = (n as u64, m as u64);
    let k = n + m;
    8 * (4 * k + 3 * k * k + m * n + n * k * k)
}

/// The memory this process could still get, from `/proc/meminfo` (`None` where unknown).
pub fn available_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// `Err(reason)` when `horizon` stages of an `n`-state, `m`-control problem need more than
/// `available` bytes.
pub fn check_horizon(n: usize, m: usize, horizon: usize, available: u64) -> Result<(), String> {
    let need = stage_bytes(n, m).saturating_mul(horizon as u64);
    if need <= available {
        return Ok(());
    }
    let gb = |b: u64| b as f64 / 1e9;
    Err(format!(
        "{horizon} steps need about {:.1} GB for the solver's per-stage data (n = {n}, m = {m}), more than the {:.1} GB this machine has available: use a shorter horizon (or a larger dt)",
        gb(need),
        gb(available)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_billion_steps_do_not_fit_and_a_thousand_do() {
        let gb16 = 16_000_000_000;
        let err = check_horizon(2, 1, 1_000_000_000, gb16).unwrap_err();
        assert!(
            err.contains("1000000000 steps") && err.contains("shorter horizon"),
            "{err}"
        );
        assert!(check_horizon(13, 4, 1000, gb16).is_ok());
        assert!(
            check_horizon(usize::MAX / 2, 1, usize::MAX, gb16).is_err(),
            "no overflow"
        );
        assert!(
            available_bytes().is_some_and(|b| b > 0),
            "Linux has /proc/meminfo"
        );
    }
}

//! "Did you mean …?" for names people type.

/// `"; did you mean `x`?"` for the closest candidate within a small edit distance, else `""`.
pub fn did_you_mean<'a>(typed: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    closest(typed, candidates)
        .map(|c| format!("; did you mean `{c}`?"))
        .unwrap_or_default()
}

/// The candidate closest to `typed` (Damerau–Levenshtein), if close enough to be a typo.
pub fn closest<'a>(typed: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (typed.chars().count() / 3).max(2);
    candidates
        .into_iter()
        .map(|c| (strsim::damerau_levenshtein(typed, c), c))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggests_close_names_only() {
        assert_eq!(
            closest("pdp.iocc", ["pdp.ioc", "pdp.sysid"]),
            Some("pdp.ioc")
        );
        assert_eq!(closest("horizn", ["horizon", "dt"]), Some("horizon"));
        assert_eq!(closest("quadrotor", ["pendulum", "arm"]), None);
        assert_eq!(did_you_mean("xyz", ["pendulum"]), "");
    }
}

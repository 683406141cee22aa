//! `--only` patterns: which runs of a sweep a command names.

/// Whether a run name matches a `--only` pattern: the exact name, `*` wildcards (any run of
/// characters, possibly empty) and `{a,b,…}` alternatives, as a shell's brace expansion
/// (`'{td3bc,bc}-hopper-*'`; not nested).
pub fn name_matches(pattern: &str, name: &str) -> bool {
    if let Some(open) = pattern.find('{') {
        if let Some(close) = pattern[open..].find('}').map(|i| open + i) {
            let (head, tail) = (&pattern[..open], &pattern[close + 1..]);
            return pattern[open + 1..close].split(',').any(|alt| name_matches(&format!("{head}{alt}{tail}"), name));
        }
    }
    let parts: Vec<&str> = pattern.split('*').collect();
    if parts.len() == 1 {
        return pattern == name;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !name.starts_with(first) || name.len() < first.len() + last.len() || !name.ends_with(last) {
        return false;
    }
    let mut rest = &name[first.len()..name.len() - last.len()];
    for mid in &parts[1..parts.len() - 1] {
        match rest.find(mid) {
            Some(i) => rest = &rest[i + mid.len()..],
            None => return false,
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::name_matches;

    #[test]
    fn only_patterns_match_names_or_wildcards() {
        let n = "n-darl-hopper-medium-replay-gen-v2-s0";
        assert!(name_matches(n, n));
        assert!(!name_matches("darl-hopper-medium-replay-gen-v2-s0", n), "exact names are exact");
        assert!(name_matches("n-darl-*-s0", n));
        assert!(name_matches("*-s0", n) && name_matches("*", n) && name_matches("*hopper*replay*", n));
        assert!(!name_matches("darl-*", n) && !name_matches("*-s1", n) && !name_matches("*replay*hopper*", n));
        assert!(!name_matches("n-darl-hopper*hopper-medium-replay-gen-v2-s0", n), "pieces may not overlap");
        assert!(name_matches("{td3bc,n-darl}-*-s0", n) && name_matches("n-{td3bc,darl}-*-s{1,0}", n));
        assert!(!name_matches("{td3bc,darl}-*-s0", n) && !name_matches("{n-darl}-*-s{1,2}", n));
        assert!(name_matches("{,n-}darl-hopper-medium-replay-gen-v2-s0", n), "an empty alternative");
    }
}

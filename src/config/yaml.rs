//! YAML helpers of the config: the keys two configs differ in, setting a dotted key, and the
//! "did you mean" suggestion of an unknown-key error.
use std::collections::BTreeMap;

use super::NEUTRAL_KEYS;

/// The top-level keys (`section.field`) whose values differ between two configs' YAML.
pub fn differing_keys(a: &str, b: &str) -> Vec<String> {
    let flat = |y: &str| -> BTreeMap<String, String> {
        let v: serde_yaml::Value = serde_yaml::from_str(y).unwrap_or(serde_yaml::Value::Null);
        let mut out = BTreeMap::new();
        if let serde_yaml::Value::Mapping(m) = v {
            for (k, v) in m {
                let k = serde_yaml::to_string(&k).unwrap_or_default().trim().to_string();
                match v {
                    serde_yaml::Value::Mapping(inner) => {
                        for (k2, v2) in inner {
                            let k2 = serde_yaml::to_string(&k2).unwrap_or_default().trim().to_string();
                            out.insert(format!("{k}.{k2}"), serde_yaml::to_string(&v2).unwrap_or_default());
                        }
                    }
                    v => {
                        out.insert(k, serde_yaml::to_string(&v).unwrap_or_default());
                    }
                }
            }
        }
        out
    };
    let (fa, fb) = (flat(a), flat(b));
    let keys: std::collections::BTreeSet<&String> = fa.keys().chain(fb.keys()).collect();
    keys.into_iter().filter(|k| fa.get(*k) != fb.get(*k) && !NEUTRAL_KEYS.contains(&k.as_str())).cloned().collect()
}

/// Sets `a.b.c` in a YAML mapping (creating the inner mappings).
pub fn set_yaml_key(v: &mut serde_yaml::Value, key: &str, val: serde_yaml::Value) {
    let mut cur = v;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, p) in parts.iter().enumerate() {
        if !cur.is_mapping() {
            *cur = serde_yaml::Value::Mapping(Default::default());
        }
        let Some(m) = cur.as_mapping_mut() else { return };
        let k = serde_yaml::Value::String(p.to_string());
        if i + 1 == parts.len() {
            m.insert(k, val);
            return;
        }
        cur = m.entry(k).or_insert(serde_yaml::Value::Mapping(Default::default()));
    }
}

/// Edit distance (insertions, deletions, substitutions).
fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1];
        for (j, cb) in b.iter().enumerate() {
            cur.push((prev[j] + usize::from(ca != *cb)).min(prev[j + 1] + 1).min(cur[j] + 1));
        }
        prev = cur;
    }
    prev[b.len()]
}

/// serde's "unknown field `x`, expected one of `a`, `b`" gains "; did you mean `a`?" (the
/// nearest valid key by edit distance).
pub(super) fn with_suggestion(msg: &str) -> String {
    let Some(rest) = msg.split("unknown field `").nth(1) else { return msg.to_string() };
    let Some(key) = rest.split('`').next() else { return msg.to_string() };
    let valid: Vec<&str> =
        rest.split("expected one of ").nth(1).map_or_else(Vec::new, |l| l.split('`').skip(1).step_by(2).collect());
    let valid = if valid.is_empty() {
        rest.split("expected `").nth(1).and_then(|l| l.split('`').next()).into_iter().collect()
    } else {
        valid
    };
    match valid.iter().min_by_key(|v| levenshtein(key, v)) {
        Some(best) => format!("{msg}; did you mean `{best}`?"),
        None => msg.to_string(),
    }
}

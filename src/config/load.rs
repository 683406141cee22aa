//! The one door: [`Config::load`] reads a config's source, merges its overrides in order, parses
//! and validates, once. Every route uses it: `darl train` from a file, a preset or `--resume`,
//! its flags (each stands for a key: `--steps N` is `train.steps = N`), `calibrate --set`, a
//! sweep's expanded grid and `--member`.
use std::path::PathBuf;

use super::{set_yaml_key, with_suggestion, Config, ConfigError};

/// Where a config comes from.
#[derive(Debug, Clone)]
pub enum Source {
    /// A YAML file (a run's `config.yaml` for `--resume`, a `--member`'s config).
    File(PathBuf),
    /// An algorithm's shipped defaults for a task (`darl train --algo A --task T`).
    Preset { algo: String, task: String },
    /// YAML already in hand (a checkpoint's resolved config, a sweep's base), named `origin`
    /// in errors.
    Yaml { text: String, origin: PathBuf },
}

/// One override: `key = value`, and how it was given (`--set k=v`, `--eval-every 5`, a sweep
/// axis), which its errors name instead of a line of the merged YAML.
#[derive(Debug, Clone, PartialEq)]
pub struct Set {
    /// A dotted key (`train.steps`) or a top-level one (`seed`).
    pub key: String,
    pub value: serde_yaml::Value,
    pub given_as: String,
}

impl Set {
    /// A `--set KEY=VALUE` argument (VALUE read as YAML).
    pub fn parse(kv: &str) -> Result<Set, ConfigError> {
        let err = |message: String| ConfigError::Set { given_as: format!("--set {kv}"), message };
        let (k, v) = kv
            .split_once('=')
            .filter(|(k, _)| !k.trim().is_empty())
            .ok_or_else(|| err("expected KEY=VALUE, e.g. truncation.eta=100".into()))?;
        let value = serde_yaml::from_str(v).map_err(|e| err(format!("the value is not YAML: {e}")))?;
        Ok(Set { key: k.trim().to_string(), value, given_as: format!("--set {kv}") })
    }

    /// Every `--set` argument, in order.
    pub fn parse_all(kvs: &[String]) -> Result<Vec<Set>, ConfigError> {
        kvs.iter().map(|kv| Set::parse(kv)).collect()
    }

    /// A flag, axis or fixed key that stands for `key`.
    pub fn new(key: &str, value: impl Into<serde_yaml::Value>, given_as: impl Into<String>) -> Set {
        Set { key: key.to_string(), value: value.into(), given_as: given_as.into() }
    }
}

impl Config {
    /// Reads `source`, merges `sets` in order (a later one wins), parses and validates, once.
    /// An error that a set caused names how it was given (`--set k=v: must be ≥ 1, …`).
    pub fn load(source: &Source, sets: &[Set]) -> Result<Config, ConfigError> {
        let (text, origin) = match source {
            Source::File(p) => (
                std::fs::read_to_string(p).map_err(|e| ConfigError::Io { path: p.clone(), message: e.to_string() })?,
                p.clone(),
            ),
            Source::Preset { algo, task } => {
                (Config::defaults_yaml(algo, task)?, PathBuf::from(format!("--algo {algo} --task {task}")))
            }
            Source::Yaml { text, origin } => (text.clone(), origin.clone()),
        };
        if sets.is_empty() {
            return Config::from_yaml(&text, &origin);
        }
        let mut v: serde_yaml::Value = serde_yaml::from_str(&text)
            .map_err(|e| ConfigError::Parse { path: origin.clone(), message: with_suggestion(&e.to_string()) })?;
        for s in sets {
            set_yaml_key(&mut v, &s.key, s.value.clone());
        }
        let merged = serde_yaml::to_string(&v)
            .map_err(|e| ConfigError::Parse { path: origin.clone(), message: e.to_string() })?;
        Config::from_yaml(&merged, &origin).map_err(|e| blame_set(e, sets))
    }
}

/// A parse or range error on a key that a set wrote names that set (the last one of the key),
/// not a line of the merged YAML, which the user never wrote.
fn blame_set(e: ConfigError, sets: &[Set]) -> ConfigError {
    let (key, message) = match &e {
        ConfigError::Parse { message, .. } => {
            (message.split(':').next().unwrap_or_default().trim().to_string(), message)
        }
        ConfigError::Invalid { key, message, .. } => (key.clone(), message),
        _ => return e,
    };
    let Some(s) = sets.iter().rev().find(|s| !key.is_empty() && s.key == key) else { return e };
    // serde_yaml's position points into the merged text: drop it.
    let message = message.split(" at line ").next().unwrap_or(message);
    let message = message.strip_prefix(&format!("{key}: ")).unwrap_or(message).to_string();
    ConfigError::Set { given_as: s.given_as.clone(), message }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn preset() -> Source {
        Source::Preset { algo: "darl".into(), task: "hopper-random-gen-v2".into() }
    }

    /// Sets merge in order (the last wins), typed values go in as given, and a bad one is
    /// blamed on the argument that wrote it, quoting the knob's doc, with no YAML line.
    #[test]
    fn the_one_door_merges_in_order_and_blames_the_set() {
        let sets = vec![
            Set::parse("train.steps=10").unwrap(),
            Set::new("train.steps", 20u64, "--steps 20"),
            Set::new("dataset", "123", "--dataset 123"),
        ];
        let c = Config::load(&preset(), &sets).unwrap();
        assert_eq!((c.train.steps, c.dataset.as_deref()), (20, Some("123")));
        let e = Config::load(&preset(), &[Set::new("train.eval_every", 0u64, "--eval-every 0")]).unwrap_err();
        let e = e.to_string();
        assert!(e.starts_with("--eval-every 0: must be ≥ 1, got 0 (Evaluate the policy every N"), "{e}");
        let e = Config::load(&preset(), &[Set::parse("uncertainty.k=lots").unwrap()]).unwrap_err().to_string();
        assert!(e.starts_with("--set uncertainty.k=lots: ") && !e.contains(" at line "), "{e}");
        assert!(Set::parse("=3").is_err() && Set::parse("k").is_err());
        // No sets: the source as it is (a preset, or a file that does not exist).
        assert_eq!(Config::load(&preset(), &[]).unwrap().train.steps, 1_000_000);
        let missing = Config::load(&Source::File("/nonexistent/c.yaml".into()), &[]).unwrap_err().to_string();
        assert!(missing.contains("/nonexistent/c.yaml: cannot read"), "{missing}");
    }
}

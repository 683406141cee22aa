//! The shipped defaults of each `--algo` name (what `darl train --algo A --task T` and a
//! sweep group start from) and the presets among them (overrides: `Config::load`).
use std::path::PathBuf;

use super::{Config, ConfigError, AUTHORS_ETA};

impl Config {
    /// The algorithm behind a `--algo` name: the base of a preset (`darl-authors` → `darl`),
    /// else the name itself.
    pub fn preset_base(name: &str) -> &str {
        match name {
            "darl-authors" | "darl-authors-s" => "darl",
            other => other,
        }
    }

    /// The YAML of an algorithm's shipped defaults for `task` (what `darl train --algo A --task T`
    /// starts from): the paper's settings, with TD3+BC's twin critics and TQC's fixed truncation.
    ///
    /// Two presets run darl as its authors' released code does (issue 37; docs/DEVIATIONS.md):
    /// `darl-authors` at their sizes (10 critics × 3 × 512, 25 quantiles: 250 atoms, 50–150
    /// dropped) and `darl-authors-s` at darl's (5 × 3 × 256, 125 atoms, 25–75 dropped: the same
    /// 20–60 % shares), both with the linear-distance rule at [`AUTHORS_ETA`], k = 1, the loss
    /// averaged over all pooled atoms, U and the target at π_target(s') with no smoothing noise.
    /// Their runs are labelled by the preset's name.
    pub fn defaults_yaml(algo: &str, task: &str) -> Result<String, ConfigError> {
        let authors = |label: &str, critics: i64, hidden: i64, c_min: i64, c_max: i64| {
            format!(
                "label: {label}\nactor: {{policy_noise: 0.0}}\n\
                 critic: {{n_critics: {critics}, n_quantiles: 25, hidden: [{hidden}, {hidden}, {hidden}], loss_norm: all}}\n\
                 truncation: {{rule: linear-distance, eta: {AUTHORS_ETA:?}, c_min: {c_min}, c_max: {c_max}}}\n\
                 uncertainty: {{k: 1, query: target}}\n"
            )
        };
        let (name, extra) = match algo {
            "darl" | "n-darl" | "bc" => (algo, String::new()),
            "tqc" => (algo, "truncation: {eta: 0.0, c_min: 10, c_max: 10}\n".to_string()),
            "td3bc" => (algo, "critic: {n_critics: 2, n_quantiles: 1, hidden: [256, 256]}\n".to_string()),
            // IQL as its paper runs MuJoCo (CORL `iql.py`): 2 × 256 networks, lr 3e-4.
            "iql" => (algo, "critic: {n_critics: 2, n_quantiles: 1, hidden: [256, 256]}\niql: {}\n".to_string()),
            // CQL as CORL's MuJoCo configs: 3 × 256 actor at lr 3e-5, 3 × 256 twin Q at 3e-4.
            "cql" => (
                algo,
                "actor: {hidden: [256, 256, 256], lr: 3.0e-5}\n\
                 critic: {n_critics: 2, n_quantiles: 1, hidden: [256, 256, 256], lr: 3.0e-4}\ncql: {}\n"
                    .to_string(),
            ),
            "darl-authors" => (Self::preset_base(algo), authors(algo, 10, 512, 50, 150)),
            "darl-authors-s" => (Self::preset_base(algo), authors(algo, 5, 256, 25, 75)),
            other => {
                return Err(ConfigError::Invalid {
                    path: PathBuf::from("--algo"),
                    key: "algo".into(),
                    message: format!(
                        "unknown algorithm `{other}` (darl, n-darl, tqc, td3bc, bc, iql, cql, or the presets darl-authors, darl-authors-s)"
                    ),
                })
            }
        };
        let quoted = serde_yaml::to_string(task).unwrap_or_default();
        Ok(format!("algo: {name}\ntask: {}\n{extra}", quoted.trim()))
    }
}

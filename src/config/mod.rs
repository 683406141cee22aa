//! Typed run configuration: YAML with `deny_unknown_fields`, nested sections, defaults, and
//! validation after parsing. Every hyperparameter of training lives here.
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod knobs;
mod load;
mod pack;
mod presets;
mod sections;
mod yaml;

pub use knobs::{knob, Check, Knob, PackRule};
pub use load::{Set, Source};
pub use pack::{Pack, PackError};
pub use sections::{ActorConfig, CqlConfig, CriticConfig, IqlConfig, TrainConfig, TruncationConfig, UncertaintyConfig};
use yaml::with_suggestion;
pub use yaml::{differing_keys, set_yaml_key};

/// l_H: the feature dimension of DARL's estimator, which the KD-tree is compiled for
/// (`uncertainty::index` re-exports it).
pub const FEATURE_DIM: usize = 8;

/// η of the `darl-authors` presets' linear-distance rule, chosen from the measured distances d
/// (`darl calibrate --distances`): on generated hopper medium-replay it puts 54 % of a trained
/// policy's targets strictly between C_min and C_max (58 % on hopper random); η = 1 puts 99.8 %
/// there and η = 10 3 % (docs/DEVIATIONS.md, "η for the linear rule").
pub const AUTHORS_ETA: f64 = 3.0;

/// Output dimension of the authors' random feature network (`uncertainty.net: authors`; their
/// driver's `--output_dim` default). Its features enter the [`FEATURE_DIM`]-dim KD-tree through a
/// fixed isometry, so every distance is the 6-dim one.
pub const AUTHORS_FEATURE_DIM: usize = 6;

/// Hidden width of the authors' feature network (Linear(s+a → 256) and its residual blocks).
pub const AUTHORS_FEATURE_HIDDEN: usize = 256;

/// How time-limit rows are treated when building transitions (`data` re-exports it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeLimits {
    /// D4RL's `qlearning_dataset`: next_obs = obs[i+1], time-limit rows and the last row dropped.
    #[default]
    Drop,
    /// Keep time-limit rows and bootstrap through them (needs `next_observations`).
    Bootstrap,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {key}: {message}")]
    Invalid { path: PathBuf, key: String, message: String },
    #[error("{path}: cannot read: {message}")]
    Io { path: PathBuf, message: String },
    /// An override (`--set`, a train flag, a sweep axis) whose value is wrong, named as given.
    #[error("{given_as}: {message}")]
    Set { given_as: String, message: String },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Distance-aware uncertainty + adaptive truncated quantile critics + TD3+BC actor.
    Darl,
    /// The same ensemble with no truncation (the paper's ablation "N-DARL").
    NDarl,
    /// Fixed truncation (TQC): drop = c_min = c_max atoms for every sample.
    Tqc,
    /// TD3+BC: twin MSE critics.
    Td3bc,
    /// Behaviour cloning.
    Bc,
    /// Implicit Q-learning (Kostrikov et al. 2022): expectile V, twin Q on r + γV(s'),
    /// advantage-weighted regression of a Gaussian actor (`iql:`).
    Iql,
    /// Conservative Q-learning (Kumar et al. 2020) on SAC: the logsumexp penalty over sampled
    /// actions minus the data actions' Q, a tanh-Gaussian actor (`cql:`).
    Cql,
}

impl Algo {
    pub fn name(self) -> &'static str {
        match self {
            Algo::Darl => "darl",
            Algo::NDarl => "n-darl",
            Algo::Tqc => "tqc",
            Algo::Td3bc => "td3bc",
            Algo::Bc => "bc",
            Algo::Iql => "iql",
            Algo::Cql => "cql",
        }
    }
    pub fn distributional(self) -> bool {
        matches!(self, Algo::Darl | Algo::NDarl | Algo::Tqc)
    }
}

/// Precision of the networks' matrix multiplies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    #[default]
    Fp32,
    Bf16,
}

impl Precision {
    pub fn is_fp32(&self) -> bool {
        *self == Precision::Fp32
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    #[default]
    Cpu,
    Cuda,
    Auto,
}

pub(crate) fn is_true(b: &bool) -> bool {
    *b
}

pub(crate) fn is_false(b: &bool) -> bool {
    !*b
}

/// Config keys that change no number a run computes: [`differing_keys`] ignores them, so a
/// resume or a table cell does not tell runs apart by them.
pub const NEUTRAL_KEYS: [&str; 1] = ["train.tensorboard"];

/// The drop function f of DARL's adaptive truncation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DropRule {
    /// darl's default: f = clip(round(η·U_c), C_min, C_max) with U_c the calibrated
    /// log-distance (`uncertainty.calibration`).
    #[default]
    LogDistance,
    /// The DARL authors' released code: f = C_min + ⌊(C_max − C_min)·clip(η·d, 0, 1)⌋ with d
    /// the raw feature distance to the nearest dataset pair (needs `uncertainty.k: 1`); the
    /// float32 arithmetic keeps the ⌈(N − C_min) − (C_max − C_min)·clip(η·d, 0, 1)⌉ lowest atoms.
    LinearDistance,
}

impl DropRule {
    pub fn is_default(&self) -> bool {
        *self == DropRule::LogDistance
    }
}

/// What the quantile Huber loss (Eq. 4) of one target averages over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossNorm {
    /// darl's default, Eq. 4 as written: (1/(N'·N_A)) Σ over the N' kept atoms.
    #[default]
    Kept,
    /// The DARL authors' code: the mean over all N_C·N_A pooled atoms with the dropped ones
    /// zeroed, (1/(N_C·N_A·N_A)) Σ over the kept ones: a target with more drops weighs less.
    All,
}

impl LossNorm {
    pub fn is_default(&self) -> bool {
        *self == LossNorm::Kept
    }
}

/// The calibrations of U that darl supports. Each is affine in log R_k, clamped at 0:
/// U_c = max(0, gain · log(R_k / R_0)), R_0 at `reference_quantile` of the leave-one-out R_k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Calibration {
    /// gain 1: U_c = max(0, log(R_k / R_0)).
    Reference,
    /// U_c = 0 at R_0 and 1 at R_ood, the median R_k of dataset states with actions moved by
    /// b·N(0, 1): gain = 1 / log(R_ood / R_0).
    TwoPoint,
    /// The paper's raw U = l_H · log R_k, shifted to 0 at R_0: gain = l_H.
    Shifted,
}

/// The random, never-trained feature network h of the distance-aware uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureNetKind {
    /// darl's: an orthonormal projection to l_H = [`FEATURE_DIM`] dims, then `layers` residual
    /// blocks z + relu(W z + b) with ‖W‖₂ ≤ `spectral_bound` (the paper's bi-Lipschitz map).
    #[default]
    Darl,
    /// The DARL authors' released code: Linear(s+a → 256), `layers` residual blocks z + Linear(relu(
    /// Linear(relu(z)))), ReLU, Linear(→ [`AUTHORS_FEATURE_DIM`]); PyTorch's default uniform init,
    /// no spectral normalisation, features not rescaled.
    Authors,
}

impl FeatureNetKind {
    pub fn is_default(&self) -> bool {
        *self == FeatureNetKind::Darl
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QueryPoint {
    Policy,
    Target,
}

/// One run's whole, validated configuration (a YAML file, `darl train --set`, or an
/// algorithm's defaults): algorithm, task, dataset, seed, device and the sections above. Every
/// hyperparameter a run uses is here; its resolved form is written to `RUN_DIR/config.yaml`.
/// Unknown keys are errors (`deny_unknown_fields`); [`Config::validate`] checks the ranges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub algo: Algo,
    /// Name of this variant in tables and plots (default: the algo's name); sweeps set it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// Task name: picks the evaluation env and the D4RL score references.
    pub task: String,
    /// Dataset path or name (default: the task name, resolved like `darl dataset info`).
    #[serde(default)]
    pub dataset: Option<String>,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub device: DeviceChoice,
    #[serde(default)]
    pub train: TrainConfig,
    #[serde(default)]
    pub actor: ActorConfig,
    #[serde(default)]
    pub critic: CriticConfig,
    #[serde(default)]
    pub truncation: TruncationConfig,
    #[serde(default)]
    pub uncertainty: UncertaintyConfig,
    /// IQL's own settings: present exactly when `algo: iql` (filled with the defaults when the
    /// file leaves it out; refused on any other algorithm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iql: Option<IqlConfig>,
    /// CQL's own settings: present exactly when `algo: cql`, as `iql:` is for IQL.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cql: Option<CqlConfig>,
}

impl Config {
    pub fn from_yaml(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let mut cfg: Config = serde_yaml::from_str(text)
            .map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: with_suggestion(&e.to_string()) })?;
        cfg.validate(path)?;
        // An algorithm's own section is always resolved in full, so the run's config.yaml
        // shows every value it trains with.
        match cfg.algo {
            Algo::Iql => _ = cfg.iql.get_or_insert_with(IqlConfig::default),
            Algo::Cql => _ = cfg.cql.get_or_insert_with(CqlConfig::default),
            _ => {}
        }
        Ok(cfg)
    }

    /// Standard normals per minibatch row that this algorithm's update reads (the `noise` of a
    /// minibatch): |A| for TD3-style target smoothing, (2 + 3n)·|A| for CQL (see `agents::cql`).
    pub fn noise_width(&self, act_dim: i64) -> i64 {
        match self.algo {
            Algo::Cql => (2 + 3 * self.cql().n_actions) * act_dim,
            _ => act_dim,
        }
    }

    /// IQL's settings (the defaults for a config that has none).
    pub fn iql(&self) -> IqlConfig {
        self.iql.clone().unwrap_or_default()
    }

    /// CQL's settings (the defaults for a config that has none).
    pub fn cql(&self) -> CqlConfig {
        self.cql.clone().unwrap_or_default()
    }

    pub fn from_file(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Io { path: path.to_path_buf(), message: e.to_string() })?;
        Self::from_yaml(&text, path)
    }

    pub fn to_yaml(&self) -> String {
        serde_yaml::to_string(self).unwrap_or_default()
    }

    /// The column name of this run in tables and plots.
    pub fn label(&self) -> &str {
        self.label.as_deref().unwrap_or(self.algo.name())
    }

    /// Every knob's range from the table (the sections in `config.yaml` order, an algorithm's
    /// own section when present), then the cross-field rules.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        use knobs::check_ranges;
        let ranges = check_ranges(&self.train)
            .and(check_ranges(&self.actor))
            .and(check_ranges(&self.critic))
            .and(check_ranges(&self.truncation))
            .and(check_ranges(&self.uncertainty))
            .and(self.iql.as_ref().map_or(Ok(()), check_ranges))
            .and(self.cql.as_ref().map_or(Ok(()), check_ranges));
        ranges.map_err(|(k, why)| ConfigError::Invalid {
            path: path.to_path_buf(),
            key: k.key.into(),
            message: format!("{why} ({})", k.doc_text()),
        })?;
        self.cross_field().map_err(|(key, message)| ConfigError::Invalid { path: path.to_path_buf(), key, message })
    }

    /// The rules that tie knobs together (each names the key it blames).
    fn cross_field(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, message: String| Err((key.to_string(), message));
        let (algo, name, c, tr, u) = (self.algo, self.algo.name(), &self.critic, &self.truncation, &self.uncertainty);
        let shape = format!("{} × {}", c.n_critics, c.n_quantiles);
        if algo == Algo::Td3bc && (c.n_quantiles != 1 || c.n_critics < 2) {
            return bad("critic", format!("td3bc needs n_quantiles = 1 and n_critics ≥ 2, got {shape}"));
        }
        if matches!(algo, Algo::Iql | Algo::Cql) && (c.n_quantiles != 1 || c.n_critics != 2) {
            return bad(
                "critic",
                format!("{name} uses twin scalar critics: n_critics = 2 and n_quantiles = 1, got {shape}"),
            );
        }
        // An algorithm's own section is refused on every other algorithm (it would be ignored).
        for (sec, owner, present) in [("iql", Algo::Iql, self.iql.is_some()), ("cql", Algo::Cql, self.cql.is_some())] {
            if present && algo != owner {
                return bad(sec, format!("{name} does not read `{sec}:` (only algo: {sec} does): remove it"));
            }
        }
        if let Some((lo, hi)) = self.iql.as_ref().map(|q| (q.log_std_min, q.log_std_max)).filter(|(l, h)| !(l < h)) {
            return bad("iql.log_std_min", format!("must be < log_std_max, got {lo} and {hi}"));
        }
        // A drop rule only darl reads is refused for every other algorithm alike.
        if tr.rule == DropRule::LinearDistance && algo != Algo::Darl {
            return bad("truncation.rule", format!("{name} does not read truncation.rule (linear-distance is a darl drop rule; {name} never adapts its drop count): remove it"));
        }
        // The atom counts matter to darl and tqc (n-darl drops nothing).
        if matches!(algo, Algo::Darl | Algo::Tqc) {
            let (atoms, lo, hi) = (c.n_critics * c.n_quantiles, tr.c_min, tr.c_max);
            if lo > hi {
                return bad("truncation.c_min", format!("needs 0 ≤ c_min ≤ c_max, got {lo} and {hi}"));
            }
            if hi >= atoms {
                return bad("truncation.c_max", format!("must be < n_critics·n_quantiles = {atoms}, got {hi}"));
            }
            if algo == Algo::Tqc && lo != hi {
                return bad(
                    "truncation",
                    format!("tqc drops a fixed number of atoms: set c_min = c_max (got {lo} and {hi})"),
                );
            }
            if tr.rule == DropRule::LinearDistance && u.k != 1 {
                return bad("truncation.rule", format!("linear-distance uses the distance to the nearest dataset pair (the authors' k = 1): set uncertainty.k: 1, got {}", u.k));
            }
        }
        if u.calibration == Calibration::TwoPoint && !(u.ood_noise > 0.0 && u.ood_noise.is_finite()) {
            return bad("uncertainty.ood_noise", format!("two-point calibration needs b > 0, got {}", u.ood_noise));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Wall of the knob table: every committed run's `config.yaml` under `results/` loads and
    /// re-serialises byte-identically (config hashes sit in checkpoints: old runs must resume).
    #[test]
    fn every_committed_run_config_round_trips_byte_identically() {
        let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("results");
        let files = crate::fsx::files_under(&results, &|p| p.file_name().is_some_and(|n| n == "config.yaml"));
        assert!(files.len() >= 100, "only {} run configs found under results/", files.len());
        for f in &files {
            let text = std::fs::read_to_string(f).unwrap();
            let cfg = Config::from_yaml(&text, f).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(cfg.to_yaml(), text, "{} does not re-serialise byte-identically", f.display());
        }
    }

    fn parse(y: &str) -> Result<Config, ConfigError> {
        Config::from_yaml(y, Path::new("t.yaml"))
    }

    /// The darl-only drop rule is refused the same way for every algorithm that does not read
    /// it (n-darl and bc used to accept it silently, tqc refused it with other words).
    #[test]
    fn a_drop_rule_only_darl_reads_is_refused_for_every_other_algorithm() {
        let with_rule = |algo: &str| {
            let y = Config::defaults_yaml(algo, "hopper-random-gen-v2").unwrap();
            let mut v: serde_yaml::Value = serde_yaml::from_str(&y).unwrap();
            set_yaml_key(&mut v, "truncation.rule", serde_yaml::Value::String("linear-distance".into()));
            set_yaml_key(&mut v, "uncertainty.k", serde_yaml::Value::Number(1.into()));
            parse(&serde_yaml::to_string(&v).unwrap())
        };
        for algo in ["tqc", "n-darl", "td3bc", "bc"] {
            let e = with_rule(algo).unwrap_err().to_string();
            assert!(e.contains(&format!("{algo} does not read truncation.rule")), "{algo}: {e}");
        }
        assert!(with_rule("darl").is_ok());
    }

    /// Every shipped per-task config parses and validates, and each IQL / CQL one trains with
    /// exactly its preset's settings (`darl train --algo A --task T` = `--config configs/A/T.yaml`)
    /// but for the budget and the dataset path. The rule for the generated sets' configs
    /// (docs/DEVIATIONS.md): each `T-gen-v2.yaml` equals its D4RL twin `T-v2.yaml` but for the
    /// task and the dataset path, so a generated row trains with the settings of its D4RL row.
    #[test]
    fn shipped_configs_parse_and_the_new_algorithms_match_their_presets() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let (mut seen, mut twins) = (0, 0);
        for algo in ["darl", "n-darl", "tqc", "td3bc", "bc", "iql", "cql"] {
            for e in std::fs::read_dir(root.join(algo)).unwrap().flatten() {
                let path = e.path();
                let c = Config::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
                seen += 1;
                if matches!(algo, "iql" | "cql") {
                    let mut preset = Config::from_yaml(&Config::defaults_yaml(algo, &c.task).unwrap(), &path).unwrap();
                    preset.train.steps = c.train.steps;
                    preset.dataset = c.dataset.clone();
                    assert_eq!(c, preset, "{}", path.display());
                }
                let name = path.file_name().unwrap().to_string_lossy().into_owned();
                if let Some(t) = name.strip_suffix("-gen-v2.yaml") {
                    let mut twin = Config::from_file(&root.join(algo).join(format!("{t}-v2.yaml")))
                        .unwrap_or_else(|e| panic!("{name}'s D4RL twin: {e}"));
                    twin.task = c.task.clone();
                    twin.dataset = c.dataset.clone();
                    assert_eq!(c, twin, "{} differs from its D4RL twin", path.display());
                    twins += 1;
                }
            }
        }
        assert!(seen >= 60 + 2 * 30, "{seen} configs");
        assert_eq!(twins, 7 * 15, "every algorithm has the 15 generated MuJoCo sets");
    }

    /// An algorithm's own section is refused on the others, filled in full on its own, and
    /// IQL / CQL need the twin scalar critics.
    #[test]
    fn algorithm_sections_are_refused_elsewhere_and_resolved_in_full() {
        let e = parse("algo: td3bc\ntask: t\ncritic: {n_critics: 2, n_quantiles: 1}\niql: {beta: 1}\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("td3bc does not read `iql:`"), "{e}");
        let e = parse("algo: iql\ntask: t\ncritic: {n_critics: 2, n_quantiles: 1}\ncql: {}\n").unwrap_err().to_string();
        assert!(e.contains("iql does not read `cql:`"), "{e}");
        let e = parse("algo: cql\ntask: t\n").unwrap_err().to_string();
        assert!(e.contains("twin scalar critics"), "{e}");
        let c = parse("algo: iql\ntask: t\ncritic: {n_critics: 2, n_quantiles: 1}\n").unwrap();
        assert_eq!(c.iql, Some(IqlConfig::default()));
        assert!(c.to_yaml().contains("expectile: 0.7"), "{}", c.to_yaml());
        assert_eq!(parse(&c.to_yaml()).unwrap(), c);
        let e = parse("algo: iql\ntask: t\ncritic: {n_critics: 2, n_quantiles: 1}\niql: {expectile: 1.0}\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("iql.expectile"), "{e}");
        let d = parse("algo: darl\ntask: t\n").unwrap();
        assert!(!d.to_yaml().contains("iql") && !d.to_yaml().contains("cql"), "{}", d.to_yaml());
        let q = parse("algo: cql\ntask: t\ncritic: {n_critics: 2, n_quantiles: 1}\ncql: {n_actions: 4}\n").unwrap();
        assert_eq!(q.noise_width(3), (2 + 3 * 4) * 3);
        assert_eq!(d.noise_width(3), 3);
    }

    #[test]
    fn defaults_fill_sections_and_round_trip() {
        let c = parse("algo: darl\ntask: hopper-medium-v2\n").unwrap();
        assert_eq!(c.critic.n_critics, 5);
        assert_eq!(c.critic.n_quantiles, 25);
        assert_eq!(c.truncation.c_max, 60);
        let again = parse(&c.to_yaml()).unwrap();
        assert_eq!(c, again);
    }

    #[test]
    fn unknown_keys_are_rejected_with_the_valid_ones() {
        let e = parse("algo: darl\ntask: t\ntruncation: {etaa: 3}\n").unwrap_err().to_string();
        assert!(e.contains("t.yaml") && e.contains("unknown field `etaa`") && e.contains("`eta`"), "{e}");
        assert!(e.contains("did you mean `eta`?"), "{e}");
        let e = parse("algo: darl\ntask: t\ncritic: {n_critic: 3}\n").unwrap_err().to_string();
        assert!(e.contains("did you mean `n_critics`?"), "{e}");
        let e = parse("algo: darl\ntask: t\ntrian: {}\n").unwrap_err().to_string();
        assert!(e.contains("did you mean `train`?"), "{e}");
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        for (y, key) in [
            ("algo: darl\ntask: t\nuncertainty: {k: 0}\n", "uncertainty.k"),
            ("algo: darl\ntask: t\ntruncation: {c_max: 125}\n", "truncation.c_max"),
            ("algo: darl\ntask: t\ntruncation: {eta: -1}\n", "truncation.eta"),
            ("algo: darl\ntask: t\nuncertainty: {feature_dim: 6}\n", "uncertainty.feature_dim"),
            ("algo: td3bc\ntask: t\n", "critic"),
            ("algo: tqc\ntask: t\n", "truncation"),
        ] {
            let e = parse(y).unwrap_err().to_string();
            assert!(e.contains(key), "{y}: {e}");
        }
        // A range error names the key, the range and the value, and quotes the knob's doc.
        let e = parse("algo: darl\ntask: t\ntrain: {eval_every: 0}\n").unwrap_err().to_string();
        assert!(e.contains("train.eval_every: must be ≥ 1, got 0 (Evaluate the policy every N gradient steps"), "{e}");
    }

    /// `uncertainty.net` parses, round-trips, is written only when not the default (so older
    /// runs' resolved configs, and their hashes, stay as they were) and refuses unknown kinds.
    #[test]
    fn the_feature_net_option_round_trips_and_stays_out_of_default_configs() {
        let c = parse("algo: darl\ntask: t\nuncertainty: {net: authors}\n").unwrap();
        assert_eq!(c.uncertainty.net, FeatureNetKind::Authors);
        assert!(c.to_yaml().contains("net: authors"));
        assert_eq!(parse(&c.to_yaml()).unwrap(), c);
        let d = parse("algo: darl\ntask: t\n").unwrap();
        assert_eq!(d.uncertainty.net, FeatureNetKind::Darl);
        assert!(!d.to_yaml().contains("net:"), "{}", d.to_yaml());
        let e = parse("algo: darl\ntask: t\nuncertainty: {net: resnet}\n").unwrap_err().to_string();
        assert!(e.contains("resnet") && e.contains("authors"), "{e}");
    }

    #[test]
    fn wrong_types_are_parse_errors() {
        let e = parse("algo: darl\ntask: t\ntrain: {steps: many}\n").unwrap_err().to_string();
        assert!(e.contains("train.steps") || e.contains("invalid type"), "{e}");
    }
}

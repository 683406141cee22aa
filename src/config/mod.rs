//! Typed run configuration: YAML with `deny_unknown_fields`, nested sections, defaults, and
//! validation after parsing. Every hyperparameter of training lives here.
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod pack;
mod presets;
mod yaml;

pub use pack::{Pack, PackError};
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

/// `train:` — the training loop: budget, minibatch size, when to log, evaluate and checkpoint,
/// the state normalisation, threads, matmul precision and TensorBoard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Gradient steps.
    pub steps: u64,
    pub batch_size: i64,
    pub eval_every: u64,
    pub eval_episodes: usize,
    /// Parallel evaluation envs (one Python call per batch step).
    pub eval_envs: usize,
    pub log_every: u64,
    pub checkpoint_every: u64,
    pub time_limits: TimeLimits,
    /// Normalise states by the dataset mean/std (TD3+BC), also at evaluation.
    pub normalize_states: bool,
    pub state_norm_eps: f64,
    /// libtorch intra-op threads (0 = all cores).
    pub threads: usize,
    /// Matrix multiplies of the actor and critic networks in `fp32` or `bf16` (autocast-style:
    /// weights, Adam state, targets, the losses and the k-NN features stay fp32). Left out of
    /// the saved config when fp32, so older runs resume unchanged.
    #[serde(skip_serializing_if = "Precision::is_fp32")]
    pub precision: Precision,
    /// TensorBoard event files in `RUN_DIR/tb/`, mirroring `metrics.csv` (`--no-tensorboard`
    /// turns them off). Left out of the saved config when on, and never part of a config
    /// comparison ([`NEUTRAL_KEYS`]): it changes no number a run computes.
    #[serde(skip_serializing_if = "is_true")]
    pub tensorboard: bool,
}

fn is_true(b: &bool) -> bool {
    *b
}

/// Config keys that change no number a run computes: [`differing_keys`] ignores them, so a
/// resume or a table cell does not tell runs apart by them.
pub const NEUTRAL_KEYS: [&str; 1] = ["train.tensorboard"];

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 1_000_000,
            batch_size: 256,
            eval_every: 5_000,
            eval_episodes: 10,
            eval_envs: 10,
            log_every: 1_000,
            checkpoint_every: 50_000,
            time_limits: TimeLimits::Drop,
            normalize_states: true,
            state_norm_eps: 1e-3,
            threads: 0,
            precision: Precision::Fp32,
            tensorboard: true,
        }
    }
}

/// `actor:` — the TD3+BC actor (Eq. 1): widths, learning rate, α, the policy delay and the
/// target-action smoothing noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActorConfig {
    pub hidden: Vec<i64>,
    pub lr: f64,
    /// TD3+BC's α in λ = α / mean|Q|.
    pub alpha: f64,
    pub policy_delay: u64,
    /// Target policy smoothing noise std and clip.
    pub policy_noise: f64,
    pub noise_clip: f64,
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            hidden: vec![256, 256],
            lr: 3e-4,
            alpha: 2.5,
            policy_delay: 2,
            policy_noise: 0.2,
            noise_clip: 0.5,
        }
    }
}

/// `critic:` — the quantile critic ensemble (Eq. 4): N_C critics of N_A quantiles, widths,
/// learning rate, γ, the Polyak τ, the Huber κ and the loss normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CriticConfig {
    pub n_critics: i64,
    /// Quantiles per critic (1 for td3bc's scalar critics).
    pub n_quantiles: i64,
    pub hidden: Vec<i64>,
    pub lr: f64,
    pub gamma: f64,
    pub tau: f64,
    /// Huber threshold κ of the quantile loss.
    pub kappa: f64,
    /// What Eq. 4 averages over per target (written only when not the default).
    #[serde(skip_serializing_if = "LossNorm::is_default")]
    pub loss_norm: LossNorm,
}

impl Default for CriticConfig {
    fn default() -> Self {
        CriticConfig {
            n_critics: 5,
            n_quantiles: 25,
            hidden: vec![256, 256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            kappa: 1.0,
            loss_norm: LossNorm::Kept,
        }
    }
}

/// How many of the pooled N_C·N_A target atoms a run drops (darl only; tqc drops C_min, n-darl
/// none): f(U) between C_min and C_max, by `rule`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TruncationConfig {
    /// The drop function's scale: η in f(U) (both rules).
    pub eta: f64,
    pub c_min: i64,
    pub c_max: i64,
    /// The drop function (written only when it is not the default, so the resolved configs of
    /// runs made before the option existed read back unchanged).
    #[serde(skip_serializing_if = "DropRule::is_default")]
    pub rule: DropRule,
}

impl Default for TruncationConfig {
    fn default() -> Self {
        TruncationConfig { eta: 100.0, c_min: 10, c_max: 60, rule: DropRule::LogDistance }
    }
}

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

/// `uncertainty:` — DARL's distance-aware estimator (Eq. 3): the random feature network
/// (depth, spectral bound, power iterations), k of the k-NN distance, the calibration of U and
/// the point (s', π(s') or s', a') it is queried at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UncertaintyConfig {
    /// l_H; must equal the KD-tree's compiled dimension.
    pub feature_dim: usize,
    /// Which random feature network h is: darl's (the default) or the authors' (written only when
    /// it is not the default, so the resolved configs of runs made before the option existed read
    /// back unchanged).
    #[serde(skip_serializing_if = "FeatureNetKind::is_default")]
    pub net: FeatureNetKind,
    /// Residual blocks D of the feature network (either kind).
    pub layers: usize,
    /// u: bound on each ‖W_d‖₂ (`net: darl` only; the authors' net has no spectral normalisation).
    pub spectral_bound: f64,
    /// Power iterations of the spectral normalisation (`net: darl` only).
    pub power_iters: usize,
    /// k of the k-th nearest neighbour.
    pub k: usize,
    /// How R_k becomes the calibrated U_c that the drop function f(U) sees (docs/DEVIATIONS.md).
    pub calibration: Calibration,
    /// R_0, the zero point of U_c: this quantile of leave-one-out R_k over dataset points.
    pub reference_quantile: f64,
    pub reference_samples: usize,
    /// `two-point`: the out-of-distribution reference moves the sampled dataset actions by
    /// b·N(0, 1) with this b (as in Fig. 2), unclipped.
    pub ood_noise: f64,
    /// Where U is measured: `policy` = U(s', π(s')) (Algorithm 1, line 6), `target` = U at the
    /// smoothed target action a' whose atoms are truncated.
    pub query: QueryPoint,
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

impl Default for UncertaintyConfig {
    fn default() -> Self {
        UncertaintyConfig {
            feature_dim: FEATURE_DIM,
            net: FeatureNetKind::Darl,
            layers: 2,
            spectral_bound: 0.9,
            power_iters: 50,
            k: 5,
            calibration: Calibration::TwoPoint,
            reference_quantile: 0.5,
            reference_samples: 10_000,
            ood_noise: 1.0,
            query: QueryPoint::Policy,
        }
    }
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

/// `iql:` — Implicit Q-learning's settings beyond the shared sections (`actor.hidden`/`lr` are
/// the Gaussian actor's, `critic.hidden`/`lr`/`gamma`/`tau` the twin Q's and V's). Defaults:
/// the IQL paper's MuJoCo settings, as CORL's `iql.py` ships them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IqlConfig {
    /// τ of the expectile loss of V on min(Q'_1, Q'_2).
    pub expectile: f64,
    /// β, the inverse temperature of the advantage weight exp(β·A).
    pub beta: f64,
    /// The advantage weight's clip: min(exp(β·A), max_weight).
    pub max_weight: f64,
    /// V's learning rate.
    pub value_lr: f64,
    /// The actor's learning rate follows a cosine from `actor.lr` to 0 over `train.steps`.
    pub cosine_actor_lr: bool,
    /// Rewards × 1000 / (max − min episode return of the dataset), the paper's MuJoCo rule.
    pub normalize_reward: bool,
    /// Clamp of the actor's state-independent log σ.
    pub log_std_min: f64,
    pub log_std_max: f64,
}

impl Default for IqlConfig {
    fn default() -> Self {
        IqlConfig {
            expectile: 0.7,
            beta: 3.0,
            max_weight: 100.0,
            value_lr: 3e-4,
            cosine_actor_lr: true,
            normalize_reward: true,
            log_std_min: -20.0,
            log_std_max: 2.0,
        }
    }
}

/// `cql:` — Conservative Q-learning's settings beyond the shared sections (`actor.hidden`/`lr`
/// are the tanh-Gaussian actor's and the entropy temperature's, `critic.*` the twin Q's).
/// Defaults: CORL's MuJoCo configs (`configs/offline/cql/*`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CqlConfig {
    /// α of the conservative term (its fixed weight; with `lagrange`, the scale of α′).
    pub alpha: f64,
    /// Sampled actions per state and kind (uniform, π(·|s), π(·|s')).
    pub n_actions: i64,
    /// Temperature of the logsumexp.
    pub temperature: f64,
    /// Subtract each sample's log density (uniform: log 0.5^|A|; policy: log π) inside the
    /// logsumexp, as CQL(H) with importance sampling does.
    pub importance_sample: bool,
    /// Tune α′ by dual gradient descent towards `target_action_gap` (the Lagrange variant).
    pub lagrange: bool,
    pub target_action_gap: f64,
    /// Learning rate of log α′ (Lagrange variant).
    pub alpha_prime_lr: f64,
    /// Automatic entropy tuning towards −|A| (else α_SAC = `alpha_multiplier`).
    pub auto_entropy: bool,
    pub alpha_multiplier: f64,
    /// Subtract α_SAC·log π(a'|s') in the TD target.
    pub backup_entropy: bool,
    /// Orthogonal init of the Q networks (gain √2, bias 0; last layer gain 0.01).
    pub orthogonal_init: bool,
    /// The actor's log σ = multiplier·raw + offset, then clamped to [−20, 2].
    pub log_std_multiplier: f64,
    pub log_std_offset: f64,
}

impl Default for CqlConfig {
    fn default() -> Self {
        CqlConfig {
            alpha: 10.0,
            n_actions: 10,
            temperature: 1.0,
            importance_sample: true,
            lagrange: false,
            target_action_gap: -1.0,
            alpha_prime_lr: 3e-4,
            auto_entropy: true,
            alpha_multiplier: 1.0,
            backup_entropy: false,
            orthogonal_init: true,
            log_std_multiplier: 1.0,
            log_std_offset: -1.0,
        }
    }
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

    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| {
            Err(ConfigError::Invalid { path: path.to_path_buf(), key: key.into(), message })
        };
        let t = &self.train;
        if t.steps == 0 {
            return bad("train.steps", "must be ≥ 1".into());
        }
        if t.batch_size < 1 {
            return bad("train.batch_size", format!("must be ≥ 1, got {}", t.batch_size));
        }
        for (k, v) in [
            ("train.eval_every", t.eval_every),
            ("train.log_every", t.log_every),
            ("train.checkpoint_every", t.checkpoint_every),
        ] {
            if v == 0 {
                return bad(k, "must be ≥ 1".into());
            }
        }
        if t.eval_episodes == 0 || t.eval_envs == 0 {
            return bad("train.eval_episodes", "eval_episodes and eval_envs must be ≥ 1".into());
        }
        if !(t.state_norm_eps > 0.0) {
            return bad("train.state_norm_eps", format!("must be > 0, got {}", t.state_norm_eps));
        }
        let a = &self.actor;
        if a.hidden.is_empty() || a.hidden.iter().any(|&h| h < 1) {
            return bad("actor.hidden", format!("needs ≥ 1 positive layer width, got {:?}", a.hidden));
        }
        if !(a.lr > 0.0)
            || !(a.alpha >= 0.0)
            || a.policy_delay == 0
            || !(a.policy_noise >= 0.0)
            || !(a.noise_clip >= 0.0)
        {
            return bad(
                "actor",
                "lr > 0, alpha ≥ 0, policy_delay ≥ 1, policy_noise ≥ 0 and noise_clip ≥ 0 are required".into(),
            );
        }
        let c = &self.critic;
        if c.hidden.is_empty() || c.hidden.iter().any(|&h| h < 1) {
            return bad("critic.hidden", format!("needs ≥ 1 positive layer width, got {:?}", c.hidden));
        }
        if c.n_critics < 1 || c.n_quantiles < 1 {
            return bad("critic.n_critics", "n_critics and n_quantiles must be ≥ 1".into());
        }
        if !(c.lr > 0.0) {
            return bad("critic.lr", format!("must be > 0, got {}", c.lr));
        }
        if !(c.gamma > 0.0 && c.gamma <= 1.0) {
            return bad("critic.gamma", format!("must be in (0, 1], got {}", c.gamma));
        }
        if !(c.tau > 0.0 && c.tau <= 1.0) {
            return bad("critic.tau", format!("must be in (0, 1], got {}", c.tau));
        }
        if !(c.kappa > 0.0) {
            return bad("critic.kappa", format!("must be > 0, got {}", c.kappa));
        }
        if self.algo == Algo::Td3bc && (c.n_quantiles != 1 || c.n_critics < 2) {
            return bad(
                "critic",
                format!("td3bc needs n_quantiles = 1 and n_critics ≥ 2, got {} × {}", c.n_critics, c.n_quantiles),
            );
        }
        // An algorithm's own section is refused on every other algorithm (it would be ignored).
        for (section, owner, present) in
            [("iql", Algo::Iql, self.iql.is_some()), ("cql", Algo::Cql, self.cql.is_some())]
        {
            if present && self.algo != owner {
                return bad(
                    section,
                    format!("{} does not read `{section}:` (only algo: {section} does): remove it", self.algo.name()),
                );
            }
        }
        if matches!(self.algo, Algo::Iql | Algo::Cql) && (c.n_quantiles != 1 || c.n_critics != 2) {
            return bad(
                "critic",
                format!(
                    "{} uses twin scalar critics: n_critics = 2 and n_quantiles = 1, got {} × {}",
                    self.algo.name(),
                    c.n_critics,
                    c.n_quantiles
                ),
            );
        }
        if let Some(q) = &self.iql {
            if !(q.expectile > 0.0 && q.expectile < 1.0) {
                return bad("iql.expectile", format!("must be in (0, 1), got {}", q.expectile));
            }
            let ok = q.beta >= 0.0 && q.beta.is_finite() && q.max_weight > 0.0 && q.value_lr > 0.0;
            if !ok {
                return bad("iql", "beta ≥ 0 (finite), max_weight > 0 and value_lr > 0 are required".into());
            }
            if !(q.log_std_min < q.log_std_max) {
                return bad(
                    "iql.log_std_min",
                    format!("must be < log_std_max, got {} and {}", q.log_std_min, q.log_std_max),
                );
            }
        }
        if let Some(q) = &self.cql {
            if q.n_actions < 1 {
                return bad("cql.n_actions", format!("must be ≥ 1, got {}", q.n_actions));
            }
            let ok = q.alpha >= 0.0 && q.alpha.is_finite() && q.temperature > 0.0 && q.alpha_prime_lr > 0.0;
            if !ok {
                return bad("cql", "alpha ≥ 0 (finite), temperature > 0 and alpha_prime_lr > 0 are required".into());
            }
            if !(q.alpha_multiplier >= 0.0) {
                return bad("cql.alpha_multiplier", format!("must be ≥ 0, got {}", q.alpha_multiplier));
            }
        }
        let tr = &self.truncation;
        let atoms = c.n_critics * c.n_quantiles;
        // A drop rule only darl reads is refused for every other algorithm alike.
        if tr.rule == DropRule::LinearDistance && self.algo != Algo::Darl {
            return bad(
                "truncation.rule",
                format!(
                    "{} does not read truncation.rule (linear-distance is a darl drop rule; {} never adapts its drop count): remove it",
                    self.algo.name(),
                    self.algo.name()
                ),
            );
        }
        // Truncation settings matter to darl and tqc (n-darl drops nothing).
        if matches!(self.algo, Algo::Darl | Algo::Tqc) {
            if !(tr.eta >= 0.0) {
                return bad("truncation.eta", format!("must be ≥ 0, got {}", tr.eta));
            }
            if tr.c_min < 0 || tr.c_min > tr.c_max {
                return bad("truncation.c_min", format!("needs 0 ≤ c_min ≤ c_max, got {} and {}", tr.c_min, tr.c_max));
            }
            if tr.c_max >= atoms {
                return bad("truncation.c_max", format!("must be < n_critics·n_quantiles = {atoms}, got {}", tr.c_max));
            }
            if self.algo == Algo::Tqc && tr.c_min != tr.c_max {
                return bad(
                    "truncation",
                    format!("tqc drops a fixed number of atoms: set c_min = c_max (got {} and {})", tr.c_min, tr.c_max),
                );
            }
            if tr.rule == DropRule::LinearDistance && self.uncertainty.k != 1 {
                return bad(
                    "truncation.rule",
                    format!(
                        "linear-distance uses the distance to the nearest dataset pair (the authors' k = 1): set uncertainty.k: 1, got {}",
                        self.uncertainty.k
                    ),
                );
            }
            if !tr.eta.is_finite() {
                return bad("truncation.eta", format!("must be finite, got {}", tr.eta));
            }
        }
        let u = &self.uncertainty;
        if u.feature_dim != FEATURE_DIM {
            return bad(
                "uncertainty.feature_dim",
                format!("must equal the KD-tree's compiled dimension {FEATURE_DIM}, got {}", u.feature_dim),
            );
        }
        if u.k == 0 {
            return bad("uncertainty.k", "must be ≥ 1".into());
        }
        if !(u.spectral_bound > 0.0) || u.power_iters == 0 || u.layers == 0 {
            return bad("uncertainty", "spectral_bound > 0, power_iters ≥ 1 and layers ≥ 1 are required".into());
        }
        if !(u.reference_quantile >= 0.0 && u.reference_quantile < 1.0) || u.reference_samples < 2 {
            return bad("uncertainty.reference_quantile", "must be in [0, 1), with reference_samples ≥ 2".into());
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
    /// but for the budget and the dataset path.
    #[test]
    fn shipped_configs_parse_and_the_new_algorithms_match_their_presets() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let mut seen = 0;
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
            }
        }
        assert!(seen >= 60 + 2 * 30, "{seen} configs");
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

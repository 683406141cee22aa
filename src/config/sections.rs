//! The knob table: every key of a config's sections, declared once (doc, default, range, pack
//! rule, serialisation rule). Adding a knob is one line here plus its use. Cross-field rules
//! (the td3bc shape, tqc's fixed C, the linear rule's k = 1, C_max below the atom count) are
//! `Config::validate`'s.
use super::knobs::{section, Check::*};
use super::{
    is_false, is_true, Calibration, DropRule, FeatureNetKind, LossNorm, Precision, QueryPoint, TimeLimits, FEATURE_DIM,
};

section! {
    /// `train:` — the training loop: budget, minibatch size, when to log, evaluate and checkpoint,
    /// the state normalisation, threads, matmul precision and TensorBoard.
    TrainConfig in "train" {
        /// Gradient steps.
        steps: u64 = 1_000_000, AtLeast(1.0), Same;
        /// Transitions per minibatch (per packed member).
        batch_size: i64 = 256, AtLeast(1.0), Same;
        /// Evaluate the policy every N gradient steps (and at the last).
        eval_every: u64 = 5_000, AtLeast(1.0), Same;
        /// Episodes per evaluation (seeded seed + 100 + e).
        eval_episodes: usize = 10, AtLeast(1.0), Same;
        /// Parallel evaluation envs (one Python call per batch step).
        eval_envs: usize = 10, AtLeast(1.0), Same;
        /// Write a metrics.csv row (and TensorBoard scalars) every N gradient steps.
        log_every: u64 = 1_000, AtLeast(1.0), Same;
        /// Write a resumable checkpoint every N gradient steps (and at the last).
        checkpoint_every: u64 = 50_000, AtLeast(1.0), Same;
        /// What time-limit rows become: `drop` (D4RL's qlearning_dataset) or `bootstrap`.
        time_limits: TimeLimits = TimeLimits::Drop, Any, Same;
        /// Normalise states by the dataset mean/std (TD3+BC), also at evaluation.
        normalize_states: bool = true, Any, Same;
        /// ε added to the state std of that normalisation.
        state_norm_eps: f64 = 1e-3, Above(0.0), Same;
        /// libtorch intra-op threads (0 = all cores).
        threads: usize = 0, Any, Same;
        /// Matrix multiplies of the actor and critic networks in `fp32` or `bf16` (autocast-style:
        /// weights, Adam state, targets, the losses and the k-NN features stay fp32). Left out of
        /// the saved config when fp32, so older runs resume unchanged.
        precision: Precision = Precision::Fp32, Any, Same, skip = "Precision::is_fp32";
        /// TensorBoard event files in `RUN_DIR/tb/`, mirroring `metrics.csv` (`--no-tensorboard`
        /// turns them off). Left out of the saved config when on, and never part of a config
        /// comparison (`NEUTRAL_KEYS`): it changes no number a run computes.
        tensorboard: bool = true, Any, Same, skip = "is_true";
    }
}

section! {
    /// `actor:` — the TD3+BC actor (Eq. 1): widths, learning rate, α, the policy delay and the
    /// target-action smoothing noise (iql / cql: their Gaussian actor's widths and lr).
    ActorConfig in "actor" {
        /// Hidden layer widths.
        hidden: Vec<i64> = vec![256, 256], Widths, Same;
        /// Adam learning rate of the actor.
        lr: f64 = 3e-4, Above(0.0), Same;
        /// TD3+BC's α in λ = α / mean|Q|.
        alpha: f64 = 2.5, AtLeast(0.0), Same;
        /// Critic steps per actor (and target) step.
        policy_delay: u64 = 2, AtLeast(1.0), Same;
        /// Std of the target policy smoothing noise.
        policy_noise: f64 = 0.2, AtLeast(0.0), Same;
        /// Clip of the target policy smoothing noise.
        noise_clip: f64 = 0.5, AtLeast(0.0), Same;
    }
}

section! {
    /// `critic:` — the quantile critic ensemble (Eq. 4): N_C critics of N_A quantiles, widths,
    /// learning rate, γ, the Polyak τ, the Huber κ and the loss normalisation.
    CriticConfig in "critic" {
        /// N_C, critics in the ensemble.
        n_critics: i64 = 5, AtLeast(1.0), Same;
        /// N_A, quantiles per critic (1 for td3bc's, iql's and cql's scalar critics).
        n_quantiles: i64 = 25, AtLeast(1.0), Same;
        /// Hidden layer widths.
        hidden: Vec<i64> = vec![256, 256, 256], Widths, Same;
        /// Adam learning rate of the critics.
        lr: f64 = 3e-4, Above(0.0), Same;
        /// Discount γ.
        gamma: f64 = 0.99, OpenClosed(0.0, 1.0), Same;
        /// Polyak rate τ of the target networks.
        tau: f64 = 0.005, OpenClosed(0.0, 1.0), Same;
        /// Huber threshold κ of the quantile loss.
        kappa: f64 = 1.0, Above(0.0), Same;
        /// What Eq. 4 averages over per target (written only when not the default).
        loss_norm: LossNorm = LossNorm::Kept, Any, Same, skip = "LossNorm::is_default";
    }
}

section! {
    /// `truncation:` — how many of the pooled N_C·N_A target atoms a run drops (darl only; tqc
    /// drops C_min, n-darl none): f(U) between C_min and C_max, by `rule`.
    TruncationConfig in "truncation" {
        /// The drop function's scale: η in f(U) (both rules).
        eta: f64 = 100.0, FiniteAtLeast(0.0), MayDiffer;
        /// C_min, the fewest atoms dropped (tqc: the fixed count).
        c_min: i64 = 10, AtLeast(0.0), MayDiffer;
        /// C_max, the most atoms dropped (below n_critics·n_quantiles).
        c_max: i64 = 60, AtLeast(0.0), MayDiffer;
        /// The drop function (written only when it is not the default, so the resolved configs of
        /// runs made before the option existed read back unchanged).
        rule: DropRule = DropRule::LogDistance, Any, MayDiffer, skip = "DropRule::is_default";
    }
}

section! {
    /// `uncertainty:` — DARL's distance-aware estimator (Eq. 3): the random feature network
    /// (depth, spectral bound, power iterations), k of the k-NN distance, the calibration of U
    /// and the point (s', π(s') or s', a') it is queried at. Each packed member fits its own.
    UncertaintyConfig in "uncertainty" {
        /// l_H; must equal the KD-tree's compiled dimension.
        feature_dim: usize = FEATURE_DIM, Exactly(FEATURE_DIM as f64), MayDiffer;
        /// Which random feature network h is: darl's (the default) or the authors' (written only
        /// when it is not the default, so the resolved configs of runs made before the option
        /// existed read back unchanged).
        net: FeatureNetKind = FeatureNetKind::Darl, Any, MayDiffer, skip = "FeatureNetKind::is_default";
        /// Residual blocks D of the feature network (either kind).
        layers: usize = 2, AtLeast(1.0), MayDiffer;
        /// u: bound on each ‖W_d‖₂ (`net: darl` only; the authors' net has no spectral
        /// normalisation).
        spectral_bound: f64 = 0.9, Above(0.0), MayDiffer;
        /// Power iterations of the spectral normalisation (`net: darl` only).
        power_iters: usize = 50, AtLeast(1.0), MayDiffer;
        /// k of the k-th nearest neighbour.
        k: usize = 5, AtLeast(1.0), MayDiffer;
        /// How R_k becomes the calibrated U_c that the drop function f(U) sees (docs/DEVIATIONS.md).
        calibration: Calibration = Calibration::TwoPoint, Any, MayDiffer;
        /// R_0, the zero point of U_c: this quantile of leave-one-out R_k over dataset points.
        reference_quantile: f64 = 0.5, ClosedOpen(0.0, 1.0), MayDiffer;
        /// Dataset points whose leave-one-out R_k give R_0 (and R_ood's queries).
        reference_samples: usize = 10_000, AtLeast(2.0), MayDiffer;
        /// `two-point`: the out-of-distribution reference moves the sampled dataset actions by
        /// b·N(0, 1) with this b (as in Fig. 2), unclipped.
        ood_noise: f64 = 1.0, Any, MayDiffer;
        /// Where U is measured: `policy` = U(s', π(s')) (Algorithm 1, line 6), `target` = U at
        /// the smoothed target action a' whose atoms are truncated.
        query: QueryPoint = QueryPoint::Policy, Any, MayDiffer;
        /// Query R_k by the exact device k-NN (chunked matrix products) on CPU too, as CUDA
        /// always does, instead of the KD-tree (slower on CPU: results/bench-knn-cpu-*.json).
        device_knn: bool = false, Any, MayDiffer, skip = "is_false";
    }
}

section! {
    /// `iql:` — Implicit Q-learning's settings beyond the shared sections (`actor.hidden`/`lr` are
    /// the Gaussian actor's, `critic.hidden`/`lr`/`gamma`/`tau` the twin Q's and V's). Defaults:
    /// the IQL paper's MuJoCo settings, as CORL's `iql.py` ships them.
    IqlConfig in "iql" {
        /// τ of the expectile loss of V on min(Q'_1, Q'_2).
        expectile: f64 = 0.7, Open(0.0, 1.0), Same;
        /// β, the inverse temperature of the advantage weight exp(β·A).
        beta: f64 = 3.0, FiniteAtLeast(0.0), Same;
        /// The advantage weight's clip: min(exp(β·A), max_weight).
        max_weight: f64 = 100.0, Above(0.0), Same;
        /// V's learning rate.
        value_lr: f64 = 3e-4, Above(0.0), Same;
        /// The actor's learning rate follows a cosine from `actor.lr` to 0 over `train.steps`.
        cosine_actor_lr: bool = true, Any, Same;
        /// Rewards × 1000 / (max − min episode return of the dataset), the paper's MuJoCo rule.
        normalize_reward: bool = true, Any, Same;
        /// Lower clamp of the actor's state-independent log σ.
        log_std_min: f64 = -20.0, Any, Same;
        /// Upper clamp of the actor's state-independent log σ.
        log_std_max: f64 = 2.0, Any, Same;
    }
}

section! {
    /// `cql:` — Conservative Q-learning's settings beyond the shared sections (`actor.hidden`/`lr`
    /// are the tanh-Gaussian actor's and the entropy temperature's, `critic.*` the twin Q's).
    /// Defaults: CORL's MuJoCo configs (`configs/offline/cql/*`).
    CqlConfig in "cql" {
        /// α of the conservative term (its fixed weight; with `lagrange`, the scale of α′).
        alpha: f64 = 10.0, FiniteAtLeast(0.0), Same;
        /// Sampled actions per state and kind (uniform, π(·|s), π(·|s')).
        n_actions: i64 = 10, AtLeast(1.0), Same;
        /// Temperature of the logsumexp.
        temperature: f64 = 1.0, Above(0.0), Same;
        /// Subtract each sample's log density (uniform: log 0.5^|A|; policy: log π) inside the
        /// logsumexp, as CQL(H) with importance sampling does.
        importance_sample: bool = true, Any, Same;
        /// Tune α′ by dual gradient descent towards `target_action_gap` (the Lagrange variant).
        lagrange: bool = false, Any, Same;
        /// The Lagrange variant's target for the conservative gap (τ in the CQL paper).
        target_action_gap: f64 = -1.0, Any, Same;
        /// Learning rate of log α′ (Lagrange variant).
        alpha_prime_lr: f64 = 3e-4, Above(0.0), Same;
        /// Automatic entropy tuning towards −|A| (else α_SAC = `alpha_multiplier`).
        auto_entropy: bool = true, Any, Same;
        /// The SAC temperature's multiplier (its fixed value without `auto_entropy`).
        alpha_multiplier: f64 = 1.0, AtLeast(0.0), Same;
        /// Subtract α_SAC·log π(a'|s') in the TD target.
        backup_entropy: bool = false, Any, Same;
        /// Orthogonal init of the Q networks (gain √2, bias 0; last layer gain 0.01).
        orthogonal_init: bool = true, Any, Same;
        /// The actor's log σ = multiplier·raw + offset, then clamped to [−20, 2]: the multiplier.
        log_std_multiplier: f64 = 1.0, Any, Same;
        /// The offset of that log σ.
        log_std_offset: f64 = -1.0, Any, Same;
    }
}

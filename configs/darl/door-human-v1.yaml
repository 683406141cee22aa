# darl on door-human-v1 (Adroit, Table 4) — full budget; scale down with --steps.
algo: darl
task: door-human-v1
# dataset: resolved from the task name ($D4RL_DATASET_DIR or ~/.d4rl/datasets)
seed: 0
train: {steps: 1000000, batch_size: 256, eval_every: 5000, eval_episodes: 10}
actor: {hidden: [256, 256], lr: 0.0003, alpha: 2.5, policy_delay: 2, policy_noise: 0.2, noise_clip: 0.5}
critic: {n_critics: 5, n_quantiles: 25, hidden: [256, 256, 256], lr: 0.0003, gamma: 0.99, tau: 0.005, kappa: 1.0}
truncation: {eta: 100.0, c_min: 10, c_max: 60}
uncertainty: {feature_dim: 8, layers: 2, spectral_bound: 0.9, k: 5}

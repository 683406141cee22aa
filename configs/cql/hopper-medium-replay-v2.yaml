# cql on hopper-medium-replay-v2 — full budget (1M gradient steps); scale down with --steps.
algo: cql
task: hopper-medium-replay-v2
# dataset: resolved from the task name ($D4RL_DATASET_DIR or ~/.d4rl/datasets)
seed: 0
train: {steps: 1000000, batch_size: 256, eval_every: 5000, eval_episodes: 10}
actor: {hidden: [256, 256, 256], lr: 0.00003}
critic: {n_critics: 2, n_quantiles: 1, hidden: [256, 256, 256], lr: 0.0003, gamma: 0.99, tau: 0.005}
# CORL's MuJoCo CQL settings (docs/DEVIATIONS.md, "CQL").
cql: {alpha: 10.0, n_actions: 10, temperature: 1.0, importance_sample: true, lagrange: false, auto_entropy: true, backup_entropy: false, orthogonal_init: true}

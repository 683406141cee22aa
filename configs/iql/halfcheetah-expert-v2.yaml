# iql on halfcheetah-expert-v2 — full budget (1M gradient steps); scale down with --steps.
algo: iql
task: halfcheetah-expert-v2
# dataset: resolved from the task name ($D4RL_DATASET_DIR or ~/.d4rl/datasets)
seed: 0
train: {steps: 1000000, batch_size: 256, eval_every: 5000, eval_episodes: 10}
actor: {hidden: [256, 256], lr: 0.0003}
critic: {n_critics: 2, n_quantiles: 1, hidden: [256, 256], lr: 0.0003, gamma: 0.99, tau: 0.005}
# The IQL paper's MuJoCo settings (docs/DEVIATIONS.md, "IQL").
iql: {expectile: 0.7, beta: 3.0, max_weight: 100.0, value_lr: 0.0003, cosine_actor_lr: true, normalize_reward: true}

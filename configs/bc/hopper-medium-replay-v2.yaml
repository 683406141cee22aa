# bc on hopper-medium-replay-v2 — full budget (1M gradient steps); scale down with --steps.
algo: bc
task: hopper-medium-replay-v2
# dataset: resolved from the task name ($D4RL_DATASET_DIR or ~/.d4rl/datasets)
seed: 0
train: {steps: 1000000, batch_size: 256, eval_every: 5000, eval_episodes: 10}
actor: {hidden: [256, 256], lr: 0.0003, alpha: 2.5, policy_delay: 2, policy_noise: 0.2, noise_clip: 0.5}

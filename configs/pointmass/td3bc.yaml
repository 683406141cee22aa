# Tiny td3bc on darl's pure-Rust point mass (obs 3, act 2, 50-step episodes): smoke tests and sweeps.
algo: td3bc
task: darl/PointMass-v0
seed: 0
train: {steps: 2000, batch_size: 32, eval_every: 500, eval_episodes: 4, log_every: 50, checkpoint_every: 250}
actor: {hidden: [32, 32]}
critic: {n_critics: 2, n_quantiles: 1, hidden: [32, 32]}

# The generated datasets (D4RL's recipe and sizes), each with the exact `darl collect` settings
# that make it. `darl collect --recipe configs/datasets.yaml [--only NAME ...]` makes every
# missing set, reusing finished SAC runs (data/policies/<env>-sac-s<seed>) and resuming
# interrupted ones, and records them in results/datasets.json and results/datasets.md.
# Rerun it until every set exists. Defaults are `darl collect`'s: size 1M, seed 0, SAC budget
# 1M env steps, warm-up 10k, critic lr 3e-4, α₀ 1, an evaluation (5 episodes) every 5,000 steps.
# medium-replay = the SAC buffer up to the first evaluation reaching D4RL's medium score
# (hopper 44, halfcheetah 40, walker2d 62); medium = 1M rows of that policy.
sets:
  # Random: a uniform policy, 1M rows (about 2.5 min each here).
  - {name: hopper-random-gen-v2, task: hopper, level: random}
  - {name: halfcheetah-random-gen-v2, task: halfcheetah, level: random}
  - {name: walker2d-random-gen-v2, task: walker2d, level: random}
  # Hopper's SAC needs critic lr 1e-3 and seed 1 to reach medium within 100k env steps.
  - {name: hopper-medium-replay-gen-v2, task: hopper, level: medium-replay, seed: 1, steps: 100000, warmup: 5000, critic_lr: 0.001}
  - {name: halfcheetah-medium-replay-gen-v2, task: halfcheetah, level: medium-replay}
  - {name: walker2d-medium-replay-gen-v2, task: walker2d, level: medium-replay}
  # Medium: the same SAC runs (reused, not retrained), their medium policy rolled out.
  - {name: hopper-medium-gen-v2, task: hopper, level: medium, seed: 1, steps: 100000, warmup: 5000, critic_lr: 0.001}
  - {name: halfcheetah-medium-gen-v2, task: halfcheetah, level: medium}
  - {name: walker2d-medium-gen-v2, task: walker2d, level: medium}

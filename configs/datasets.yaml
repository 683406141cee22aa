# The generated datasets (D4RL's recipe and sizes), each with the exact `darl collect` settings
# that make it. `darl collect --recipe configs/datasets.yaml [--only NAME ...]` makes every
# missing set, reusing finished SAC runs (data/policies/<env>-sac-s<seed>) and resuming
# interrupted ones, and records them in results/datasets.json and results/datasets.md.
# Rerun it until every set exists. Defaults are `darl collect`'s: size 1M, seed 0, SAC budget
# 1M env steps, warm-up 10k, critic lr 3e-4, α₀ 1, an evaluation (5 episodes) every 5,000 steps.
# medium = 1M rows of the SAC snapshot near the first evaluation reaching D4RL's medium score
# (hopper 44, halfcheetah 40, walker2d 62) whose 50-episode evaluation is closest to it, kept
# only when the set's own score is within ±10 (else the next-closest snapshot); medium-replay =
# the SAC buffer up to that snapshot. expert = 1M rows of the same SAC run trained to its budget,
# its best snapshot (50 episodes) scoring ≥ 75; medium-expert = medium followed by expert.
sets:
  # Random: a uniform policy, 1M rows (about 2.5 min each here).
  - {name: hopper-random-gen-v2, task: hopper, level: random}
  - {name: halfcheetah-random-gen-v2, task: halfcheetah, level: random}
  - {name: walker2d-random-gen-v2, task: walker2d, level: random}
  # Medium: SAC until two evaluations past the medium score, the chosen snapshot rolled out.
  # Hopper's SAC needs critic lr 1e-3 and seed 1 to reach medium within 100k env steps.
  - {name: hopper-medium-gen-v2, task: hopper, level: medium, seed: 1, steps: 100000, warmup: 5000, critic_lr: 0.001}
  - {name: halfcheetah-medium-gen-v2, task: halfcheetah, level: medium}
  - {name: walker2d-medium-gen-v2, task: walker2d, level: medium}
  # Medium-replay: the same SAC runs' buffers (reused, not retrained), up to the medium policy.
  - {name: hopper-medium-replay-gen-v2, task: hopper, level: medium-replay, seed: 1, steps: 100000, warmup: 5000, critic_lr: 0.001}
  - {name: halfcheetah-medium-replay-gen-v2, task: halfcheetah, level: medium-replay}
  - {name: walker2d-medium-replay-gen-v2, task: walker2d, level: medium-replay}
  # Expert: the same SAC runs continued to 1M env steps (hopper's with its own settings).
  - {name: hopper-expert-gen-v2, task: hopper, level: expert, seed: 1, warmup: 5000, critic_lr: 0.001}
  - {name: halfcheetah-expert-gen-v2, task: halfcheetah, level: expert}
  - {name: walker2d-expert-gen-v2, task: walker2d, level: expert}
  # Medium-expert: the medium set's rows followed by the expert set's (2M rows).
  - {name: hopper-medium-expert-gen-v2, task: hopper, level: medium-expert, seed: 1, warmup: 5000, critic_lr: 0.001}
  - {name: halfcheetah-medium-expert-gen-v2, task: halfcheetah, level: medium-expert}
  - {name: walker2d-medium-expert-gen-v2, task: walker2d, level: medium-expert}

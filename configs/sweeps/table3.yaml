# Table 3: the 15 D4RL MuJoCo v2 tasks × 6 seeds, DARL and the baselines darl implements
# (TD3+BC, BC), each at the paper's full budget (1M steps; the per-task configs). Needs the D4RL
# files in ~/.d4rl/datasets (or $D4RL_DATASET_DIR). 270 runs; `--steps N` scales them down.
name: table3
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [darl, td3bc, bc]
    tasks: [hopper-random-v2, hopper-medium-v2, hopper-medium-replay-v2, hopper-medium-expert-v2, hopper-expert-v2, halfcheetah-random-v2, halfcheetah-medium-v2, halfcheetah-medium-replay-v2, halfcheetah-medium-expert-v2, halfcheetah-expert-v2, walker2d-random-v2, walker2d-medium-v2, walker2d-medium-replay-v2, walker2d-medium-expert-v2, walker2d-expert-v2]
    seeds: [0, 1, 2, 3, 4, 5]

# Fig. 3 on the generated sets: n-darl (no truncation), tqc (fixed C_min), darl (adaptive,
# defaults) and td3bc, 3 seeds, 50,000 gradient steps, on generated hopper medium-replay and
# hopper random (and halfcheetah random). 36 runs.
# Rerunning continues: finished runs are skipped, interrupted ones resume from their checkpoints.
name: fig3-gen
out: results/sweeps/fig3-gen
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [n-darl, tqc, darl, td3bc]
    tasks: [hopper-medium-replay-gen-v2, hopper-random-gen-v2, halfcheetah-random-gen-v2]
    seeds: [0, 1, 2]
    set: {train.steps: 50000, train.eval_every: 5000, train.checkpoint_every: 5000}

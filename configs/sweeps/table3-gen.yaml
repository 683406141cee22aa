# Table 3 on the generated sets (configs/datasets.yaml): hopper, halfcheetah, walker2d ×
# random, medium-replay, medium × darl (the adaptive defaults: two-point calibration, η = 100),
# td3bc, bc × 3 seeds, B = 100,000 gradient steps each (10 % of the paper's 1M), 81 runs, and the
# same three on expert and medium-expert (issue 58: Table 3's 15 rows; 54 runs, trained as those
# sets are made). Random and medium-replay come first in the grid's order; medium, expert and
# medium-expert after them. Matmuls in bf16 (AMX on
# this CPU; weights, Adam, targets, losses and k-NN in fp32): on results/bf16-gen's comparison
# bf16 learned the same as fp32 and a packed darl step ran 1.5x faster (docs/DEVIATIONS.md).
# Datasets: `darl collect --recipe configs/datasets.yaml`. `bash results/table3-gen/run.sh` runs
# it one run per core (`--pack 1 --threads 1 --jobs 2`; why: its comments), training the cells
# whose set exists while the missing sets are made. `--pack 3` would train each algorithm × task's
# 3 seeds as one model (darl, td3bc and bc cannot share one), but gains little on 2 CPU cores.
# Rerunning continues: finished runs are skipped, interrupted ones resume from their checkpoints.
# The third group is the baselines of issue 59, IQL and CQL (their papers' MuJoCo settings), on the
# rows darl's cells sit in, in the same precision; a CQL step costs ~20x an IQL step (results/bench-offline.md).
name: table3-gen
out: results/sweeps/table3-gen
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [darl, td3bc, bc]
    tasks: [hopper-random-gen-v2, halfcheetah-random-gen-v2, walker2d-random-gen-v2,
            hopper-medium-replay-gen-v2, halfcheetah-medium-replay-gen-v2, walker2d-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    set: {train.steps: 100000, train.eval_every: 5000, train.checkpoint_every: 5000, train.precision: bf16}
  - config: configs/{algo}/{task}.yaml
    algos: [darl, td3bc, bc]
    tasks: [hopper-medium-gen-v2, halfcheetah-medium-gen-v2, walker2d-medium-gen-v2,
            hopper-expert-gen-v2, halfcheetah-expert-gen-v2, walker2d-expert-gen-v2,
            hopper-medium-expert-gen-v2, halfcheetah-medium-expert-gen-v2, walker2d-medium-expert-gen-v2]
    seeds: [0, 1, 2]
    set: {train.steps: 100000, train.eval_every: 5000, train.checkpoint_every: 5000, train.precision: bf16}
  - config: configs/{algo}/{task}.yaml
    algos: [iql, cql]
    tasks: [hopper-random-gen-v2, halfcheetah-random-gen-v2, walker2d-random-gen-v2,
            hopper-medium-replay-gen-v2, halfcheetah-medium-replay-gen-v2, walker2d-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    set: {train.steps: 100000, train.eval_every: 5000, train.checkpoint_every: 5000, train.precision: bf16}

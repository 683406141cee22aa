# Attribution of darl's gain (issue 37) on the generated sets (configs/datasets.yaml), B = 100,000
# gradient steps, 3 seeds, all in fp32: the four cells where table3-gen's darl beats td3bc
# (hopper random, halfcheetah random, hopper medium-replay, walker2d medium-replay) x
#   - tqc-matched: a fixed truncation C equal to the rounded mean drop count of that cell's
#     table3-gen darl runs (results/table3-gen/drops.csv, second half of training, mean over the
#     three seeds): hopper random 26.02 -> 26, halfcheetah random 24.35 -> 24, hopper medium-replay
#     22.44 -> 22, walker2d medium-replay 26.72 -> 27. Same average pessimism, no adaptivity.
#   - darl-authors-s: the authors' truncation rule and loss at darl's sizes (below).
#   - tqc: TQC's fixed C = 10 (= darl's C_min).
#   - darl, td3bc: table3-gen's cells rerun in fp32 (table3-gen ran in bf16, which is emulated and
#     ~20x slower on a CPU without AMX / AVX512-BF16; every column of one table uses one precision),
#     on this machine's sets (SAC-made sets differ across CPU families: compare content hashes).
# Order: tqc-matched first (every partial table already answers "adaptivity vs the same average
# pessimism"), then darl / td3bc, then darl-authors-s, then tqc. Rerunning continues: finished runs are skipped,
# interrupted ones resume from their checkpoints. `bash results/attribution-gen/run.sh`.
name: attribution-gen
out: results/sweeps/attribution-gen
groups:
  - config: configs/tqc/{task}.yaml
    algos: [tqc]
    tasks: [hopper-random-gen-v2]
    seeds: [0, 1, 2]
    label: tqc-matched
    set: {truncation.c_min: 26, truncation.c_max: 26, train.steps: 100000, train.eval_every: 5000,
          train.checkpoint_every: 5000, train.precision: fp32}
  - config: configs/tqc/{task}.yaml
    algos: [tqc]
    tasks: [halfcheetah-random-gen-v2]
    seeds: [0, 1, 2]
    label: tqc-matched
    set: {truncation.c_min: 24, truncation.c_max: 24, train.steps: 100000, train.eval_every: 5000,
          train.checkpoint_every: 5000, train.precision: fp32}
  - config: configs/tqc/{task}.yaml
    algos: [tqc]
    tasks: [hopper-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    label: tqc-matched
    set: {truncation.c_min: 22, truncation.c_max: 22, train.steps: 100000, train.eval_every: 5000,
          train.checkpoint_every: 5000, train.precision: fp32}
  - config: configs/tqc/{task}.yaml
    algos: [tqc]
    tasks: [walker2d-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    label: tqc-matched
    set: {truncation.c_min: 27, truncation.c_max: 27, train.steps: 100000, train.eval_every: 5000,
          train.checkpoint_every: 5000, train.precision: fp32}
  - config: configs/{algo}/{task}.yaml
    algos: [darl, td3bc]
    tasks: [hopper-random-gen-v2, halfcheetah-random-gen-v2, hopper-medium-replay-gen-v2,
            walker2d-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    set: {train.steps: 100000, train.eval_every: 5000, train.checkpoint_every: 5000, train.precision: fp32}
  # DARL as its authors' code runs it, at darl's sizes (the darl-authors-s preset: linear-distance
  # rule at eta = AUTHORS_ETA in src/config/mod.rs, 5 x 256 critics, 25-75 of 125 atoms dropped, k = 1,
  # loss over all pooled atoms, no target noise, U at pi_target(s')).
  - algos: [darl-authors-s]
    tasks: [hopper-random-gen-v2, halfcheetah-random-gen-v2, hopper-medium-replay-gen-v2,
            walker2d-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    set: {train.steps: 100000, train.eval_every: 5000, train.checkpoint_every: 5000, train.precision: fp32}
  - config: configs/{algo}/{task}.yaml
    algos: [tqc]
    tasks: [hopper-random-gen-v2, halfcheetah-random-gen-v2, hopper-medium-replay-gen-v2,
            walker2d-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    set: {train.steps: 100000, train.eval_every: 5000, train.checkpoint_every: 5000, train.precision: fp32}

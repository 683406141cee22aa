# The packed smoke sweep: darl and td3bc on the point mass, seeds 0 and 1, 600 steps each, on a
# 3,000-row dataset this sweep generates itself. With `--pack 2` each algorithm's two seeds
# train as one model in one process (one Slurm array task). Used by the tests (`make test`,
# `make test-slurm`).
name: smoke-packed
prepare:
  - [collect, --task, darl/PointMass-v0, --level, random, --size, "3000", --seed, "1", --out, "{out}/data/pointmass-random.hdf5"]
groups:
  - config: configs/pointmass/{algo}.yaml
    algos: [darl, td3bc]
    tasks: [darl/PointMass-v0]
    seeds: [0, 1]
    set: {dataset: "{out}/data/pointmass-random.hdf5", train.steps: 600, train.eval_every: 300, train.checkpoint_every: 300}

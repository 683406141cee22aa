# Three tiny runs (darl, td3bc, bc on the point mass, 2,000 steps each) on a 3,000-row dataset
# this sweep generates itself: finishes in well under a minute on 2 cores. Used by the tests
# (`make test` locally, `make test-slurm` on a one-node Slurm cluster).
name: smoke
prepare:
  - [collect, --task, darl/PointMass-v0, --level, random, --size, "3000", --seed, "1", --out, "{out}/data/pointmass-random.hdf5"]
groups:
  - config: configs/pointmass/{algo}.yaml
    algos: [darl, td3bc, bc]
    tasks: [darl/PointMass-v0]
    seeds: [0]
    set: {dataset: "{out}/data/pointmass-random.hdf5"}

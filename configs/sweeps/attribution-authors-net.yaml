# Issue 37, the authors' feature net: darl-authors-s (the authors' linear rule, loss and targets at
# darl's sizes) with their random ResNet feature net as well (`uncertainty.net: authors`, 6 dims,
# no spectral normalisation), so d is measured as their code measures it. eta = 30: on generated
# hopper medium-replay it puts 34 % of a trained policy's (s', pi(s')) strictly between C_min and
# C_max (eta = 20: 74 %, eta = 50: 9.5 %), the share nearest the 5-95 % band's middle, by the
# rule that chose AUTHORS_ETA = 3 for darl's feature net (results/attribution-gen/distances/,
# docs/DEVIATIONS.md "eta for the linear rule"). B = 100,000, 3 seeds, fp32, the four rows of
# results/attribution-gen; compared there with `bash results/attribution-authors-net/run.sh`.
# Rerunning continues: finished runs are skipped, interrupted ones resume from their checkpoints.
name: attribution-authors-net
out: results/sweeps/attribution-authors-net
groups:
  - algos: [darl-authors-s]
    tasks: [walker2d-medium-replay-gen-v2, hopper-medium-replay-gen-v2, hopper-random-gen-v2,
            halfcheetah-random-gen-v2]
    seeds: [0, 1, 2]
    label: darl-authors-net
    set: {uncertainty.net: authors, truncation.eta: 30.0, train.steps: 100000, train.eval_every: 5000,
          train.checkpoint_every: 5000, train.precision: fp32}

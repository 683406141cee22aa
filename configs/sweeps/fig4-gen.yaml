# Fig. 4 on the generated sets: η ∈ {1, 10, 100, 1000} with darl's default calibration
# (two-point, U at (s', π(s'))), 3 seeds, 50,000 gradient steps, on generated hopper
# medium-replay and hopper random (and halfcheetah random). 36 runs labelled darl-eta<η>.
# Datasets: `darl collect --recipe configs/datasets.yaml` (or the commands in results/fig4-gen/run.sh).
# Rerunning continues: finished runs are skipped, interrupted ones resume from their checkpoints.
name: fig4-gen
out: results/sweeps/fig4-gen
# η = 100 is darl's default: those 9 runs are fig3-gen's darl runs (same resolved config apart
# from the label), copied from there once they have finished instead of trained again.
reuse: [results/sweeps/fig3-gen]
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [darl]
    tasks: [hopper-medium-replay-gen-v2, hopper-random-gen-v2, halfcheetah-random-gen-v2]
    seeds: [0, 1, 2]
    axes: {truncation.eta: [1, 10, 100, 1000]}
    set: {train.steps: 50000, train.eval_every: 5000, train.checkpoint_every: 5000}

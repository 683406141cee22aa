# fp32 vs bf16 matmuls (train.precision, issue 14): darl with its defaults on generated hopper
# medium-replay, 3 seeds, 50,000 gradient steps, bf16. Its fp32 twins are fig3-gen's darl cells
# (same config, seeds and budget); results/bf16-gen/run.sh puts both into one table and plot.
# Rerunning continues: finished runs are skipped, interrupted ones resume from their checkpoints.
name: bf16-gen
out: results/sweeps/bf16-gen
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [darl]
    tasks: [hopper-medium-replay-gen-v2]
    seeds: [0, 1, 2]
    label: darl-bf16
    set: {train.steps: 50000, train.eval_every: 5000, train.checkpoint_every: 5000, train.precision: bf16}

# Fig. 4: η ∈ {1, 10, 100, 1000} on halfcheetah-medium and hopper-medium-replay, 5 seeds
# (the paper's "mean and standard deviation over five seeds"). 40 runs, labelled darl-eta<η>.
name: fig4
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [darl]
    tasks: [halfcheetah-medium-v2, hopper-medium-replay-v2]
    seeds: [0, 1, 2, 3, 4]
    axes: {truncation.eta: [1, 10, 100, 1000]}

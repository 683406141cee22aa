# Fig. 3 (ablation, % difference to N-DARL): N-DARL (no truncation), TQC-style fixed
# truncation (darl's reading of "N-DARL w/ adaptive critics" is not possible without the
# paper's code: see docs/DEVIATIONS.md), and DARL, on the 15 MuJoCo tasks × 5 seeds. 225 runs.
name: fig3
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [n-darl, tqc, darl]
    tasks: [hopper-random-v2, hopper-medium-v2, hopper-medium-replay-v2, hopper-medium-expert-v2, hopper-expert-v2, halfcheetah-random-v2, halfcheetah-medium-v2, halfcheetah-medium-replay-v2, halfcheetah-medium-expert-v2, halfcheetah-expert-v2, walker2d-random-v2, walker2d-medium-v2, walker2d-medium-replay-v2, walker2d-medium-expert-v2, walker2d-expert-v2]
    seeds: [0, 1, 2, 3, 4]

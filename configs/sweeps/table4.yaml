# Table 4: Adroit human/cloned (v1) × 6 seeds, DARL and BC at full budget. 96 runs.
name: table4
groups:
  - config: configs/{algo}/{task}.yaml
    algos: [darl, bc]
    tasks: [pen-human-v1, hammer-human-v1, door-human-v1, relocate-human-v1, pen-cloned-v1, hammer-cloned-v1, door-cloned-v1, relocate-cloned-v1]
    seeds: [0, 1, 2, 3, 4, 5]

#!/usr/bin/env bash
# darl-authors-s with the authors' feature net (issue 37; configs/sweeps/attribution-authors-net.yaml):
# the four rows of results/attribution-gen, B = 100,000, 3 seeds, fp32, one thread a run, two at
# a time. Rerunning continues where it stopped (finished runs are skipped, interrupted ones resume).
# The tables lay the new column beside attribution-gen's five (each row's runs train on one file:
# `darl table` refuses a cell or a row that mixes dataset contents).
set -euo pipefail
cd "$(dirname "$0")/../.."
B=${DARL:-target/release/darl}
SWEEP=configs/sweeps/attribution-authors-net.yaml
$B collect --recipe configs/datasets.yaml --only hopper-random-gen-v2 --only halfcheetah-random-gen-v2 \
  --only hopper-medium-replay-gen-v2 --only walker2d-medium-replay-gen-v2 --threads 1
$B sweep $SWEEP --pack 1 --threads 1 --jobs 2
$B sweep status $SWEEP
A=results/sweeps/attribution-gen
S=results/sweeps/attribution-authors-net
O=results/attribution-authors-net
$B table $A $S --out $O/table.md
$B table $A $S --format csv --out $O/table.csv
$B table $A $S --compare darl-authors-net --out $O/compare.md   # the new column against each other
$B plot $S --out $O
$B plot $S --drops --out $O   # also writes $O/drops.csv

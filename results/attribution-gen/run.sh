#!/usr/bin/env bash
# Attribution of darl's gain (issue 37; configs/sweeps/attribution-gen.yaml): on hopper random,
# halfcheetah random, hopper medium-replay and walker2d medium-replay, B = 100,000, 3 seeds, fp32:
# tqc-matched (a fixed C equal to the cell's mean darl drop count), darl, td3bc and tqc (C = 10).
# Rerunning continues where it stopped (finished runs are skipped, interrupted ones resume).
# Runs one at a time per core (--pack 1 --threads 1; why: results/table3-gen/run.sh). Every column
# of a row trains on this machine's file of the set (the medium-replay sets are made through SAC
# and differ across CPU families): the table refuses a cell that mixes dataset contents.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=${DARL:-target/release/darl}
SWEEP=configs/sweeps/attribution-gen.yaml
$B collect --recipe configs/datasets.yaml --only hopper-random-gen-v2 --only halfcheetah-random-gen-v2 \
  --only hopper-medium-replay-gen-v2 --only walker2d-medium-replay-gen-v2 --threads 1
$B sweep $SWEEP --pack 1 --threads 1 --jobs 2
$B sweep status $SWEEP
S=results/sweeps/attribution-gen
$B table $S --out results/attribution-gen/table.md
$B table $S --format csv --out results/attribution-gen/table.csv
$B table $S --compare darl --out results/attribution-gen/compare.md   # each column against darl
$B plot $S --out results/attribution-gen
$B plot $S --drops --out results/attribution-gen   # also writes results/attribution-gen/drops.csv

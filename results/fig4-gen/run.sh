#!/usr/bin/env bash
# Fig. 4 on the generated sets (configs/sweeps/fig4-gen.yaml): darl with η ∈ {1, 10, 100, 1000}
# × 3 seeds, 50,000 gradient steps. Rerunning continues where it stopped.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --only hopper-medium-replay-gen-v2 --only hopper-random-gen-v2 \
  --only halfcheetah-random-gen-v2
for task in hopper-medium-replay-gen-v2 hopper-random-gen-v2 halfcheetah-random-gen-v2; do
  for s in 0 1 2; do
    for eta in 100 10 1000 1; do
      $B sweep configs/sweeps/fig4-gen.yaml --only "darl-eta$eta-$task-s$s" --threads 1
    done
  done
done
S=results/sweeps/fig4-gen
$B table $S --out results/fig4-gen/table.md
$B table $S --format csv --out results/fig4-gen/table.csv
$B plot $S --out results/fig4-gen
$B plot $S --drops --out results/fig4-gen   # also writes results/fig4-gen/drops.csv

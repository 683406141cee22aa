#!/usr/bin/env bash
# Fig. 4 on the generated sets (configs/sweeps/fig4-gen.yaml): darl with η ∈ {1, 10, 100, 1000}
# × 3 seeds, 50,000 gradient steps. Rerunning continues where it stopped.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --only hopper-medium-replay-gen-v2 --only hopper-random-gen-v2 \
  --only halfcheetah-random-gen-v2
# Packed: a task's 12 runs (4 η × 3 seeds) train as two models of 6, two processes at a time.
$B sweep configs/sweeps/fig4-gen.yaml --pack 6 --threads 1 --jobs 2
S=results/sweeps/fig4-gen
$B table $S --out results/fig4-gen/table.md
$B table $S --format csv --out results/fig4-gen/table.csv
$B plot $S --out results/fig4-gen
$B plot $S --drops --out results/fig4-gen   # also writes results/fig4-gen/drops.csv

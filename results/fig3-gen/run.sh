#!/usr/bin/env bash
# Fig. 3 on the generated sets (configs/sweeps/fig3-gen.yaml): n-darl, tqc, darl, td3bc × 3 seeds,
# 50,000 gradient steps. Rerunning continues where it stopped (finished runs are skipped,
# interrupted ones resume). One run at a time, one libtorch thread each, here in the order the
# table fills fastest (seed 0 of every algorithm on hopper medium-replay first).
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --only hopper-medium-replay-gen-v2 --only hopper-random-gen-v2 \
  --only halfcheetah-random-gen-v2
for task in hopper-medium-replay-gen-v2 hopper-random-gen-v2 halfcheetah-random-gen-v2; do
  for s in 0 1 2; do
    for a in darl tqc td3bc n-darl; do
      $B sweep configs/sweeps/fig3-gen.yaml --only "$a-$task-s$s" --threads 1
    done
  done
done
S=results/sweeps/fig3-gen
$B table $S --out results/fig3-gen/table.md
$B table $S --format csv --out results/fig3-gen/table.csv
$B plot $S --out results/fig3-gen
$B plot $S --drops --out results/fig3-gen
$B plot $S --ablation n-darl --out results/fig3-gen

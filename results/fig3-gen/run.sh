#!/usr/bin/env bash
# Fig. 3 on the generated sets (configs/sweeps/fig3-gen.yaml): n-darl, tqc, darl, td3bc × 3 seeds,
# 50,000 gradient steps. Rerunning continues where it stopped (finished runs are skipped,
# interrupted ones resume). Packed: up to 6 compatible runs (n-darl, tqc, darl of one task and
# start step) train as one model per process, two processes at a time, one libtorch thread each;
# hopper medium-replay first (its seed-0 cells and td3bc were run one at a time before packing).
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --only hopper-medium-replay-gen-v2 --only hopper-random-gen-v2 \
  --only halfcheetah-random-gen-v2
$B sweep configs/sweeps/fig3-gen.yaml --only '*-hopper-medium-replay-*' --pack 6 --threads 1 --jobs 2
$B sweep configs/sweeps/fig3-gen.yaml --pack 6 --threads 1 --jobs 2
S=results/sweeps/fig3-gen
$B table $S --out results/fig3-gen/table.md
$B table $S --format csv --out results/fig3-gen/table.csv
$B plot $S --out results/fig3-gen
$B plot $S --drops --out results/fig3-gen
$B plot $S --ablation n-darl --out results/fig3-gen
$B readme    # the README blocks that quote table.csv

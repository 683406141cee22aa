#!/usr/bin/env bash
# fp32 vs bf16 matmuls (train.precision) for darl at its defaults on generated hopper
# medium-replay: 3 seeds, 50,000 gradient steps, same configs and seeds; the fp32 runs are
# fig3-gen's darl cells. Rerunning continues where it stopped.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --only hopper-medium-replay-gen-v2
$B sweep configs/sweeps/bf16-gen.yaml --pack 3 --threads 1
$B sweep configs/sweeps/fig3-gen.yaml --only 'darl-hopper-medium-replay-*' --pack 3 --threads 1
# One directory holding both sets of runs (links), so one table and one plot show them.
C=results/sweeps/bf16-gen/compare
rm -rf "$C" && mkdir -p "$C"
for s in 0 1 2; do
  ln -s "../../fig3-gen/runs/darl-hopper-medium-replay-gen-v2-s$s" "$C/"
  ln -s "../runs/darl-bf16-hopper-medium-replay-gen-v2-s$s" "$C/"
done
$B table $C --out results/bf16-gen/table.md
$B table $C --format csv --out results/bf16-gen/table.csv
$B plot $C --out results/bf16-gen

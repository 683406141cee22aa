#!/usr/bin/env bash
# Fig. 4 on the generated sets (configs/sweeps/fig4-gen.yaml): darl with η ∈ {1, 10, 100, 1000}
# × 3 seeds, 50,000 gradient steps. Rerunning continues where it stopped.
# Runs one at a time per core (--pack 1 --jobs 2 --threads 1): on this 2-core CPU in fp32 a
# packed run gains almost nothing per member (tqc, one thread: 35.9 / 35.5 / 33.6 member-steps/s
# at 1 / 3 / 6 members, `darl bench --case tqc --members S --threads 1`, 2026-12-15) but takes
# S times longer to finish, and a run that has not finished when a session's machine goes is lost.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --only hopper-medium-replay-gen-v2 --only hopper-random-gen-v2 \
  --only halfcheetah-random-gen-v2
$B sweep configs/sweeps/fig4-gen.yaml --pack 1 --threads 1 --jobs 2
S=results/sweeps/fig4-gen
$B table $S --out results/fig4-gen/table.md
$B table $S --format csv --out results/fig4-gen/table.csv
$B table $S --compare darl-eta100 --out results/fig4-gen/compare.md   # each eta against the default (eta = 100)
# tqc (fixed truncation, fig3-gen's runs: same budget, seeds and sets) against each eta
$B table $S results/sweeps/fig3-gen/runs/tqc-* --compare tqc --out results/fig4-gen/vs-tqc.md
$B plot $S --out results/fig4-gen
$B plot $S --drops --out results/fig4-gen   # also writes results/fig4-gen/drops.csv

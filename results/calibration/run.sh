#!/usr/bin/env bash
# The calibration evidence of docs/DEVIATIONS.md ("Calibrating U for the drop function"):
# drop counts under each calibration × η for a trained policy, on generated hopper medium-replay
# and hopper random (datasets: darl collect --recipe configs/datasets.yaml --only NAME).
# Measured here: darl 5,000 steps (~4 min) and tqc 10,000 steps (~8 min) on one thread, then
# `darl calibrate` (~20 s each).
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
T=$(mktemp -d)
sed -e 's/^train: {steps: 1000000,/train: {threads: 1, steps: 1000000,/' -e 's/eta: 100.0/eta: 10.0/' \
  configs/darl/hopper-medium-replay-gen-v2.yaml > "$T/darl-hmr.yaml"
$B train --config "$T/darl-hmr.yaml" --out "$T/darl-hmr" --steps 5000 --eval-every 5000 --checkpoint-every 5000
$B calibrate --checkpoint "$T/darl-hmr" --samples 10000 --out results/calibration/hopper-medium-replay-gen-v2-darl-eta10-step5000.csv
sed -e 's/^train: {steps: 1000000,/train: {threads: 1, steps: 1000000,/' configs/tqc/hopper-random-gen-v2.yaml > "$T/tqc-hr.yaml"
$B train --config "$T/tqc-hr.yaml" --out "$T/tqc-hr" --steps 10000 --eval-every 5000 --checkpoint-every 5000
$B calibrate --checkpoint "$T/tqc-hr" --samples 10000 --out results/calibration/hopper-random-gen-v2-tqc-step10000.csv

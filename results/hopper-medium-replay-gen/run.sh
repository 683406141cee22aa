#!/usr/bin/env bash
# The darl / n-darl / td3bc / bc comparison of results/hopper-medium-replay-gen/, as it was run:
# 3 seeds, one budget for all (10,000 gradient steps, evaluation of 10 episodes every 1,000).
# Dataset: `darl collect --task hopper --level medium-replay --seed 1 --steps 100000 --eval-every 5000 --warmup 5000 --critic-lr 0.001` (SAC reached the medium level at 70k env steps; 70,000 transitions).
set -euo pipefail
cd "$(dirname "$0")/../.."
STEPS=${STEPS:-10000}
for seed in 0 1 2; do
  for algo in darl n-darl td3bc bc; do
    target/release/darl train --config configs/$algo/hopper-medium-replay-gen-v2.yaml --steps "$STEPS" \
      --eval-every 1000 --seed $seed --out results/hopper-medium-replay-gen/runs/$algo-s$seed
  done
done
target/release/darl table results/hopper-medium-replay-gen/runs --paper --out results/hopper-medium-replay-gen/table.md
target/release/darl plot results/hopper-medium-replay-gen/runs --out results/hopper-medium-replay-gen

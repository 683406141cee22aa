#!/usr/bin/env bash
# The darl / n-darl / td3bc / bc comparison of results/hopper-random-gen/, as it was run:
# 3 seeds, one budget for all (10,000 gradient steps, evaluation of 10 episodes every 1,000).
# Dataset: `darl collect --task hopper --level random --size 1000000 --seed 0` (made by make run).
set -euo pipefail
cd "$(dirname "$0")/../.."
STEPS=${STEPS:-10000}
for seed in 0 1 2; do
  for algo in darl n-darl td3bc bc; do
    target/release/darl train --config configs/$algo/hopper-random-gen-v2.yaml --steps "$STEPS" \
      --eval-every 1000 --seed $seed --out results/hopper-random-gen/runs/$algo-s$seed
  done
done
target/release/darl table results/hopper-random-gen/runs --paper --out results/hopper-random-gen/table.md
target/release/darl plot results/hopper-random-gen/runs --out results/hopper-random-gen

#!/usr/bin/env bash
# Makes the recipe's SAC sets one at a time on one core (medium, medium-replay, expert,
# medium-expert for hopper, halfcheetah and walker2d), each in its own `darl collect --recipe`
# call so one refusal does not stop the rest. Rerunning continues: made sets are found, SAC runs
# resume from their last checkpoint (data/policies/<env>-sac-s<seed>/), candidate evaluations are
# reused. Usage: nohup bash scripts/sac-sets.sh [BINARY] > sac-sets.log 2>&1 &
set -u
cd "$(dirname "$0")/.."
B=${1:-target/release/darl}
for s in hopper-medium-gen-v2 halfcheetah-medium-gen-v2 walker2d-medium-gen-v2 \
         hopper-medium-replay-gen-v2 halfcheetah-medium-replay-gen-v2 walker2d-medium-replay-gen-v2 \
         hopper-expert-gen-v2 halfcheetah-expert-gen-v2 walker2d-expert-gen-v2 \
         hopper-medium-expert-gen-v2 halfcheetah-medium-expert-gen-v2 walker2d-medium-expert-gen-v2; do
  echo "=== $(date -u +%FT%TZ) $s"
  OMP_NUM_THREADS=1 "$B" collect --recipe configs/datasets.yaml --only "$s" --threads 1 || echo "=== FAILED $s"
done
echo "=== done $(date -u +%FT%TZ)"

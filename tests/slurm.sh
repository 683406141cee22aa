#!/usr/bin/env bash
# `make test-slurm`: the smoke sweep on a real one-node Slurm cluster on localhost (started by
# scripts/slurm-localhost.sh): submit with --launcher slurm, wait (bounded), check the
# aggregated table and that a resubmission submits nothing.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
darl="$root/target/release/darl"
"$root/scripts/slurm-localhost.sh"
out=$(mktemp -d /tmp/darl-slurm-test.XXXXXX)
trap 'rm -rf "$out"' EXIT
t0=$(date +%s)
"$darl" sweep "$root/configs/sweeps/smoke.yaml" --out "$out" --launcher slurm --cpus-per-task 1 --time 00:10:00
# Outputs are captured before they are searched: `darl … | grep -q` can close the pipe while
# darl still prints, and under pipefail that reads as a failure.
status() { "$darl" sweep status "$root/configs/sweeps/smoke.yaml" --out "$out"; }
for _ in $(seq 300); do
  st=$(status)
  if grep -q "^3 of 3 runs done" <<<"$st"; then break; fi
  if grep -q "failed" <<<"$st"; then
    echo "test-slurm: a run failed"; cat "$out"/logs/*.log; exit 1
  fi
  sleep 1
done
st=$(status)
echo "$st"
grep -q "^3 of 3 runs done" <<<"$st" || { echo "test-slurm: the sweep did not finish in 300 s"; squeue; exit 1; }
table=$("$darl" table "$out" --format csv)
echo "$table"
for a in darl td3bc bc; do head -1 <<<"$table" | grep -q "$a" || { echo "test-slurm: no $a column"; exit 1; }; done
grep -q "darl/PointMass-v0" <<<"$table" || { echo "test-slurm: no task row"; exit 1; }
again=$("$darl" sweep "$root/configs/sweeps/smoke.yaml" --out "$out" --launcher slurm)
grep -q "nothing to submit" <<<"$again" || { echo "test-slurm: a finished sweep was resubmitted: $again"; exit 1; }
echo "test-slurm: ok ($(( $(date +%s) - t0 )) s)"

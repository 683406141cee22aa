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
# Waits (300 s at most) until sweep FILE in OUT reports "N of N runs done"; fails on a failed run.
# Outputs are captured before they are searched: `darl … | grep -q` can close the pipe while
# darl still prints, and under pipefail that reads as a failure.
wait_done() {
  local file=$1 dir=$2 n=$3 st
  for _ in $(seq 300); do
    st=$("$darl" sweep status "$file" --out "$dir")
    if grep -q "^$n of $n runs done" <<<"$st"; then break; fi
    if grep -q "failed" <<<"$st"; then
      echo "test-slurm: a run failed"; cat "$dir"/logs/*.log; exit 1
    fi
    sleep 1
  done
  st=$("$darl" sweep status "$file" --out "$dir")
  echo "$st"
  grep -q "^$n of $n runs done" <<<"$st" || { echo "test-slurm: $file did not finish in 300 s"; squeue; exit 1; }
}
wait_done "$root/configs/sweeps/smoke.yaml" "$out" 3
table=$("$darl" table "$out" --format csv)
echo "$table"
for a in darl td3bc bc; do head -1 <<<"$table" | grep -q "$a" || { echo "test-slurm: no $a column"; exit 1; }; done
grep -q "darl/PointMass-v0" <<<"$table" || { echo "test-slurm: no task row"; exit 1; }
again=$("$darl" sweep "$root/configs/sweeps/smoke.yaml" --out "$out" --launcher slurm)
grep -q "nothing to submit" <<<"$again" || { echo "test-slurm: a finished sweep was resubmitted: $again"; exit 1; }
echo "test-slurm: single runs ok ($(( $(date +%s) - t0 )) s)"

# Packed: the two seeds of each algorithm share one array task (2 tasks for 4 runs).
pk="$out/packed"
sub=$("$darl" sweep "$root/configs/sweeps/smoke-packed.yaml" --out "$pk" --launcher slurm --pack 2 --cpus-per-task 1 --time 00:10:00)
echo "$sub"
grep -q "4 runs in 2 array tasks" <<<"$sub" || { echo "test-slurm: the packed sweep was not submitted as 2 tasks"; exit 1; }
wait_done "$root/configs/sweeps/smoke-packed.yaml" "$pk" 4
log=$(cat "$pk"/logs/darl-darl_PointMass-v0-s0.log)
grep -q "s0,1" <<<"$log" || { echo "test-slurm: darl s0 and s1 did not train in one process: $log"; exit 1; }
echo "test-slurm: packed ok ($(( $(date +%s) - t0 )) s)"

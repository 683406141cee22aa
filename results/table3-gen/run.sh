#!/usr/bin/env bash
# Table 3 on the generated sets, B = 100,000 gradient steps (configs/sweeps/table3-gen.yaml).
# Resumable: rerun it until `darl sweep status` says 171 of 171 done; the table grows as runs finish.
# (135 darl / td3bc / bc runs on the 15 sets, and issue 59's 36 iql / cql runs on the random and
# medium-replay sets. The iql cells of the random rows were made with
#   darl sweep configs/sweeps/table3-gen.yaml --only 'iql-*-random-gen-v2-*' --pack 1 --threads 1 --jobs 1
# about 11-15 min a run in bf16 on one thread; a cql run is about 2 h.)
# Runs one at a time per core (--pack 1 --threads 1): on this 2-core CPU a packed run gains
# little per member (bf16, 2 threads: 1.17x at 4 members, results/bench-packing.md; fp32 tqc,
# one thread: 35.9 / 35.5 / 33.6 member-steps/s at 1 / 3 / 6 members, `darl bench --case tqc
# --members S --threads 1`, 2026-12-15) but takes S times longer to finish, and a run that has
# not finished when a session's machine goes is lost.
# While datasets are missing, one core makes them (SAC; walker2d medium-replay alone took
# 45–76 min here) and the other trains the cells whose set exists, in the grid's order; once every
# set exists both cores train. A set appears only when complete (collect writes it atomically).
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
SWEEP=configs/sweeps/table3-gen.yaml
TASKS="hopper-random halfcheetah-random walker2d-random hopper-medium-replay halfcheetah-medium-replay
       walker2d-medium-replay hopper-medium halfcheetah-medium walker2d-medium
       hopper-expert halfcheetah-expert walker2d-expert
       hopper-medium-expert halfcheetah-medium-expert walker2d-medium-expert"
missing() { for t in $TASKS; do [ -f "data/$t-gen-v2.hdf5" ] || echo "$t"; done; }
if [ -n "$(missing)" ]; then
  $B collect --recipe configs/datasets.yaml --threads 1 &   # the 15 sets (skips existing ones; SAC to expert is hours a task)
  COLLECT=$!
  while kill -0 $COLLECT 2>/dev/null; do
    only=()
    for t in $TASKS; do [ -f "data/$t-gen-v2.hdf5" ] && only+=(--only "*-$t-gen-v2-*"); done
    if [ ${#only[@]} -gt 0 ]; then
      # Trains every not-yet-finished cell of the sets that exist, then returns.
      $B sweep $SWEEP "${only[@]}" --pack 1 --threads 1 --jobs 1
    fi
    [ -z "$(missing)" ] && break
    sleep 60
  done
  wait $COLLECT
fi
$B sweep $SWEEP --pack 1 --threads 1 --jobs 2
$B sweep status $SWEEP
# --mixed: walker2d random and halfcheetah medium-replay were regenerated on a new machine (18 Dec
# 2026) by the same recipe and seed, with the recorded transitions, episodes and returns; the files
# also store the generator's git commit, so their sha256 differs. darl walker2d random s0-s1 and
# halfcheetah medium-replay s0 trained on the earlier files. --mixed prints each such cell.
$B table results/sweeps/table3-gen --mixed --out results/table3-gen/table.md
$B table results/sweeps/table3-gen --mixed --format csv --out results/table3-gen/table.csv
$B table results/sweeps/table3-gen --mixed --compare darl --out results/table3-gen/compare.md
$B plot results/sweeps/table3-gen --mixed --out results/table3-gen
$B plot results/sweeps/table3-gen --mixed --drops --out results/table3-gen   # darl drop plots and drops.csv (second-half means per seed)

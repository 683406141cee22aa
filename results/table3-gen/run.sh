#!/usr/bin/env bash
# Table 3 on the generated sets, B = 100,000 gradient steps (configs/sweeps/table3-gen.yaml).
# Resumable: rerun it until `darl sweep status` says 81 of 81 done; the table grows as runs finish.
# Runs one at a time per core (--pack 1 --jobs 2 --threads 1): on this 2-core CPU a packed run
# gains little per member (bf16, 2 threads: 1.17x at 4 members, results/bench-packing.md; fp32
# tqc, one thread: 35.9 / 35.5 / 33.6 member-steps/s at 1 / 3 / 6 members, `darl bench --case
# tqc --members S --threads 1`, 2026-12-15) but takes S times longer to finish, and a run that
# has not finished when a session's machine goes is lost.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --threads 1          # the nine sets (skips existing ones)
$B sweep configs/sweeps/table3-gen.yaml --pack 1 --threads 1 --jobs 2
$B sweep status configs/sweeps/table3-gen.yaml
$B table results/sweeps/table3-gen --out results/table3-gen/table.md
$B table results/sweeps/table3-gen --format csv --out results/table3-gen/table.csv
$B plot results/sweeps/table3-gen --out results/table3-gen

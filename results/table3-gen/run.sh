#!/usr/bin/env bash
# Table 3 on the generated sets, B = 100,000 gradient steps (configs/sweeps/table3-gen.yaml).
# Resumable: rerun it until `darl sweep status` says 81 of 81 done; the table grows as runs finish.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/darl
$B collect --recipe configs/datasets.yaml --threads 1          # the nine sets (skips existing ones)
$B sweep configs/sweeps/table3-gen.yaml --pack 3 --threads 1    # 27 packed processes, one at a time
$B sweep status configs/sweeps/table3-gen.yaml
$B table results/sweeps/table3-gen --out results/table3-gen/table.md
$B table results/sweeps/table3-gen --format csv --out results/table3-gen/table.csv
$B plot results/sweeps/table3-gen --out results/table3-gen

#!/usr/bin/env bash
# GPU readiness check: set-up and build, `darl info`, the tests that exercise --device cuda,
# `darl bench --device cuda` of the DARL update at S = 1 and S = 6 packed members (fp32 and
# bf16), and a 100,000-step darl run on a generated hopper-random set. Writes results/gpu/ (or
# $OUT/gpu when OUT is set).
# Needs what `make setup` needs (PyPI for the pinned torch 2.13 wheel, cargo); ≈ 10 min on one
# H100 once the venv and build exist.
#
#   bash scripts/gpu-check.sh
set -euo pipefail
cd "$(dirname "$0")/.."
DEST=${OUT:-results}/gpu
mkdir -p "$DEST"
B=target/release/darl
log() { echo "[gpu-check $(date +%T)] $*" | tee -a "$DEST/check.log"; }

make setup 2>&1 | tail -3
$B info --json | tee "$DEST/info.json"
grep -q '"cuda_available": true' "$DEST/info.json" || { log "libtorch sees no CUDA device: stop"; exit 1; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee -a "$DEST/check.log" || true

log "tests (train --device cuda runs inside bad_train_inputs_fail_cleanly and bad_devices_envs_and_directories_fail_cleanly)"
LIBTORCH_USE_PYTORCH=1 PYO3_PYTHON=$PWD/.venv/bin/python \
  cargo test --release --test integration -- --test-threads=2 train:: reliability::bad_devices 2>&1 | tee "$DEST/tests.log" | tail -3

log "bench: the DARL update on cuda, S = 1 and 6 packed members, fp32 and bf16"
for p in fp32 bf16; do
  for s in 1 6; do
    $B bench --case darl --device cuda --members $s --precision $p --seconds 10 --json > "$DEST/bench-darl-s$s-$p.json"
    python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[1], d['steps_per_s'], d['extra']['member_steps_per_s'])" \
      "$DEST/bench-darl-s$s-$p.json" | tee -a "$DEST/check.log"
  done
done

log "dataset (generated hopper random, 1M rows)"
$B collect --task hopper --level random --size 1000000 --seed 0

log "the device k-NN on cuda: features + exact R_k for 256 targets against the 1M-row set (device_knn_ms_per_batch), beside the host tree"
$B bench --case uncertainty --device cuda --dataset data/hopper-random-gen-v2.hdf5 --repeats 20 --json > "$DEST/bench-knn-cuda.json"
python3 -c "import json,sys; d=json.load(open(sys.argv[1]))['extra']; print('device k-NN (cuda)', d['device_knn_ms_per_batch'], 'ms; host tree', d['train_path_ms_per_batch'], 'ms')" \
  "$DEST/bench-knn-cuda.json" | tee -a "$DEST/check.log"

log "darl on cuda: 100,000 steps, evaluation every 10,000"
rm -rf "$DEST/run-darl-cuda"
$B train --config configs/darl/hopper-random-gen-v2.yaml --device cuda --steps 100000 --eval-every 10000 \
  --checkpoint-every 50000 --out "$DEST/run-darl-cuda" 2>&1 | tee "$DEST/train.log" | tail -5
python3 - "$DEST" <<'PY'
import json, sys
d = sys.argv[1]
e = json.load(open(f"{d}/run-darl-cuda/eval.json"))
print(json.dumps({"steps": e["steps"], "steps_per_s": e["steps_per_s"], "wall_s": e["wall_s"],
                  "last10_score": e["last10_score"], "best_score": e["best_score"]}, indent=2))
PY
cp "$DEST/run-darl-cuda/eval.json" "$DEST/eval-darl-cuda.json"

# DARL as its authors ran it, full size (issue 37: 10 x 3 x 512 critics, 250 atoms, 50-150 dropped):
# 4.5 steps/s on a 2-core CPU, so its 100k-step runs wait for a GPU. A 2,000-step smoke run and its rate.
log "darl-authors on cuda: 2,000 steps"
rm -rf "$DEST/run-darl-authors-cuda"
$B train --algo darl-authors --task hopper-random-gen-v2 --device cuda --steps 2000 --eval-every 1000 \
  --out "$DEST/run-darl-authors-cuda" 2>&1 | tail -3 | tee -a "$DEST/check.log"
python3 -c "import json,sys; e=json.load(open(sys.argv[1])); print('darl-authors cuda', e['steps_per_s'], 'steps/s')" \
  "$DEST/run-darl-authors-cuda/eval.json" | tee -a "$DEST/check.log"
rm -rf "$DEST/run-darl-authors-cuda/checkpoints"
cp "$DEST/run-darl-cuda/metrics.csv" "$DEST/metrics-darl-cuda.csv"
rm -rf "$DEST/run-darl-cuda/checkpoints"
log "done: $DEST"

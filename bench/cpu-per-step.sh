#!/usr/bin/env bash
# CPU seconds per DARL step of a real training, robust to a loaded machine (wall time is not):
# user CPU of a 600- and a 2,600-step run (walker2d-medium-replay-gen-v2, bf16, one thread, no
# evaluation or checkpoint between), appended to /tmp/cps.txt as "LABEL STEPS user sys wall";
# per-step CPU = (user(2600) − user(600)) / 2000. Usage: bench/cpu-per-step.sh BINARY LABEL
set -euo pipefail
B=$1; L=$2
cd "$(dirname "$0")/.."
C=configs/darl/walker2d-medium-replay-gen-v2.yaml
for n in 600 2600; do
  rm -rf "/tmp/cps-$L-$n"
  /usr/bin/time -f "$L $n %U %S %e" -a -o /tmp/cps.txt "$B" train --config "$C" --set train.threads=1 --set train.precision=bf16 \
    --steps $n --eval-every 100000 --checkpoint-every 100000 --log-every 1000 --out "/tmp/cps-$L-$n" >/dev/null 2>&1
done

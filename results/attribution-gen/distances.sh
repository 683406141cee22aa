#!/usr/bin/env bash
# d, the nearest-neighbour feature distance of the authors' linear rule, under both feature nets
# (uncertainty.net: darl / authors), on each row's set, at the policy of the row's trained
# darl-authors-s s0 run (step 100,000; its checkpoint is kept by the sweep), with the drop shares
# of the linear rule at 25–75 of 125 atoms per η. How η for `--set uncertainty.net=authors` is
# chosen: docs/DEVIATIONS.md, "η for the linear rule". Needs the runs of run.sh (their checkpoints).
set -euo pipefail
cd "$(dirname "$0")/../.."
B=${DARL:-target/release/darl}
R=results/sweeps/attribution-gen/runs
O=results/attribution-gen/distances
mkdir -p $O
for row in hopper-random-gen-v2 hopper-medium-replay-gen-v2 walker2d-medium-replay-gen-v2 halfcheetah-random-gen-v2; do
  for net in darl authors; do
    $B calibrate --checkpoint $R/darl-authors-s-$row-s0 --distances --samples 10000 \
      --eta 1,2,3,5,10,20,30,50,100,200 --set uncertainty.net=$net --out $O/$row-$net.json
  done
done

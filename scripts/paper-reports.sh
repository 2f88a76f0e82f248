#!/usr/bin/env bash
# The paper's five studies on the calibrated traffic, reported from the committed store without
# training (a cell not yet in the store is named in its report, and each claim row names the cells
# it misses): docs/results/{main,ablation,density,penetration,styles}-paper/ and docs/results/claims.md.
#   scripts/paper-reports.sh [STORE]   (default docs/results/paper-store)
# To train what the store still misses first (from empty about 25 hours of cell time, 12.4 hours of
# 2 cores with two cells at once, with ucvl-centred; resumable):
#   ./run uamp grid run main styles penetration density ablation ucvl-centred --profile paper \
#       --store docs/results/paper-store --workers 1 --cells-at-once 2
set -euo pipefail
cd "$(dirname "$0")/.."
store=${1:-docs/results/paper-store}
for study in main ablation density penetration styles; do
  ./run uamp report "$study" --profile paper --store "$store" --out "docs/results/$study-paper"
done
./run uamp claims --store "$store" --traffic calibrated --out docs/results/claims.md \
    --previous docs/results/previous/claims-pooled.json

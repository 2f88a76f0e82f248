#!/usr/bin/env bash
# Rebuild every committed report outside the five paper studies (scripts/paper-reports.sh), from the
# committed stores, without training: the diagnostics at the paper profile, the check studies, wave 1's
# free-flow reports and the smoke reports.
set -euo pipefail
cd "$(dirname "$0")/.."
./run uamp report ablation-freeflow --profile smoke --store docs/results/smoke-store --out docs/results/smoke/ablation
./run uamp report density-freeflow --profile smoke --store docs/results/smoke-store --out docs/results/smoke/density
./run uamp report main-freeflow --profile smoke --store docs/results/smoke-store --out docs/results/smoke/main
./run uamp report penetration-freeflow --profile smoke --store docs/results/smoke-store --out docs/results/smoke/penetration
./run uamp report styles-freeflow --profile smoke --store docs/results/smoke-store --out docs/results/smoke/styles
./run uamp report ucvl-check --profile check --store docs/results/ucvl-check-store --out docs/results/ucvl-check-check
./run uamp report ucvl-horizon --profile check --store docs/results/ucvl-horizon-store --out docs/results/ucvl-horizon-check
./run uamp report budget-2lane --profile paper --store docs/results/paper-store --out docs/results/budget-2lane-paper
./run uamp report ucvl-centred --profile paper --store docs/results/paper-store --out docs/results/ucvl-centred-paper
./run uamp report main-freeflow --profile paper --store docs/results/freeflow/store --out docs/results/freeflow/main-paper
./run uamp report ucvl-freeflow --profile paper --store docs/results/freeflow/store --out docs/results/freeflow/ucvl-paper
./run uamp report ucvl-target-freeflow --profile paper --store docs/results/freeflow/store --out docs/results/freeflow/ucvl-target-paper

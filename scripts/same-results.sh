#!/usr/bin/env bash
# Does this checkout still give the committed results? (Learned cells: only at commit 980ed10 or
# before -- since then rollouts sample with numpy, see docs/results/README.md.) Runs the main study of the free-flow traffic
# (main-freeflow, whose cells the committed store holds) at the smoke profile
# (18 cells, a few minutes on 2 cores) into a fresh store and compares every cell's metrics and
# evaluated episodes with the committed smoke store, exactly. Exit code 0: identical.
#   scripts/same-results.sh [STORE]   (default: a temporary folder)
set -euo pipefail
cd "$(dirname "$0")/.."
store=${1:-$(mktemp -d -t uamp-same-results-XXXXXX)}
./run uamp grid run main-freeflow --profile smoke --store "$store" --workers 2
./run uamp grid compare docs/results/smoke-store "$store" --subset --json "$store/compare.json"

#!/usr/bin/env bash
# Does this checkout give the same results as an earlier revision? Runs the main study at the smoke
# profile (27 cells: the rule-based references and every learned method on 2, 3 and 4 lanes, a few
# minutes each side on 2 cores) with the code of BASE_REV, in a temporary git worktree with its own
# .venv, and with this checkout, each into a fresh store, then compares every cell's metrics and
# evaluated episodes exactly (uamp grid compare). Exit code 0: identical.
#   scripts/same-results.sh [BASE_REV] [BASE_STORE]
# BASE_REV defaults to HEAD (the last commit, against the working tree's changes); BASE_STORE, if
# given and already holding the base side's cells, is reused instead of running them again.
set -euo pipefail
cd "$(dirname "$0")/.."
base_rev=${1:-HEAD}
work=$(mktemp -d -t uamp-same-results-XXXXXX)
base_store=${2:-$work/base-store}
new_store=$work/new-store
rev=$(git rev-parse --verify "$base_rev^{commit}")
echo "[same-results] base $base_rev ($rev) into $base_store; this checkout into $new_store" >&2
cleanup() { git worktree remove --force "$work/base" >/dev/null 2>&1 || true; }
trap cleanup EXIT
git worktree add --detach "$work/base" "$rev" >/dev/null
(cd "$work/base" && ./run uamp grid run main --profile smoke --store "$base_store" --workers 2)
./run uamp grid run main --profile smoke --store "$new_store" --workers 2
./run uamp grid compare "$base_store" "$new_store" --json "$work/compare.json"

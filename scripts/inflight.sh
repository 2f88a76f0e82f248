#!/usr/bin/env bash
# Carry a store's unfinished cells to another checkout through git. A grid stopped mid-cell resumes
# that cell from its last checkpoint (docs/design.md, "Cells"), but run folders are not committed
# (every finished cell's would weigh on the repository), so a fresh clone would train those cells
# again from their first step. This packs, for every cell of STORE that has a checkpoint and no
# result.json yet, what a resume reads: the run's config.json, metrics.jsonl and
# checkpoints/latest.pt (no lock, no TensorBoard events), into STORE/inflight.tar.
#   scripts/inflight.sh pack STORE     best with the grid stopped; beside a running one it packs each
#                                      cell's last checkpoint
#   scripts/inflight.sh unpack STORE   restores them where the cell is still unfinished and has no
#                                      checkpoint of its own, then deletes STORE/inflight.tar
set -euo pipefail
usage="usage: scripts/inflight.sh pack|unpack STORE"
[ $# -eq 2 ] || { echo "$usage" >&2; exit 2; }
action=$1
store=${2%/}
[ -d "$store/cells" ] || { echo "error: $store is not a results store (no cells/ folder)" >&2; exit 2; }
tarball=$store/inflight.tar
case "$action" in
    pack)
        files=()
        for run in "$store"/cells/*/run; do
            cell=${run%/run}
            [ -f "$cell/result.json" ] && continue
            [ -f "$run/checkpoints/latest.pt" ] || continue
            # the checkpoint before the metrics: packed beside a running grid, the metrics are then
            # as new as the checkpoint or newer, and a resume drops the lines past its iteration
            for f in checkpoints/latest.pt config.json metrics.jsonl; do
                [ -f "$run/$f" ] && files+=("${run#"$store"/}/$f")
            done
        done
        if [ ${#files[@]} -eq 0 ]; then
            rm -f "$tarball"
            echo "no unfinished cell with a checkpoint in $store"
            exit 0
        fi
        tmp=$(mktemp "$store/.inflight.XXXXXX")
        trap 'rm -f "$tmp"' EXIT
        tar -cf "$tmp" -C "$store" "${files[@]}"
        mv "$tmp" "$tarball"
        trap - EXIT
        echo "$tarball: $(tar -tf "$tarball" | grep -c 'latest.pt$') unfinished cells"
        ;;
    unpack)
        [ -f "$tarball" ] || { echo "no $tarball"; exit 0; }
        restored=0
        for ckpt in $(tar -tf "$tarball" | grep 'latest.pt$'); do
            run=${ckpt%/checkpoints/latest.pt}
            cell=$store/${run%/run}
            if [ -f "$cell/result.json" ] || [ -f "$store/$run/checkpoints/latest.pt" ]; then
                echo "kept $cell as it is (finished, or with a checkpoint of its own)"
                continue
            fi
            tar -xf "$tarball" -C "$store" "$run/config.json" "$run/checkpoints/latest.pt" \
                $(tar -tf "$tarball" | grep -Fx "$run/metrics.jsonl" || true)
            restored=$((restored + 1))
        done
        rm -f "$tarball"
        echo "restored $restored unfinished cells into $store"
        ;;
    *)
        echo "$usage" >&2
        exit 2
        ;;
esac

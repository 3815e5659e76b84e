#!/usr/bin/env bash
# An unfinished long run (runs/NAME, which git ignores) kept across sessions: a new session's checkout holds
# only what is committed, so the run's resumable pieces are committed under results/unfinished/NAME/ (15 MB
# pieces of one tarball, without metrics.npz: the checkpoint holds the metrics too) until the run lands.
# park_results.sh parks them with the other results files, so they never travel twice to the device.
#   bash scripts/device/keep_unfinished.sh save NAME    runs/NAME -> results/unfinished/NAME/ (then commit it)
#   bash scripts/device/keep_unfinished.sh load NAME    results/unfinished/NAME/ -> runs/NAME and .carry/ (for
#                                                       full_runs.sh's resumable_part); refused where runs/NAME exists
#   bash scripts/device/keep_unfinished.sh drop NAME    once the run has landed (then commit the removal)
set -eu -o pipefail
name=${2:?usage: keep_unfinished.sh save|load|drop NAME}
kept=results/unfinished/$name
case ${1:-} in
  save)
    [ -f "runs/$name/checkpoint.npz" ] || { echo "runs/$name/checkpoint.npz: no such file" >&2; exit 1; }
    mkdir -p "$kept"; rm -f "$kept"/"$name".tgz.part-*
    tar czf - -C runs --exclude metrics.npz "$name" | split -b 15m - "$kept/$name.tgz.part-"
    du -sh "$kept" ;;
  load)
    ls "$kept"/"$name".tgz.part-* >/dev/null 2>&1 || { echo "$kept: no pieces kept" >&2; exit 1; }
    # runs/NAME may hold segments the kept pieces lack: neither it nor .carry/ is replaced by older ones
    if [ -d "runs/$name" ]; then echo "runs/$name exists (save it, or remove it, first)" >&2; exit 1; fi
    mkdir -p runs && cat "$kept"/"$name".tgz.part-* | tar xz -C runs
    mkdir -p .carry && rm -f .carry/"$name".tgz.part-* && cp "$kept"/"$name".tgz.part-* .carry/
    echo "runs/$name and .carry/$name.tgz.part-* from $kept" ;;
  drop) git rm -rq "$kept" 2>/dev/null || rm -rf "$kept" ;;
  *) echo "usage: keep_unfinished.sh save|load|drop NAME" >&2; exit 2 ;;
esac

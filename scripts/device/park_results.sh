#!/usr/bin/env bash
# The committed results' files out of the working tree and back, all but their config.toml (which full_runs.sh
# reads: the chapter-4 and -5 reruns), so that a device call's copy of the tree (about 2 MB then), with the .whl
# wheels (16 MB) and a run's pieces carried, stays under its 64 MiB:
#   bash scripts/device/park_results.sh park      before the call (moves them to /tmp/imjax_parked, and writes
#                                                 HEAD to .carry/commit, which full_runs.sh records in the runs)
#   bash scripts/device/park_results.sh restore   after it (git status is clean again)
set -eu -o pipefail
store=${IMJAX_PARK_STORE:-/tmp/imjax_parked}  # where the files wait (a test sets another)
case ${1:-} in
  park)
    if head=$(git rev-parse -q --verify HEAD); then mkdir -p .carry && echo "$head" > .carry/commit; fi
    git ls-files results | while read -r f; do
      if [ -f "$f" ] && [ "$(basename "$f")" != config.toml ]; then mkdir -p "$store/$(dirname "$f")"; mv "$f" "$store/$f"; fi
    done
    echo "parked $(cd "$store" 2>/dev/null && find . -type f | wc -l) results files in $store" ;;
  restore)
    [ -d "$store" ] || exit 0
    (cd "$store" && find . -type f) | while read -r f; do mkdir -p "$(dirname "$f")"; mv "$store/$f" "$f"; done
    echo "restored the results files from $store"
    rm -rf "$store" ;;
  *) echo "usage: park_results.sh park|restore" >&2; exit 2 ;;
esac

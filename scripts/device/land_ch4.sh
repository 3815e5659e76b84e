#!/usr/bin/env bash
# Land what `CH4=1 CH4B=1 PEI=1 bash scripts/device/full_runs.sh` returned (run from the repository root):
#   bash scripts/device/land_ch4.sh DIR     DIR: the call's files (ch4_full.tgz, ch4_full_layout_b.tgz,
#                                                 ch4_pei_modes.tgz, any of them, each whole or in the
#                                                 15 MB pieces NAME.tgz.part-aa, -ab, … full_runs.sh returns)
# Each tarball replaces the files of results/ch4/<name>/ it holds (config, manifest, replications,
# metrics_compact.npz). Once layout B and the PEI modes are both there, results/ch4/ch4_full/report_with.toml
# names them, so that `imjax report results/ch4/ch4_full` sets them beside layout A (issue 15). Then: run
# `imjax report` on each landed run, empty WITHOUT_COMPACT_METRICS in tests/test_committed_results.py for
# the runs that now have metrics_compact.npz, and open every PNG.
set -eu -o pipefail
dir=${1:?usage: land_ch4.sh DIR (the folder holding the call\'s .tgz files)}
[ -d "$dir" ] || { echo "land_ch4.sh: no folder $dir" >&2; exit 2; }
landed=0
for name in ch4_full ch4_full_layout_b ch4_pei_modes; do
  tgz="$dir/$name.tgz"
  if [ -f "$tgz" ]; then stream() { cat "$tgz"; }
  elif ls "$tgz".part-* >/dev/null 2>&1; then stream() { cat "$tgz".part-*; }
  else continue; fi
  tmp=$(mktemp -d)
  stream | tar xz -C "$tmp"
  grep -q '"complete": true' "$tmp/$name/manifest.json" || { echo "land_ch4.sh: $tgz: run not complete" >&2; exit 1; }
  mkdir -p "results/ch4/$name"
  cp -r "$tmp/$name/." "results/ch4/$name/"
  rm -rf "$tmp"
  echo "landed results/ch4/$name: $(ls "results/ch4/$name" | tr '\n' ' ')"
  landed=$((landed + 1))
done
[ "$landed" -gt 0 ] || { echo "land_ch4.sh: no ch4_full*.tgz or ch4_pei_modes.tgz (whole or in pieces) in $dir" >&2; exit 1; }
if [ -f results/ch4/ch4_full_layout_b/manifest.json ] && [ -f results/ch4/ch4_pei_modes/manifest.json ]; then
  printf 'layout = "A"\n[layouts]\nB = "../ch4_full_layout_b"\n[pei_modes]\nrun = "../ch4_pei_modes"\n' \
    > results/ch4/ch4_full/report_with.toml
  echo "wrote results/ch4/ch4_full/report_with.toml"
fi

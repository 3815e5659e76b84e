#!/usr/bin/env bash
# Land the complete runs a call of scripts/device/full_runs.sh returned (run from the repository root):
#   bash scripts/device/land_runs.sh DIR     DIR: the call's files
# A run comes back as NAME.tgz (chapter 4) or NAME_done.tgz (a resumable run once complete), whole or in the
# 15 MB pieces NAME.tgz.part-aa, -ab, … (files come back up to 16 MiB each). Each finished run (complete, or
# stopped early by its criterion, as the calibration is) replaces the
# files of its results folder that it holds (config, manifest, replications, metrics_compact.npz):
#   ch4_full, ch4_full_layout_b, ch4_pei_modes -> results/ch4/NAME    ch5_full, ch5_full_layout_b -> results/ch5/NAME
#   ch5_calibration -> results/ch5_calibration    ch3_full, ch3_sensitivity -> results/ch3/NAME
#   ch6_exp1, ch6_exp2, ch6_exp3, ch6_exp1_pei_positive -> results/ch6/NAME
#   ch4_competence_progress, ch4_competence_progress_b -> results/ch4/user_signals/NAME, with a report_with.toml
#   whose [rank_with] names the committed 14-condition run of the same layout (issue 45)
# The pieces of an unfinished run (NAME.tgz.part-* of a resumable run) are not results: carry them into the
# next call in .carry/. Once chapter 4's layout B and PEI modes are both there, results/ch4/ch4_full/
# report_with.toml names them (issue 15); once chapter 5's layout B is, results/ch5/ch5_full/report_with.toml
# names it (issue 16); once exp. 1's pei_mode = "positive" companion is, exp. 1's report_with.toml names it
# (issue 42). Then: `imjax report` on each landed run, and open every PNG.
set -eu -o pipefail
dir=${1:?usage: land_runs.sh DIR (the folder holding the call\'s .tgz files)}
[ -d "$dir" ] || { echo "land_runs.sh: no folder $dir" >&2; exit 2; }
declare -A TARGET=([ch4_full]=ch4 [ch4_full_layout_b]=ch4 [ch4_pei_modes]=ch4 [ch5_full]=ch5 [ch5_full_layout_b]=ch5 [ch5_full_layout_c]=ch5 [ch5_calibration]=.
                   [ch3_full]=ch3 [ch3_sensitivity]=ch3 [ch6_exp1]=ch6 [ch6_exp2]=ch6 [ch6_exp3]=ch6
                   [ch6_exp1_pei_positive]=ch6 [ch4_competence_progress]=ch4/user_signals
                   [ch4_competence_progress_b]=ch4/user_signals)
landed=0
for name in "${!TARGET[@]}"; do
  tgz=""
  for candidate in "$dir/${name}_done.tgz" "$dir/$name.tgz"; do
    if [ -f "$candidate" ] || ls "$candidate".part-* >/dev/null 2>&1; then tgz=$candidate; break; fi
  done
  [ -n "$tgz" ] || continue
  [[ $tgz == *_done.tgz ]] || [[ ${TARGET[$name]} == ch4 ]] || continue  # a resumable run's unfinished pieces
  tmp=$(mktemp -d)
  if [ -f "$tgz" ]; then tar xzf "$tgz" -C "$tmp"; else cat "$tgz".part-* | tar xz -C "$tmp"; fi
  grep -qE '"(complete|stopped_by_criterion)": true' "$tmp/$name/manifest.json" || { echo "land_runs.sh: $tgz: run not complete" >&2; exit 1; }
  dest=results/${TARGET[$name]}/$name; dest=${dest/\/.\//\/}
  mkdir -p "$dest"
  cp -r "$tmp/$name/." "$dest/"
  rm -rf "$tmp"
  if [[ $name == ch5_full* ]] && [ ! -f "$dest/figures/scene_eye.png" ]; then  # its scene renders (OpenGL through EGL)
    MUJOCO_GL=egl python3 -m imjax.analysis.ch5_render "$dest" || echo "land_runs.sh: $dest: no scene renders" >&2
  fi
  echo "landed $dest: $(ls "$dest" | tr '\n' ' ')"
  landed=$((landed + 1))
done
[ "$landed" -gt 0 ] || { echo "land_runs.sh: no complete run (NAME.tgz or NAME_done.tgz, whole or in pieces) in $dir" >&2; exit 1; }
# a report_with.toml already there is kept (it may name more runs, e.g. the learned-biases variants)
if [ -f results/ch4/ch4_full_layout_b/manifest.json ] && [ -f results/ch4/ch4_pei_modes/manifest.json ] \
    && [ ! -f results/ch4/ch4_full/report_with.toml ]; then
  printf 'layout = "A"\n[layouts]\nB = "../ch4_full_layout_b"\n[pei_modes]\nrun = "../ch4_pei_modes"\n' \
    > results/ch4/ch4_full/report_with.toml
  echo "wrote results/ch4/ch4_full/report_with.toml"
fi
# exp. 1's pei_mode = "positive" companion is a column of exp. 1's report (issue 42, point 2): its line is added to
# the [layouts] table that ends results/ch6/ch6_exp1/report_with.toml (written with exp. 1's learned-biases column)
exp1_with=results/ch6/ch6_exp1/report_with.toml
if [ -f results/ch6/ch6_exp1_pei_positive/manifest.json ] && [ -f "$exp1_with" ] \
    && ! grep -q ch6_exp1_pei_positive "$exp1_with"; then
  [ "$(grep '^\[' "$exp1_with" | tail -1)" = "[layouts]" ] \
    || { echo "land_runs.sh: $exp1_with does not end with its [layouts] table: add the companion by hand" >&2; exit 1; }
  echo '"new defaults, pei_mode positive" = "../ch6_exp1_pei_positive"' >> "$exp1_with"
  echo "added the companion to $exp1_with"
fi
# a user signal's run is ranked against the committed 14 conditions of its layout (issue 45)
for name in ch4_competence_progress ch4_competence_progress_b; do
  dest=results/ch4/user_signals/$name; base=ch4_full; [[ $name == *_b ]] && base=ch4_full_layout_b
  if [ -f "$dest/manifest.json" ] && [ ! -f "$dest/report_with.toml" ]; then
    printf '[rank_with]\n%s = "../../%s"\n' "$base" "$base" > "$dest/report_with.toml"
    echo "wrote $dest/report_with.toml"
  fi
done
if [ -f results/ch5/ch5_full_layout_b/manifest.json ] && [ ! -f results/ch5/ch5_full/report_with.toml ]; then  # issue 16: the symmetric layout's report sets B beside it
  printf 'layout = "A"\n[layouts]\nB = "../ch5_full_layout_b"\n' > results/ch5/ch5_full/report_with.toml
  echo "wrote results/ch5/ch5_full/report_with.toml"
fi

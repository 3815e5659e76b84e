#!/usr/bin/env bash
# The full chapter-4 sweep (configs/ch4_full.toml: 2,520 replications × 400,000 trials) with the Pallas segment
# kernel (engine.grouping = "width", engine.step_kernel = "pallas"), in one device call or in several while the
# machine stays warm (runs/ survives): start or continue, stop with a checkpoint before BUDGET seconds, then report
# (complete or not) and return report, figures, scores.csv, stats.json and the manifest as $OUT/ch4_results.tgz.
# Run from the repository root with this package first on PYTHONPATH (see gpu_kernel.sh).
set -u -o pipefail
T0=$(date +%s)
BUDGET=${BUDGET:-570}
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1
HERE=$(cd "$(dirname "$0")/../.." && pwd)
export PYTHONPATH=$HERE:/tmp/site
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl 2>&1 | tail -1
sed -e 's/^checkpoint_every = 20/checkpoint_every = 100\ngrouping = "width"\nstep_kernel = "pallas"/' \
  -e 's|^# Chapter 4 at|# (scripts/device/gpu_ch4_kernel.sh: configs/ch4_full.toml with the Pallas kernel) Chapter 4 at|' \
  configs/ch4_full.toml > runs/ch4_full_kernel.toml
LEFT=$(( BUDGET - ($(date +%s) - T0) - 75 ))
python3 -m imjax run runs/ch4_full_kernel.toml --out runs/ch4_full --resume --no-report --max-seconds $LEFT 2>&1 \
  | grep -v -i warn | tee -a "$OUT/log_sweep.txt" | awk 'NR % 40 == 1 || !/segment/'
cp runs/ch4_full/manifest.json "$OUT/manifest_ch4.json" 2>/dev/null
timeout 60 python3 -m imjax report runs/ch4_full 2>&1 | tail -3 | tee -a "$OUT/log_sweep.txt"
tar czf "$OUT/ch4_results.tgz" -C runs/ch4_full report.md scores.csv stats.json manifest.json config.toml \
  replications.json figures 2>/dev/null
echo "done in $(( $(date +%s) - T0 )) s" | tee -a "$OUT/log_sweep.txt"; ls -la "$OUT"

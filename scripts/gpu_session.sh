#!/usr/bin/env bash
# One device call that spends its time in order of need (run from the repository root; carry .whl, .whl_ch5, .gl and,
# to continue a chapter-5 run, .carry):
#   KERNEL=1  the chapter-4 kernel against the XLA loop on this GPU, then bench ch4 (scripts/gpu_kernel.sh)
#   BENCH5=1  bench ch5 at batches 1, 64, 512, 2,048 (scripts/gpu_ch5.sh bench)
#   always    the full chapter-5 DS/CS run, started or continued, until the call's time is nearly spent
#   then      if the chapter-5 run is complete and at least 200 s remain: the kernel's layout variants
# TOTAL: the seconds this call may take (default 585).
set -u -o pipefail
T0=$(date +%s)
TOTAL=${TOTAL:-585}
left() { echo $(( TOTAL - ($(date +%s) - T0) )); }
mkdir -p "${OUT:=/tmp/out}"; export OUT
if [ -n "${KERNEL:-}" ]; then bash scripts/gpu_kernel.sh; echo "kernel part done at $(( $(date +%s) - T0 )) s"; fi
if [ -n "${BENCH5:-}" ]; then
  BUDGET=${BENCH5_BUDGET:-240} BATCHES=1,64,512,2048 bash scripts/gpu_ch5.sh bench
  echo "ch5 bench done at $(( $(date +%s) - T0 )) s"
fi
BUDGET=$(( $(left) - ${RESERVE:-0} )) bash scripts/gpu_ch5.sh run
echo "ch5 run part done at $(( $(date +%s) - T0 )) s"
if grep -q '"complete": true' runs/ch5_full/manifest.json 2>/dev/null && [ "$(left)" -gt 200 ]; then
  PYTHONPATH=$PWD:/tmp/site timeout $(( $(left) - 10 )) python3 scripts/bench_kernel_variants.py 50 \
    --out="$OUT/kernel_variants.json" 2>&1 | grep -v -i warn | tee -a "$OUT/log_kernel.txt"
fi
echo "total $(( $(date +%s) - T0 )) s"

#!/usr/bin/env bash
# One device call that spends its time in order of need (run from the repository root; carry .whl, and for the chapter-5
# parts .whl_ch5, .gl and, to continue a chapter-5 run, .carry). Each part is asked for by its variable:
#   KERNEL=1    the chapter-4 kernel against the XLA loop on this GPU, then bench ch4, kernel and XLA (scripts/gpu_kernel.sh)
#   VARIANTS=1  4 replications per kernel program checked against the XLA loop, then the kernel's layout variants,
#               narrow / wide groups apart (scripts/bench_kernel_variants.py)
#   BENCH5=1    bench ch5 at batches 1, 64, 512, 2,048 (scripts/gpu_ch5.sh bench)
#   RUN5=1      the full chapter-5 DS/CS run, started or continued, until the call's time is nearly spent
# TOTAL: the seconds this call may take (default 585).
set -u -o pipefail
T0=$(date +%s)
TOTAL=${TOTAL:-585}
left() { echo $(( TOTAL - ($(date +%s) - T0) )); }
mkdir -p "${OUT:=/tmp/out}"; export OUT
if [ -n "${KERNEL:-}" ]; then bash scripts/gpu_kernel.sh; echo "kernel part done at $(( $(date +%s) - T0 )) s"; fi
if [ -n "${VARIANTS:-}" ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl 2>&1 | tail -1
  REPS=4 PYTHONPATH=$PWD:/tmp/site timeout 150 python3 scripts/kernel_check.py 20 5 2>&1 | grep -v -i warn | tail -6 \
    | sed 's/^/reps 4: /' | tee -a "$OUT/log_variants.txt"
  PYTHONPATH=$PWD:/tmp/site timeout $(( $(left) - ${RESERVE:-0} - 10 )) python3 scripts/bench_kernel_variants.py 50 \
    --out="$OUT/kernel_variants.json" 2>&1 | grep -v -i warn | tee -a "$OUT/log_variants.txt"
  echo "variants done at $(( $(date +%s) - T0 )) s"
fi
if [ -n "${BENCH5:-}" ]; then
  BUDGET=${BENCH5_BUDGET:-240} BATCHES=1,64,512,2048 bash scripts/gpu_ch5.sh bench
  echo "ch5 bench done at $(( $(date +%s) - T0 )) s"
fi
if [ -n "${RUN5:-}" ]; then
  BUDGET=$(left) bash scripts/gpu_ch5.sh run
  echo "ch5 run part done at $(( $(date +%s) - T0 )) s"
fi
echo "total $(( $(date +%s) - T0 )) s"

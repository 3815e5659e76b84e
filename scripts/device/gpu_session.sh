#!/usr/bin/env bash
# One device call that spends its time in order of need (run from the repository root; carry .whl, and for the chapter-5
# parts .whl_ch5, .gl and, to continue a chapter-5 run, .carry). Each part is asked for by its variable:
#   VARIANTS=1  the kernel's layout variants, narrow / wide groups apart (scripts/profiling/bench_kernel_variants.py); the
#               fastest of each group is then checked against the XLA loop and kept in force (IMJAX_CH4_KERNEL_LAYOUT)
#               for the parts below
#   KERNEL=1    the chapter-4 kernel against the XLA loop on this GPU, then bench ch4, kernel and XLA (scripts/device/gpu_kernel.sh)
#   SWEEP=1     the full chapter-4 sweep, started or continued (scripts/device/gpu_ch4_kernel.sh), in the call's time left
#   BENCH5=1    bench ch5 at batches 1, 64, 512, 2,048 (scripts/device/gpu_ch5.sh bench)
#   RUN5=1      the full chapter-5 DS/CS run, started or continued, until the call's time is nearly spent
# TOTAL: the seconds this call may take (default 585).
set -u -o pipefail
T0=$(date +%s)
TOTAL=${TOTAL:-585}
left() { echo $(( TOTAL - ($(date +%s) - T0) )); }
mkdir -p "${OUT:=/tmp/out}"; export OUT
if [ -n "${VARIANTS:-}" ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl 2>&1 | tail -1
  after=160  # seconds left for the check of the fastest layouts below, and for a KERNEL part
  [ -n "${KERNEL:-}" ] && after=250
  PYTHONPATH=$PWD:/tmp/site timeout $(( $(left) - ${RESERVE:-0} - after )) python3 scripts/profiling/bench_kernel_variants.py \
    ${VARIANT_TRIALS:-100} --out="$OUT/kernel_variants.json" --best="$OUT/best_layout.txt" 2>&1 | grep -v -i warn \
    | tee -a "$OUT/log_variants.txt"
  if [ -s "$OUT/best_layout.txt" ]; then
    export IMJAX_CH4_KERNEL_LAYOUT=$(cat "$OUT/best_layout.txt")  # in force for the parts below
    PYTHONPATH=$PWD:/tmp/site timeout 150 python3 scripts/profiling/kernel_check.py 20 5 2>&1 | grep -v -i warn | tail -8 \
      | sed 's/^/best layout: /' | tee -a "$OUT/log_variants.txt"
    export KERNEL_CHECKED=1  # gpu_kernel.sh need not check the same layouts again
  fi
  echo "variants done at $(( $(date +%s) - T0 )) s"
fi
if [ -n "${KERNEL:-}" ]; then bash scripts/device/gpu_kernel.sh; echo "kernel part done at $(( $(date +%s) - T0 )) s"; fi
if [ -n "${SWEEP:-}" ]; then
  BUDGET=$(( $(left) - ${RESERVE:-0} )) bash scripts/device/gpu_ch4_kernel.sh
  echo "sweep part done at $(( $(date +%s) - T0 )) s"
fi
if [ -n "${BENCH5:-}" ]; then
  BUDGET=${BENCH5_BUDGET:-240} BATCHES=1,64,512,2048 bash scripts/device/gpu_ch5.sh bench
  echo "ch5 bench done at $(( $(date +%s) - T0 )) s"
fi
if [ -n "${RUN5:-}" ]; then
  BUDGET=$(left) bash scripts/device/gpu_ch5.sh run
  echo "ch5 run part done at $(( $(date +%s) - T0 )) s"
fi
echo "total $(( $(date +%s) - T0 )) s"

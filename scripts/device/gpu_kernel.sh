#!/usr/bin/env bash
# One device call: the chapter-4 Pallas segment kernel on the GPU — correctness against the XLA reference
# (scripts/profiling/kernel_check.py), then bench ch4 with the kernel (batches 64, 2,520; layouts: IMJAX_CH4_KERNEL_LAYOUT) and the
# XLA loop as the same-call baseline (the layout variants: VARIANTS=1 scripts/device/gpu_session.sh).
# Run from the repository root.
set -u -o pipefail
T0=$(date +%s)
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
HERE=$(cd "$(dirname "$0")/../.." && pwd)
export PYTHONPATH=$HERE:/tmp/site
nvidia-smi -L | tee "$OUT/log_kernel.txt"
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl 2>&1 | tail -1
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee -a "$OUT/log_kernel.txt"
[ -n "${KERNEL_CHECKED:-}" ] || timeout 150 python3 "$HERE/scripts/profiling/kernel_check.py" 20 5 2>&1 | grep -v -i warn | tail -12 | tee -a "$OUT/log_kernel.txt"
bench() {  # name, bench args... (kernel layouts: IMJAX_CH4_KERNEL_LAYOUT, else the defaults)
  local name=$1; shift
  timeout 170 python3 -m imjax bench ch4 "$@" --out "$OUT/bench_$name.json" 2>&1 | grep -E "batch|empty|NumPy|layout" \
    | sed "s/^/$name: /" | tee -a "$OUT/log_kernel.txt"
  echo "$(( $(date +%s) - T0 )) s" | tee -a "$OUT/log_kernel.txt"
}
bench pallas --grouping width --step-kernel pallas --batches 64,2520 --trials 50 --numpy-steps 2000
# XLA_BATCHES= (empty): no XLA baseline
[ -n "${XLA_BATCHES-64,2520}" ] && bench xla_width --grouping width --step-kernel xla --batches "${XLA_BATCHES-64,2520}" \
  --trials 50 --numpy-steps 2000

#!/usr/bin/env bash
# One device call: the chapter-4 Pallas segment kernel on the GPU — correctness against the XLA reference
# (scripts/kernel_check.py), then bench ch4 with the kernel (batches 64, 2,520; warps per program varied) and the
# XLA loop as the same-call baseline (the layout variants: VARIANTS=1 scripts/gpu_session.sh).
# Run from the repository root.
set -u -o pipefail
T0=$(date +%s)
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
HERE=$(cd "$(dirname "$0")/.." && pwd)
export PYTHONPATH=$HERE:/tmp/site
nvidia-smi -L | tee "$OUT/log_kernel.txt"
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl 2>&1 | tail -1
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee -a "$OUT/log_kernel.txt"
timeout 150 python3 "$HERE/scripts/kernel_check.py" 20 5 2>&1 | grep -v -i warn | tail -12 | tee -a "$OUT/log_kernel.txt"
bench() {  # name, warps (narrow,wide), bench args...
  local name=$1 warps=$2; shift 2
  timeout 170 python3 -c "
import sys
from imjax.kernels import ch4_segment
ch4_segment.NUM_WARPS.update(narrow=int(sys.argv[1].split(',')[0]), wide=int(sys.argv[1].split(',')[1]))
from imjax.cli import main
main(sys.argv[2:])" "$warps" bench ch4 "$@" --out "$OUT/bench_$name.json" 2>&1 | grep -E "batch|empty|NumPy" \
    | sed "s/^/$name: /" | tee -a "$OUT/log_kernel.txt"
  echo "$(( $(date +%s) - T0 )) s" | tee -a "$OUT/log_kernel.txt"
}
bench pallas_4_8 4,8 --grouping width --step-kernel pallas --batches 64,2520 --trials 50 --numpy-steps 2000
bench xla_width 4,8 --grouping width --step-kernel xla --batches ${XLA_BATCHES:-64,2520} --trials 50 --numpy-steps 2000
[ -z "${WARPS:-}" ] && exit 0  # WARPS=1: also other warps per program
bench pallas_4_4 4,4 --grouping width --step-kernel pallas --batches 2520 --trials 50 --numpy-steps 500
bench pallas_2_8 2,8 --grouping width --step-kernel pallas --batches 2520 --trials 50 --numpy-steps 500

#!/usr/bin/env bash
# One device call of measurements for the next design step (see docs/performance.md):
# (NCU_PROFILE=1) an ncu per-kernel profile of the chapter-4 loop at batch 2,520; bench ch4 of main against the variant
# worktrees given as arguments (PATH:GROUPING, each PATH a copy of the package, e.g. .variants/fused, carried); the chapter-5
# DS training loop at batch 40 with and without CUDA-graph command buffers.
set -u -o pipefail
T0=$(date +%s)
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD:/tmp/site
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi -L | tee "$OUT/log_probe.txt"
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl
NCU=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu | head -1)
if [ -n "${NCU_PROFILE:-}" ]; then
  XLA_FLAGS=--xla_gpu_autotune_level=0 timeout 180 "$NCU" --clock-control none --csv --launch-count 6000 \
    --metrics gpu__time_duration.sum,dram__bytes_read.sum,dram__bytes_write.sum \
    python3 scripts/ncu_ch4.py 2520 2 > "$OUT/ncu_2520.csv" 2> "$OUT/ncu_err.txt"
  echo "ncu rc $?, $(( $(date +%s) - T0 )) s" | tee -a "$OUT/log_probe.txt"
  python3 scripts/ncu_summary.py "$OUT/ncu_2520.csv" | tee "$OUT/ncu_summary_2520.txt" | head -32
  gzip -f "$OUT/ncu_2520.csv"
fi
for spec in .:single .:width "$@"; do  # PATH:GROUPING
  v=${spec%%:*}; grouping=${spec##*:}; name=$(basename "$v")_$grouping; [ "$v" = . ] && name=main_$grouping
  PYTHONPATH=$PWD/$v:/tmp/site timeout 150 python3 -m imjax bench ch4 --grouping "$grouping" --batches 64,2520 \
    --trials 50 --numpy-steps 3000 --out "$OUT/bench_ch4_$name.json" 2>&1 | grep -E "batch|empty|NumPy" \
    | sed "s/^/$name: /" | tee -a "$OUT/log_probe.txt"
done
echo "$(( $(date +%s) - T0 )) s" | tee -a "$OUT/log_probe.txt"
if [ -z "${SKIP_CH5:-}" ]; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done; ldconfig
  python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl_ch5/*.whl
  CB="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL"
  for flags in "" "$CB"; do
    XLA_FLAGS="$flags" timeout 120 python3 scripts/probe_ch5.py 40 2 800 2>&1 | grep -v warp | tee -a "$OUT/probe_ch5.jsonl"
  done
  # the faster flags, for a chapter-5 run that follows in the same call (scripts/gpu_ch5.sh reads them)
  python3 -c "
import json, sys
rows = [json.loads(line) for line in open(sys.argv[1]) if line.startswith('{')]
print(min(rows, key=lambda r: r['sequential_step_seconds'])['xla_flags'] if rows else '')" "$OUT/probe_ch5.jsonl" > /tmp/ch5_flags
fi
echo "done in $(( $(date +%s) - T0 )) s" | tee -a "$OUT/log_probe.txt"

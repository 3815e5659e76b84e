#!/usr/bin/env bash
# Issue 4 on a multi-GPU kind (e.g. nvidia-h100-x2/-x4): the chapter-4 sweep's 2,520 replications for
# TRIALS trials on 1 GPU and sharded over all GPUs, in one process; results in $OUT/scaling.json.
# Run from the repository root; carry .whl.
set -u -o pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD:/tmp/site NCCL_NVLS_ENABLE=0
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi -L | tee "$OUT/log_scaling.txt"
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl
# the engine's GPU default: the Pallas kernel with width groups (GROUPING=single STEP_KERNEL=xla: the XLA loop)
timeout 560 python3 -m imjax bench scaling --trials "${TRIALS:-100000}" --grouping "${GROUPING:-auto}" \
  --step-kernel "${STEP_KERNEL:-auto}" --out "$OUT/scaling.json" \
  2>&1 | tee -a "$OUT/log_scaling.txt"

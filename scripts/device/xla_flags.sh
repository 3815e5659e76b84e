# XLA's command buffers with WHILE and CONDITIONAL: the loop and its branches recorded as CUDA graphs with conditional
# nodes (1.06-1.13x faster than XLA's defaults for chapter 6's XLA step on an H200, 2026-12-20, docs/performance.md).
# Sourced by full_runs.sh and ch6_exp1_companion_gpu.sh.
CH6_COMMAND_BUFFERS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE,DYNAMIC_SLICE_FUSION"

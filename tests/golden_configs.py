"""The small runs whose arrays tests/golden/*.npz hold (made with the code before the experiment-contract
refactor, commit c72bc87): every chapter-4 condition through the XLA loop and through the Pallas kernel
in interpret mode, and a short chapter-5 run of DS and CS. ``python -m tests.golden_configs`` rewrites them."""

from __future__ import annotations

import sys
from pathlib import Path

GOLDEN = Path(__file__).parent / "golden"

# One small chapter-4 shape for the whole suite (one replication of each of the 14 conditions, segments of
# 8 trials, 2 test trials per task): tests/test_engine.py's SMALL and tests/test_kernels.py's plans have
# these shapes too, so the session's compilation cache compiles each program once.
# The golden arrays were made with the actor biases learned (the earlier default, now the variant of models.md
# §1.2): the configs name it, so the variant's arrays stay those of the code that made them.
CH4 = {"experiment": "ch4", "seed": 5, "replications": 1, "replications_no_predictor": 1,
       "protocol": {"trials": 24, "trials_per_segment": 8, "test_trials_per_task": 2},
       "predictor": {"lrs": [0.05]}, "expert": {"actor_bias": "learned"}}
CH4_KERNEL = {**CH4, "protocol": {"trials": 16, "trials_per_segment": 8, "test_trials_per_task": 2},
              "engine": {"grouping": "width", "step_kernel": "pallas"}}
CH5 = {"experiment": "ch5", "seed": 5, "replications": 1, "learning": {"actor_bias": "learned"},
       "protocol": {"trials": 6, "trials_per_segment": 3, "test_trials_per_goal": 2, "max_steps": 30}}
RUNS = {"ch4_xla": CH4, "ch4_kernel": CH4_KERNEL, "ch5": CH5}


def metrics_of(name: str) -> dict:
    from imjax.engine import run
    from imjax.experiments.registry import config_from_dict

    cfg = config_from_dict(RUNS[name])
    if name.startswith("ch4"):
        from imjax.experiments import ch4 as module
    else:
        from imjax.experiments import ch5 as module
    return run(module.build_plan(cfg), None, progress=False).metrics


if __name__ == "__main__":
    import numpy as np

    GOLDEN.mkdir(exist_ok=True)
    for name in sys.argv[1:] or RUNS:
        np.savez_compressed(GOLDEN / f"{name}.npz", **metrics_of(name))
        print("wrote", GOLDEN / f"{name}.npz")

"""Generic engine: batching, sharding, the segment loop, progress, checkpoints, manifests."""

from imjax.engine.plan import Plan
from imjax.engine.runner import DivergenceError, RunDirectoryError, RunResult, run

__all__ = ["DivergenceError", "Plan", "RunDirectoryError", "RunResult", "run"]

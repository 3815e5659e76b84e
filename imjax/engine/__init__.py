"""Generic engine: batching, sharding, the segment loop, progress, checkpoints, manifests."""

from imjax.engine.plan import Plan
from imjax.engine.runner import RunDirectoryError, RunResult, run

__all__ = ["Plan", "RunDirectoryError", "RunResult", "run"]

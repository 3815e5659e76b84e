"""imjax: intrinsic-motivation robot-learning experiments in JAX (the models: docs/models.md)."""

from imjax import _cpu_threefry  # noqa: F401  (speed only: the same random bits, imjax/_cpu_threefry.py)

__version__ = "0.1.0"

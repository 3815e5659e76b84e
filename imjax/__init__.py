"""imjax: intrinsic-motivation robot-learning experiments in JAX (the models: docs/models.md)."""

__version__ = "0.1.0"

"""imjax: intrinsic-motivation robot-learning experiments in JAX (see SPEC.md, DESIGN.md)."""

__version__ = "0.1.0"

"""Learning components (models.md §1): pure, jit- and vmap-safe, no knowledge of any world."""

from imjax.core import actor_critic, predictors, rbf, selector, signals

__all__ = ["actor_critic", "predictors", "rbf", "selector", "signals"]

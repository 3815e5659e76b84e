"""A worked example of a user intrinsic signal for chapter 4 (docs/add_a_signal.md).

Name it in a chapter-4 config as ``conditions = [..., "examples.signals:competence_progress"]`` (run from the
repository's root) or ``"examples/signals.py:competence_progress"``.
"""

import jax.numpy as jnp


def competence_progress(inputs, window=20.0):
    """Competence progress over a sliding window: the absolute change of the task's success rate between its
    `window` latest attempts and the `window` attempts before them,

        interest_k = | mean(c over attempts t-2w+1 … t-w) − mean(c over attempts t-w+1 … t) |,

    with competence c the binary outcome (1: the goal reached) and no predictor; 0 until the task has 2w attempts
    (as the study's PEI is until 2T). This is the learning-progress measure of Intelligent Adaptive Curiosity
    (Oudeyer, Kaplan & Hafner 2007, "Intrinsic motivation systems for autonomous mental development", IEEE Trans.
    Evolutionary Computation 11(2)) computed on competence rather than on prediction error, as in SAGG-RIAC
    (Baranes & Oudeyer 2013, "Active learning of inverse models with intrinsically motivated goal exploration in
    robots", Robotics and Autonomous Systems 61(1)), whose interest is the absolute derivative of competence over
    a sliding window of a region's attempts. `window` ≤ T (the history holds 2T attempts).
    """
    age = jnp.arange(inputs.outcomes.shape[0], dtype=jnp.float32)  # 0: the attempt just ended
    recent = jnp.sum(jnp.where(age < window, inputs.outcomes, 0.0)) / window
    older = jnp.sum(jnp.where((age >= window) & (age < 2.0 * window), inputs.outcomes, 0.0)) / window
    return jnp.where(inputs.count >= 2.0 * window, jnp.abs(recent - older), 0.0)

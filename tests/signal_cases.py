"""User signals for tests/test_user_signals.py, named there as "tests.signal_cases:NAME" (the repository's root
is the working directory): the study's signals written as user functions, probes of what the engine hands a
signal, and malformed ones the engine must refuse before any compute."""

import jax.numpy as jnp

# -- the study's signals as a user writes them (models.md §1.3-1.4) ------------------------------------------


def pe(inputs):
    """PE: the predictor's competence error signal, as the engine computes it."""
    return inputs.pe


def td(inputs):
    """TD: the expert's mean TD error over the trial."""
    return inputs.td_sum / inputs.steps


# -- probes: what the engine hands a signal -----------------------------------------------------------------


def newest_outcome(inputs):
    """The history's newest outcome: the attempt just ended (so its mean per task is the success rate)."""
    return inputs.outcomes[0]


def newest_error_gap(inputs):
    """The history's newest error minus this trial's: 0 wherever the history is pushed before the signal."""
    return inputs.errors[0] - inputs.error


def attempt_count(inputs):
    """The task's attempts so far, this one included."""
    return inputs.count.astype(jnp.float32)


def scaled_outcome(inputs, scale=1.0, offset=0.0):
    """A signal with two parameters, for sweeps."""
    return scale * inputs.outcome + offset


# -- malformed signals ------------------------------------------------------------------------------------


def vector(inputs):
    return jnp.ones(3) * inputs.outcome


def infinite(inputs):
    return jnp.log(inputs.outcome)  # -inf at a failed attempt


def integer(inputs):
    return inputs.count


def branching(inputs):
    if inputs.outcome > 0:  # a Python branch on a traced value
        return 1.0
    return 0.0


def needs_default(inputs, window):
    return inputs.outcome * window


def varargs(inputs, *more):
    return inputs.outcome


def text_default(inputs, mode="fast"):
    return inputs.outcome


def misspelt(inputs):
    return inputs.outcom


NOT_A_FUNCTION = 3.0

"""A researcher's own intrinsic signal: one pure function of what a chapter-4 trial records (docs/add_a_signal.md).

A signal is a Python function ``f(inputs: SignalInputs, **params) -> scalar`` written in ``jax.numpy``. The engine
calls it at the end of every trial of the task k that was selected, and the selector learns from its value exactly
as from the study's signals (models.md §1.3: Q_k ← Q_k + α (signal − Q_k)). Its keyword parameters (each with a
numeric default) are traced float32 numbers, so a sweep of them is one compiled program.

It is named ``"module:function"`` (an importable module) or ``"path/to/file.py:function"`` (a file, relative to
the working directory), resolved and checked by ``load`` before any compute: ``SignalError`` names what is wrong.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from imjax.core import signals


class SignalError(ValueError):
    """A user signal that cannot be used; the message names the signal and the problem in one line."""


class SignalInputs(NamedTuple):
    """What a signal sees at the end of a trial of the selected task (every array float32 unless said).

    The attempt history is the task's own attempts, newest first, the attempt just ended at index 0; entries at
    index ≥ count are 0. Its capacity is 2T (2 × predictor.pei_window), PEI's ring (models.md §1.4).
    """

    outcome: jnp.ndarray  # 1.0 if the goal was reached in this trial, else 0.0
    prediction: jnp.ndarray  # the predictor's output for this trial (TP: P at the start; SP/SAP: mean P_t; 0: none)
    error: jnp.ndarray  # its error e_i (TP: |outcome − P|; SP/SAP: mean |outcome − P_t|; KB: mean error; 0: none)
    pe: jnp.ndarray  # the study's PE signal from that predictor (competence: 1 − P if reached, else 0)
    td_sum: jnp.ndarray  # Σ_t δ_t of the expert over the trial (the TD signal is td_sum / steps)
    steps: jnp.ndarray  # int32: steps the trial took
    errors: jnp.ndarray  # [2T] the task's attempt errors, newest first
    outcomes: jnp.ndarray  # [2T] the task's attempt outcomes (1.0 / 0.0), newest first
    count: jnp.ndarray  # int32: the task's attempts so far, this one included (may exceed 2T)


@dataclass(frozen=True, eq=False)
class UserSignal:
    """A loaded signal: its config name ("module:function"), the function, and its parameters' defaults in
    signature order."""

    name: str
    fn: Callable
    defaults: tuple[tuple[str, float], ...]

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.defaults)

    def __call__(self, inputs: SignalInputs, values: jnp.ndarray) -> jnp.ndarray:
        """The signal's value (float32 scalar) with its parameters taken from values [≥ n params]."""
        kwargs = {n: values[j] for j, n in enumerate(self.param_names)}
        return jnp.asarray(self.fn(inputs, **kwargs), jnp.float32).reshape(())


# -- the outcome ring beside PEI's error ring ------------------------------------------------------------------

def outcomes_init(n_tasks: int, capacity: int) -> jnp.ndarray:
    """[n_tasks, capacity] of zeros: the attempt outcomes, filled in the slots of signals.ErrorHistory."""
    return jnp.zeros((n_tasks, capacity), jnp.float32)


def outcomes_push(outcomes: jnp.ndarray, history: signals.ErrorHistory, k, outcome, gate) -> jnp.ndarray:
    """Record task k's attempt outcome in the slot where signals.history_push records its error (history: the
    error ring before that push, whose counts say the slot)."""
    return signals.history_push(history._replace(errors=outcomes), k, outcome, gate).errors


def newest_first(row: jnp.ndarray, count) -> jnp.ndarray:
    """A ring buffer's row [capacity] after `count` pushes, newest first; 0 where nothing was recorded."""
    size = row.shape[0]
    age = jnp.arange(size)
    slots = (count - 1 - age) % size
    ordered = jnp.sum(jnp.where(slots[:, None] == age[None, :], row[None, :], 0.0), axis=1)  # a gather, elementwise
    return jnp.where(age < count, ordered, 0.0)


# -- loading and checking ---------------------------------------------------------------------------------------

def is_user_name(name: str) -> bool:
    """Whether a condition name is written as a user signal ("module:function" or "file.py:function")."""
    module, sep, function = name.rpartition(":")
    return bool(sep and module and function.isidentifier())


def _import(module: str, name: str):
    if module.endswith(".py"):
        path = Path(module)
        if not path.is_file():
            raise SignalError(f"signal {name!r}: no file {path.resolve()} (a file is relative to the working directory)")
        mod_name = f"imjax_user_signals.{path.stem}_{abs(hash(str(path.resolve())))}"
        if mod_name in sys.modules:
            return sys.modules[mod_name]
        spec = importlib.util.spec_from_file_location(mod_name, path)
        mod = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(mod)
        except Exception as e:  # noqa: BLE001 (a user's module may raise anything)
            raise SignalError(f"signal {name!r}: {path} does not import: {type(e).__name__}: {e}") from None
        sys.modules[mod_name] = mod
        return mod
    if str(Path.cwd()) not in sys.path and "" not in sys.path:
        sys.path.append(str(Path.cwd()))
    try:
        return importlib.import_module(module)
    except Exception as e:  # noqa: BLE001
        raise SignalError(f"signal {name!r}: module {module!r} does not import: {type(e).__name__}: {e}") from None


def point_name(name: str, swept: dict[str, float]) -> str:
    """A user signal's condition at one value of each swept parameter: 'module:function[window=10,c=0.5]'."""
    return name + ("[" + ",".join(f"{p}={v:g}" for p, v in swept.items()) + "]" if swept else "")


def is_point_of(condition: str, name: str) -> bool:
    """Whether a replication table's condition is the signal `name` or one of its parameter points."""
    return condition == name or (condition.startswith(name + "[") and condition.endswith("]"))


def load(name: str) -> UserSignal:
    """The signal a name ("module:function" or "file.py:function") stands for, its signature checked: a first
    positional parameter (the SignalInputs), then keyword parameters with numeric defaults only."""
    if not is_user_name(name):
        raise SignalError(f"signal {name!r}: write it as 'module:function' or 'path/to/file.py:function'")
    module, _, function = name.rpartition(":")
    fn = getattr(_import(module, name), function, None)
    if fn is None or not callable(fn):
        raise SignalError(f"signal {name!r}: {module} has no function {function!r}")
    params = list(inspect.signature(fn).parameters.values())
    if not params or params[0].kind not in (params[0].POSITIONAL_ONLY, params[0].POSITIONAL_OR_KEYWORD):
        raise SignalError(f"signal {name!r}: its first parameter must take the SignalInputs")
    defaults = []
    for p in params[1:]:
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            raise SignalError(f"signal {name!r}: parameter {p.name!r}: no *args or **kwargs; name each parameter")
        if isinstance(p.default, bool) or not isinstance(p.default, (int, float)):
            raise SignalError(f"signal {name!r}: parameter {p.name!r} needs a numeric default (e.g. {p.name}=20.0)")
        defaults.append((p.name, float(p.default)))
    return UserSignal(name, fn, tuple(defaults))


def probe_inputs(capacity: int, seed: int = 0) -> list[SignalInputs]:
    """Inputs a signal is checked on before a run: an empty history (a task's first attempt) and a full one."""
    rng = np.random.default_rng(seed)
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    first = SignalInputs(f32(0.0), f32(0.0), f32(0.0), f32(0.0), f32(0.0), jnp.asarray(20, jnp.int32),
                         jnp.zeros(capacity, jnp.float32), jnp.zeros(capacity, jnp.float32), jnp.asarray(1, jnp.int32))
    outcomes = (rng.random(capacity) < 0.5).astype(np.float32)
    full = SignalInputs(f32(1.0), f32(0.6), f32(0.4), f32(0.4), f32(-0.3), jnp.asarray(7, jnp.int32),
                        f32(rng.random(capacity)), f32(outcomes), jnp.asarray(3 * capacity, jnp.int32))
    return [first, full]


def check(signal: UserSignal, values: list[dict[str, float]], capacity: int) -> None:
    """SignalError unless the signal traces under jit, returns one floating-point number, and is finite on the
    probe inputs at each of its parameter points (values: one dict of parameters a point)."""
    name = signal.name
    for point in values:
        vec = jnp.asarray([point[n] for n in signal.param_names] or [0.0], jnp.float32)
        for inputs in probe_inputs(capacity):
            try:
                out = jax.eval_shape(lambda i, v: signal.fn(i, **{n: v[j] for j, n in enumerate(signal.param_names)}),
                                     inputs, vec)
            except jax.errors.ConcretizationTypeError as e:
                raise SignalError(f"signal {name!r}: it does not trace (a Python `if` or `bool()` on a traced value? "
                                  f"use jnp.where): {str(e).splitlines()[0]}") from None
            except Exception as e:  # noqa: BLE001
                raise SignalError(f"signal {name!r}: it fails on the engine's inputs: {type(e).__name__}: "
                                  f"{str(e).splitlines()[0] if str(e) else ''}") from None
            shape, dtype = getattr(out, "shape", None), getattr(out, "dtype", None)
            if shape not in ((), (1,)):
                raise SignalError(f"signal {name!r}: it must return one number (shape ()), got shape {shape}")
            if not jnp.issubdtype(dtype, jnp.floating):
                raise SignalError(f"signal {name!r}: it must return a floating-point number, got {dtype} "
                                  "(e.g. use jnp.mean, or .astype(jnp.float32))")
            value = float(jax.jit(signal.__call__)(inputs, vec).reshape(()))
            if not np.isfinite(value):
                raise SignalError(f"signal {name!r}: it returned {value} on the probe inputs at parameters "
                                  f"{point or '(none)'}; a signal must be finite")

"""The chapter-4 coupled system (TP-PEI condition) as a plain NumPy loop over one replication.

The reference the engine's speed is compared with: the same equations as imjax.core and
imjax.systems.coupled_arm (models.md §1.1-1.4, §3), one step at a time, in float64 NumPy.
"""

from __future__ import annotations

import math
import time

import numpy as np


def rbf_axis(lo: float, hi: float, k: int):
    """Centres and width of one RBF axis (models.md §1.1: activation 0.5 half-way between centres)."""
    return np.linspace(lo, hi, k), ((hi - lo) / (k - 1) / 2) / math.sqrt(2 * math.log(2))


def rbf_activation(x: float, axis) -> np.ndarray:
    """The axis' activations for input x, clipped to the axis' range first (§1.1)."""
    c, s = axis
    return np.exp(-((min(max(x, c[0]), c[-1]) - c) ** 2) / (2 * s * s))


def hand_position(q) -> np.ndarray:
    """The 2-D arm's hand (models.md §3.1): segments of 4, joint angles in degrees."""
    a, b = math.radians(q[0]), math.radians(q[0] + q[1])
    return 4 * np.array([math.cos(a) + math.cos(b), math.sin(a) + math.sin(b)])


def run_tp_pei(n_steps: int, seed: int = 0, centres=None, radius: float = 1.0) -> dict:
    rng = np.random.default_rng(seed)
    centres = np.asarray(centres if centres is not None else [(7.021, 2.908), (7.9, 0), (-5.374, 5.374), (5.6, 5.6),
                                                              (10, 3), (-10, 3), (6, 9), (-6, 9)], float)
    n_tasks, k, max_steps, window = 8, 10, 20, 40
    joint_axis = rbf_axis(0.0, 180.0, k)
    aw = np.zeros((n_tasks, 2, k * k))
    ab = np.zeros((n_tasks, 2))
    cw = np.zeros((n_tasks, k * k))
    q_sel = np.zeros(n_tasks)
    tp = np.zeros(n_tasks)
    hist = np.zeros((n_tasks, 2 * window))
    count = np.zeros(n_tasks, int)
    gamma, lrc, lra, noise, tau, alpha, lr_p = 0.9, 0.08, 0.8, 0.1, 0.008, 0.35, 0.05

    def feats(q):
        return np.outer(rbf_activation(q[0], joint_axis), rbf_activation(q[1], joint_axis)).ravel()

    hand = hand_position

    def start(task):
        while True:
            q = rng.uniform(0, 180, 2)
            if np.sum((hand(q) - centres[task]) ** 2) > radius**2:
                return q

    def draw():
        z = (q_sel - q_sel.max()) / tau
        p = np.exp(z) / np.exp(z).sum()
        return int(rng.choice(n_tasks, p=p))

    task = draw()
    q = start(task)
    t = 0
    successes = 0
    t0 = time.perf_counter()
    for _ in range(n_steps):
        f = feats(q)
        o = 1 / (1 + np.exp(-(ab[task] + aw[task] @ f)))
        on = np.clip(o + rng.uniform(-noise, noise, 2), 0, 1)
        q2 = np.clip(q + (2 * on - 1) * 25.0, 0, 180)
        reached = np.sum((hand(q2) - centres[task]) ** 2) <= radius**2
        t += 1
        timeout = (not reached) and t >= max_steps
        v, v2 = cw[task] @ f, cw[task] @ feats(q2)
        delta = float(reached) + (0.0 if reached else gamma * v2) - v
        g = (on - o) * o * (1 - o)
        aw[task] += lra * delta * g[:, None] * f[None, :]
        ab[task] += lra * delta * g
        cw[task] += lrc * delta * f
        q = q2
        if reached or timeout:
            out = float(reached)
            p0 = tp[task]
            tp[task] += lr_p * (out - p0)
            hist[task, count[task] % (2 * window)] = abs(out - p0)
            count[task] += 1
            if count[task] >= 2 * window:
                ages = (count[task] - 1 - np.arange(2 * window)) % (2 * window)
                signal = abs(hist[task][ages >= window].mean() - hist[task][ages < window].mean())
            else:
                signal = 0.0
            q_sel[task] += alpha * (signal - q_sel[task])
            successes += int(reached)
            task = draw()
            q = start(task)
            t = 0
    seconds = time.perf_counter() - t0
    return {"steps": n_steps, "seconds": seconds, "steps_per_second": n_steps / seconds, "successes": successes}

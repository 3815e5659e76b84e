"""The chapter-4 coupled system (TP-PEI condition) as a plain NumPy loop over one replication.

The reference the engine's speed is compared with: the same equations as imjax.core and
imjax.systems.coupled_arm (models.md §1.1-1.4, §3), one step at a time, in float64 NumPy.
"""

from __future__ import annotations

import math
import time

import numpy as np


def run_tp_pei(n_steps: int, seed: int = 0, centres=None, radius: float = 1.0) -> dict:
    rng = np.random.default_rng(seed)
    centres = np.asarray(centres if centres is not None else [(7.021, 2.908), (7.9, 0), (-5.374, 5.374), (5.6, 5.6),
                                                              (10, 3), (-10, 3), (6, 9), (-6, 9)], float)
    n_tasks, k, max_steps, window = 8, 10, 20, 40
    c = np.linspace(0.0, 180.0, k)
    s = (180.0 / (k - 1) / 2) / math.sqrt(2 * math.log(2))
    aw = np.zeros((n_tasks, 2, k * k))
    ab = np.zeros((n_tasks, 2))
    cw = np.zeros((n_tasks, k * k))
    q_sel = np.zeros(n_tasks)
    tp = np.zeros(n_tasks)
    hist = np.zeros((n_tasks, 2 * window))
    count = np.zeros(n_tasks, int)
    gamma, lrc, lra, noise, tau, alpha, lr_p = 0.9, 0.08, 0.8, 0.1, 0.008, 0.35, 0.05

    def feats(q):
        a0 = np.exp(-((np.clip(q[0], 0, 180) - c) ** 2) / (2 * s * s))
        a1 = np.exp(-((np.clip(q[1], 0, 180) - c) ** 2) / (2 * s * s))
        return np.outer(a0, a1).ravel()

    def hand(q):
        a, ab_ = np.deg2rad(q[0]), np.deg2rad(q[0] + q[1])
        return 4 * np.array([math.cos(a) + math.cos(ab_), math.sin(a) + math.sin(ab_)])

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

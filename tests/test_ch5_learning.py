"""A chapter-5 smoke run that must show learning (models.md §4): CS, 2 replications, 2,000 trials of at
most 200 steps (~1.5 min on 2 CPU cores). The run is deterministic (fixed seed).

It runs the §1.2 variant whose actor biases learn (the earlier default): with the biases fixed at 0 (the
default, eq. 3.8) 2,000 trials show no rise (measured at 7091313: training success per goal +0.006,
−0.008, +0.019, −0.010; with spheres of radius 0.08, +0.03 to +0.13 in training and none in the tests),
a run too long for this suite. The full runs on the device show what the default learns (issue 42)."""

import numpy as np

from imjax.engine import run
from imjax.experiments import ch5


def test_success_on_a_sphere_rises_above_its_start():
    cfg = ch5.Ch5Config(systems=("CS",), replications=2, learning=ch5.Ch5Learning(actor_bias="learned"),
                        protocol=ch5.Ch5Protocol(trials=2000, trials_per_segment=250, test_trials_per_goal=20,
                                                 max_steps=200))
    m = run(ch5.build_plan(cfg), None, progress=False).metrics
    goals, success = m["trial_goal"], m["trial_success"]  # [reps, segments, trials]

    def rate(goal, segments):
        sel = goals[:, segments] == goal
        return success[:, segments][sel].mean()

    rise = [rate(g, slice(-2, None)) - rate(g, slice(0, 2)) for g in range(4)]  # last 500 vs first 500 trials
    best = int(np.argmax(rise))
    assert rise[best] > 0.12, rise
    test = m["test_success"].mean(axis=0)  # [tests, goals]
    assert test[-2:, best].max() > test[0, best] + 0.1, test[:, best]

"""The chapter-3 dopamine model (set-up 1, intrinsic, the SPEC's defaults) as a plain NumPy loop over one
replication: the reference `imjax bench ch3` compares the engine's speed with.

The same equations as envs/eye_arm.py and systems/dopamine.py (models.md §2.1-2.3), one step at a time,
in float64 NumPy: eye and arm actor-critics on 98 and 4,802 RBF features, the fovea and touch predictors
on 2 × 35 × 35 features trained by TD, one extra evaluation step where a trial ends.
"""

from __future__ import annotations

import time

import numpy as np

from imjax.bench.numpy_reference import hand_position as hand
from imjax.bench.numpy_reference import rbf_activation as _act
from imjax.bench.numpy_reference import rbf_axis as _axis


def run_intrinsic(n_steps: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    off7, ang7 = _axis(-7, 7, 7), _axis(0, 180, 7)
    off35, disp35 = _axis(-7, 7, 35), _axis(-25, 25, 35)
    sig = lambda z: 1 / (1 + np.exp(-z))  # noqa: E731
    gamma, lrc, lra, gp, lrp, re, cost = 0.9, 0.02, 0.2, 0.7, 0.00008, 15.0, 0.0001
    touch_d, fovea_d, mouth = 0.25, 0.65, (-4.0, -3.0, -1.3, -0.7)
    eye_aw, eye_ab, eye_cw = np.zeros((2, 98)), np.zeros(2), np.zeros(98)
    arm_aw, arm_ab, arm_cw = np.zeros((3, 4802)), np.zeros(3), np.zeros(4802)
    pw, pb = np.zeros((2, 2450)), np.zeros(2)

    def near(a, b, d):
        return float(np.sum((a - b) ** 2)) <= d * d

    def on_table(p):
        return -7 <= p[0] <= 0 and 0 <= p[1] <= 4

    def reset():
        food = np.array([rng.uniform(-7, 0), rng.uniform(0, 4)])
        while True:
            q = rng.uniform(0, 180, 2)
            if on_table(hand(q)) and not near(hand(q), food, touch_d):
                break
        while True:
            eye = np.array([rng.uniform(-7, 0), rng.uniform(0, 4)])
            if not near(food, eye, fovea_d):
                return q, eye, food

    def features(q, eye, food):
        fo, ho = food - eye, hand(q) - eye
        touch = float(near(hand(q), food, touch_d))
        seen = float(np.all(np.abs(fo) <= 7))
        grid = np.outer(_act(fo[0], off7), _act(fo[1], off7)).ravel() * seen
        x_eye = np.concatenate([(1 - touch) * grid, touch * grid])
        joint = np.outer(np.outer(_act(q[0], ang7), _act(q[1], ang7)).ravel(),
                         np.outer(_act(ho[0], off7), _act(ho[1], off7)).ravel()).ravel() * float(np.all(np.abs(ho) <= 7))
        return x_eye, np.concatenate([(1 - touch) * joint, touch * joint]), fo, touch

    def event_feat(offset, move):
        return np.concatenate([np.outer(_act(offset[i], off35), _act(move[i], disp35)).ravel() for i in range(2)])

    def act(x_eye, x_arm):
        o_e = sig(eye_ab + eye_aw @ x_eye)
        on_e = np.clip(o_e + rng.uniform(-0.02, 0.02, 2), 0, 1)
        o_a = sig(arm_ab + arm_aw @ x_arm)
        noise = rng.uniform(-0.2, 0.2, 3)
        grasp = o_a[2] + noise[2] > 0.5
        on_a = np.clip(o_a + noise, 0, 1)
        on_a[2] = float(grasp)
        return o_e, on_e, o_a, on_a, (2 * on_e - 1) * 8, (2 * on_a[:2] - 1) * 25, grasp

    def step(q, eye, food, held, grip, d_eye, d_q, grasp):
        eye2 = np.clip(eye + np.clip(d_eye, -8, 8), [-7, 0], [0, 4])
        h0 = hand(q)
        touching = near(h0, food, touch_d)
        takes, held2 = grasp and not held and touching, grasp and (held or touching)
        grip = food - h0 if takes else grip
        q2 = np.clip(q + d_q, 0, 180)
        h1 = hand(q2)
        food2 = h1 + grip if held2 else food
        eaten = held2 and mouth[0] <= food2[0] <= mouth[1] and mouth[2] <= food2[1] <= mouth[3]
        return q2, eye2, food2, held2, grip, eaten, not held2 and not on_table(food2), eye2 - eye, h1 - h0

    q, eye, food = reset()
    held, grip, t, pending, eaten_count, trials = False, np.zeros(2), 0, None, 0, 0
    t0 = time.perf_counter()
    for _ in range(n_steps):
        x_eye, x_arm, fo, touch = features(q, eye, food)
        o_e, on_e, o_a, on_a, d_eye, d_q, grasp = act(x_eye, x_arm)
        q2, eye2, food2, held2, grip2, eaten, fallen, m_eye, m_hand = step(q, eye, food, held, grip, d_eye, d_q, grasp)
        fp = np.stack([event_feat(fo, m_eye), event_feat(hand(q) - food, m_hand)])
        p_now = sig(pb + np.sum(pw * fp, axis=1))
        a_now = np.array([float(near(food, eye, fovea_d)), touch])
        if pending is not None:  # the previous step's predictor update
            d = a_now + gp * p_now - pending[1]
            pw += lrp * d[:, None] * pending[0]
            pb += lrp * d
        t += 1
        x_eye2, x_arm2, fo2, touch2 = features(q2, eye2, food2)
        achieved = np.array([float(near(food2, eye2, fovea_d)), touch2])
        r = re * eaten - cost * grasp + np.sum(np.maximum(0, achieved - p_now))
        end, done = eaten or fallen, eaten or fallen or t >= 40
        for aw, ab, cw, x, x2, o, on in ((eye_aw, eye_ab, eye_cw, x_eye, x_eye2, o_e, on_e),
                                         (arm_aw, arm_ab, arm_cw, x_arm, x_arm2, o_a, on_a)):
            delta = r + (0 if end else gamma * (cw @ x2)) - cw @ x
            g = (on - o) * o * (1 - o)
            aw += lra * delta * g[:, None] * x[None, :]
            ab += lra * delta * g
            cw += lrc * delta * x
        if done:  # this step's update: 0 after a world event, else one extra evaluation-only step
            *_, d_eye_x, d_q_x, grasp_x = act(x_eye2, x_arm2)
            *_, m_eye_x, m_hand_x = step(q2, eye2, food2, held2, grip2, d_eye_x, d_q_x, grasp_x)
            p_next = 0.0 if end else sig(pb + np.sum(pw * np.stack([event_feat(fo2, m_eye_x),
                                                                     event_feat(hand(q2) - food2, m_hand_x)]), axis=1))
            d = achieved + gp * p_next - p_now
            pw += lrp * d[:, None] * fp
            pb += lrp * d
            eaten_count, trials = eaten_count + eaten, trials + 1
            (q, eye, food), held, grip, t, pending = reset(), False, np.zeros(2), 0, None
        else:
            q, eye, food, held, grip, pending = q2, eye2, food2, held2, grip2, (fp, p_now)
    seconds = time.perf_counter() - t0
    return {"steps": n_steps, "seconds": seconds, "steps_per_second": n_steps / seconds, "trials": trials,
            "eaten": int(eaten_count)}

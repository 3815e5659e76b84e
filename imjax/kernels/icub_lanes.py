"""The iCub step's pieces in lane form for the step kernel (kernels/ch5_step.py; Pallas' Triton backend: arrays of
power-of-two sizes, values from the lane index, no slicing): the closed-form fingertips and touches
(robots/icub_fk, one [R] vector per matrix entry), level 1's learning from an event in pixel chunks
(core/goal_formation, §5.2-5.3), and a step's random numbers from the replication's key (kernels/threefry, as
GoalExpertSystem.train_step draws them with jax.random)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from imjax.core import goal_formation
from imjax.envs import icub_reach
from imjax.kernels import lanes, threefry

N_JOINTS = icub_reach.N_ARM_JOINTS


# -- the closed-form kinematics (robots/icub_fk.site_position, one [R] vector per entry) ---------------------
def _mul(a, b):
    """a · b, a and b a Python float (a constant of the chain) or an array; products with 0 and 1 folded."""
    if isinstance(a, float) and isinstance(b, float):
        return a * b
    if isinstance(a, float) or isinstance(b, float):
        c, x = (a, b) if isinstance(a, float) else (b, a)
        return 0.0 if c == 0.0 else x if c == 1.0 else c * x
    return a * b


def _sum(*terms):
    terms = [t for t in terms if not (isinstance(t, float) and t == 0.0)]
    if not terms:
        return 0.0
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def _matvec(m, v):
    return [_sum(*(_mul(m[i][j], v[j]) for j in range(3))) for i in range(3)]


def _matmul(a, b):
    return [[_sum(*(_mul(a[i][k], b[k][j]) for k in range(3))) for j in range(3)] for i in range(3)]


def _constant(a) -> list:
    return [[float(x) for x in row] for row in a] if a.ndim == 2 else [float(x) for x in a]


def chain_site_rows(chain, angle_of) -> list:
    """[x, y, z] of the chain's site (icub_fk.site_position, the same products) for the configurations whose joint
    angle of qpos entry i is angle_of(i) (an [R] vector)."""
    eye = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    rot, pos = eye, [0.0, 0.0, 0.0]
    for i in range(chain.body_pos.shape[0]):
        pos = [_sum(p, d) for p, d in zip(pos, _matvec(rot, _constant(chain.body_pos[i])))]
        rot = _matmul(rot, _constant(chain.body_rot[i]))
        if chain.qpos_index[i] < 0:
            continue
        joint_pos = _constant(chain.joint_pos[i])
        anchor = [_sum(p, d) for p, d in zip(pos, _matvec(rot, joint_pos))]
        angle = angle_of(int(chain.qpos_index[i])) - float(chain.qpos0[i])
        sin, one_minus_cos = jnp.sin(angle), 1.0 - jnp.cos(angle)
        x, y, z = (float(a) for a in chain.joint_axis[i])
        k = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]  # Rodrigues: I + sin θ K + (1 - cos θ) K²
        k2 = [[sum(k[a][c] * k[c][b] for c in range(3)) for b in range(3)] for a in range(3)]
        turn = [[_sum(eye[a][b], _mul(k[a][b], sin), _mul(k2[a][b], one_minus_cos)) for b in range(3)] for a in range(3)]
        rot = _matmul(rot, turn)
        pos = [_sum(a, _mul(-1.0, d)) for a, d in zip(anchor, _matvec(rot, joint_pos))]
    return [_sum(p, d) for p, d in zip(pos, _matvec(rot, _constant(chain.site_pos)))]


def closed_form_touch_rows(chains, configs, sphere_rows, radius: float, n_spheres: int) -> jnp.ndarray:
    """[R, L] int32 touches (touch_rows' layout) of the configurations configs [R, 8] by the closed form of the two
    arms' chains (icub_fk.ClosedFormFK.chains), sphere_rows [4, L] the lanes' sphere centres (sphere_lanes)."""
    n_lanes = sphere_rows.shape[1]
    column = lax.iota(jnp.int32, configs.shape[1])[None, :]
    angle_of = lambda i: jnp.sum(jnp.where(column == i, configs, 0.0), axis=1)  # noqa: E731
    tips = [chain_site_rows(c, angle_of) for c in chains]  # per arm [x, y, z], each [R] (or a constant)
    lane = lax.iota(jnp.int32, n_lanes)[None, :]
    right = lane < n_spheres
    squared = 0.0
    for d in range(3):
        tip = jnp.where(right, tips[0][d][:, None], tips[1][d][:, None])
        centre = jnp.sum(jnp.where(lax.iota(jnp.int32, 4)[:, None] == d, sphere_rows, 0.0), axis=0)[None, :]
        squared = squared + (tip - centre) ** 2
    return ((jnp.sqrt(squared) < radius) & (lane < 2 * n_spheres)).astype(jnp.int32)


# -- level 1 and the random numbers -----------------------------------------------------------------------
def level1_event(n_chunks: int, n_rows: int, irv_w, irv_v, maps, lit, goal, gate, goal_active):
    """(matched, winner, erm_from_irv, formed [G]) of a step whose lit spheres `lit` [S] make an event (the level1 of
    EventGoals.step, §5.2-5.3): the event map is the union of their maps; the selected goal is matched against it
    with level 1 as it was; then the IR-V winner and, where `gate` (GRAIL, not a given goal), core/goal_formation.learn
    on the refs irv_w, irv_v ([NC, G, C], written in place); erm_from_irv and formed of level 1 after it. Four passes
    over the pixel chunks: the map's size and the match, the winner's sums, v's update (and the winner's new row's
    norm), w's winning row."""
    f32 = jnp.float32
    row_g = lax.iota(jnp.int32, n_rows)

    def union(c):  # [C]: the event map's chunk c (vision.event_map)
        return jnp.max(jnp.where(lit[:, None], maps[c], 0.0), axis=0)

    def size_and_match(c, carry):
        count, match = carry
        m = union(c)
        erm = irv_v[c, goal] + goal_formation.MAP_WEIGHT * m  # goal_formation.erm_activation, the goal's row
        return count + jnp.sum(m), jnp.maximum(match, jnp.max((erm > goal_formation.MATCH_THRESHOLD).astype(jnp.int32)))

    count, match = lax.fori_loop(0, n_chunks, size_and_match, (jnp.zeros((), f32), jnp.zeros((), jnp.int32)))
    norm = jnp.sqrt(count)  # goal_formation.normalised: x = map / ||map||
    denom = jnp.where(norm > 0, norm, 1.0)

    def sums(c, dots):
        return dots + jnp.sum(irv_w[c] * (union(c) / denom)[None, :], axis=1)

    dots = lax.fori_loop(0, n_chunks, sums, jnp.zeros((n_rows,), f32))
    scores = jnp.where(goal_active, dots, -jnp.inf)
    winner = lanes.first_true(scores == jnp.max(scores))
    is_winner = row_g == winner
    pre = is_winner.astype(f32) - 1.0 / jnp.sum(goal_active.astype(f32))  # 1/n_goals of the active units
    hebb = goal_formation.HEBB_LR * pre

    def learn_v(c, carry):
        sumsq, v_max, erm = carry
        m = union(c)
        x = m / denom
        r = irv_w[c, winner] + goal_formation.WTA_LR * x  # the winner's row before its normalisation
        v = irv_v[c]
        post = goal_formation.MAP_WEIGHT * x + jnp.sum(jnp.where(is_winner[:, None], v, 0.0), axis=0)
        v = jnp.where(gate, jnp.clip(v + hebb[:, None] * post[None, :], 0.0, goal_formation.V_MAX), v)
        irv_v[c] = v
        v_winner = jnp.sum(jnp.where(is_winner[:, None], v, 0.0), axis=0)
        return (sumsq + jnp.sum(r * r), jnp.maximum(v_max, jnp.max(v, axis=1)),
                jnp.maximum(erm, jnp.max(jnp.where(m > 0, v_winner, 0.0))))

    zero = jnp.zeros((), f32)
    sumsq, v_max, erm = lax.fori_loop(0, n_chunks, learn_v, (zero, jnp.zeros((n_rows,), f32), zero))
    row_norm = jnp.sqrt(sumsq)
    row_denom = jnp.where(row_norm > 0, row_norm, 1.0)

    def learn_w(c, carry):
        w = irv_w[c, winner]
        irv_w[c, winner] = jnp.where(gate, (w + goal_formation.WTA_LR * (union(c) / denom)) / row_denom, w)
        return carry

    lax.fori_loop(0, n_chunks, learn_w, 0)
    return match > 0, winner, erm, (v_max >= goal_formation.FORMATION_THRESHOLD).astype(jnp.int32)


def draw_randoms(k1, k2, lo, hi, n_candidates: int, n_light: int):
    """step_randoms in lane form from the raw key (k1, k2): (normal [4], uniforms [2], start candidates [C, 8],
    lighting uniforms [n_light]), the same numbers bit for bit (kernels/threefry)."""
    k_noise, k_next = threefry.split_at(k1, k2, 1), threefry.split_at(k1, k2, 2)
    k_goal, k_expert, k_start = (threefry.split_at(*k_next, i) for i in range(3))
    first = jnp.zeros((), jnp.uint32)
    uniforms = lanes.vector(threefry.uniform_at(*k_goal, first), threefry.uniform_at(*k_expert, first))
    normal = threefry.normal_at(*k_noise, lax.iota(jnp.uint32, N_JOINTS))
    # world.start_candidates: u [C, 4] row-major, candidate c's joint j at u[c, j % 4], scaled to the limits
    counters = (lax.iota(jnp.uint32, n_candidates)[:, None] * N_JOINTS
                + lax.iota(jnp.uint32, 2 * N_JOINTS)[None, :] % N_JOINTS)
    candidates = lo[None, :] + threefry.uniform_at(*k_start, counters) * (hi - lo)[None, :]
    light = threefry.uniform_at(*threefry.split_at(*k_noise, 1), lax.iota(jnp.uint32, n_light))  # fold_in(k_noise, 1)
    return normal, uniforms, candidates, light

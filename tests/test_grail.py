"""GRAIL (systems/grail.py, models.md §5.1-5.5): a touch lights a sphere as its schedule says, the event is
matched against the selected goal and then learnt by level 1; a goal not yet formed learns nothing at levels
2-4 and explores with a uniformly drawn expert; a formed goal's match is the reward of every level; a test
of a sphere selects the goal that matches it. Worked on one replication, by hand."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax.core import goal_formation as gf
from imjax.envs import icub_reach
from imjax.experiments import ch5, ch6
from imjax.systems import grail
from tests.test_ch5_system import _touching_configuration

CFG = ch6.Ch6Config(systems=("GRAIL", "GRAIL4G"), replications=1,
                    protocol=ch5.Ch5Protocol(trials=10, trials_per_segment=10, test_trials_per_goal=2, max_steps=50))


@pytest.fixture(scope="module")
def g():
    """The run's one system: GRAIL's shapes (10 goal units, 4 + 4 experts) hold GRAIL4G too."""
    return ch6.build_system(CFG)


@pytest.fixture(scope="module")
def compiled(g):
    """GRAIL's init, train step and a start touching sphere 2 with the left arm, each compiled once."""
    return {"init": jax.jit(g.init), "step": jax.jit(g.train_step),
            "q": _touching_configuration(g.world, 1, icub_reach.LEFT)}


def formed_memory(goals: grail.EventGoals, key, pairs):
    """A level-1 memory where goal unit u holds sphere s's pattern (v = 0.3 on its pixels) for (u, s) in pairs."""
    mem = goals.init(key, gf.N_GOALS)
    v = mem.goals.v
    for u, s in pairs:
        v = v.at[u].set(jnp.where(goals.maps[s], gf.V_MAX, 0.0))
    return mem._replace(goals=mem.goals._replace(v=v))


def test_the_settings_are_variants_of_one_group():
    """GRAIL4G, 16/32 experts, DS and CS are Variants of one group's shapes (§5.4-5.5): the goal units and
    experts that take part, each expert's arm, decoupled or not, the signal, goals given or formed."""
    cfg = ch6.Ch6Config(systems=("GRAIL", "DS", "CS", "GRAIL4G", "GRAIL16Ex", "GRAIL32Ex"))
    spec = ch6.group_spec(cfg)
    assert (spec.n_goals, spec.experts_per_arm, spec.n_experts) == (10, 16, 32)
    v = {s: grail.system_variant(spec, s) for s in cfg.systems}
    assert [int(v[s].goal_mask.sum()) for s in cfg.systems] == [10, 4, 4, 4, 10, 10]
    assert [int(v[s].expert_mask.sum()) for s in cfg.systems] == [8, 8, 4, 8, 16, 32]
    right, left = icub_reach.RIGHT, icub_reach.LEFT
    np.testing.assert_array_equal(np.flatnonzero(v["GRAIL"].expert_mask), [0, 1, 2, 3, 16, 17, 18, 19])
    np.testing.assert_array_equal(v["GRAIL"].expert_arms[[0, 3, 16, 19]], [right, right, left, left])
    np.testing.assert_array_equal(np.flatnonzero(v["CS"].expert_mask), [0, 1, 2, 3])  # goal g's own expert g
    np.testing.assert_array_equal(v["CS"].expert_arms[:4], spec.goal_arms)
    assert [bool(v[s].decoupled) for s in ("GRAIL", "DS", "CS")] == [True, True, False]
    assert [bool(v[s].given_goals) for s in ("GRAIL", "DS", "CS")] == [False, True, True]
    assert bool(grail.system_variant(spec, "GRAIL_PE").pe_signal) and not bool(v["GRAIL"].pe_signal)
    with pytest.raises(ValueError, match="do not fit"):
        ch6.ge.GoalExpertSpec(goal_arms=(0,) * 4, max_steps=1, pei_window=1).variant_of(4, 8, True, "PEI", False)
    plan = ch6.build_plan(dataclasses.replace(cfg, replications=1))
    assert list(plan.groups) == ["all"] and plan.n_rows == 6


def test_each_sphere_has_its_own_event_map(g):
    maps = np.asarray(g.goals.maps)
    assert maps.shape == (4, 4800) and (maps.sum(axis=1) > 100).all()
    assert (maps[:, None] & maps[None]).sum(axis=2)[~np.eye(4, dtype=bool)].max() < 0.1 * maps.sum(axis=1).min()


def test_a_touch_lights_the_sphere_matches_the_goal_then_level_1_learns(g):
    goals = g.goals
    mem = formed_memory(goals, jax.random.key(0), [(3, 1)])  # unit 4 holds sphere 2's pattern
    touches = jnp.zeros((2, 4), bool).at[icub_reach.LEFT, 1].set(True)
    step = jax.jit(goals.step)
    achieved, ends, new, rec = step(mem, touches, icub_reach.LEFT, jnp.int32(3), jax.random.key(1), jnp.array(True))
    assert bool(achieved) and bool(ends)
    assert int(rec["sphere"]) == 1 and int(rec["lit"]) == 1 and int(new.spheres.lit_count[1]) == 1
    # level 1 learnt from the event: one presentation of sphere 2's map (core/goal_formation.learn)
    expected, winner = gf.learn(mem.goals, goals.maps[1].astype(jnp.float32))
    np.testing.assert_allclose(new.goals.v, expected.v, rtol=1e-6)
    assert int(rec["winner"]) == int(winner)
    # another goal unit does not match this event; the other arm's touch is not the moving arm's
    achieved, ends, _, _ = step(mem, touches, icub_reach.LEFT, jnp.int32(2), jax.random.key(1), jnp.array(True))
    assert not bool(achieved) and bool(ends)
    achieved, ends, same, rec = step(mem, touches, icub_reach.RIGHT, jnp.int32(3), jax.random.key(1), jnp.array(True))
    assert not bool(achieved) and not bool(ends) and int(rec["lit"]) == 0 and int(rec["sphere"]) == -1
    np.testing.assert_array_equal(same.goals.v, mem.goals.v)


def test_the_schedule_decides_what_a_touch_does():
    """§5.5: a sphere not there yet cannot be touched; one not yet active ends the trial without an event;
    one lit with probability 0 never lights; one limited to K lightings stops after K."""
    sched = icub_reach.SphereSchedule(appears_at=(0, 100, 0, 0), active_from=(0, 0, 100, 0),
                                      light_probability=(1.0, 1.0, 1.0, 0.0), light_limit=(2, 0, 0, 0))
    goals = grail.EventGoals(np.ones((4, 60, 80), bool), sched)
    mem = goals.init(jax.random.key(0), gf.N_GOALS)
    step = jax.jit(goals.step)
    right = icub_reach.RIGHT
    for sphere, ends, lit in ((1, False, 0), (2, True, 0), (3, True, 0)):
        touches = jnp.zeros((2, 4), bool).at[right, sphere].set(True)
        _, e, _, rec = step(mem, touches, right, jnp.int32(0), jax.random.key(2), jnp.array(True))
        assert (bool(e), int(rec["lit"])) == (ends, lit), sphere
    touches = jnp.zeros((2, 4), bool).at[right, 0].set(True)
    lit = []
    for _ in range(3):
        _, _, mem, rec = step(mem, touches, right, jnp.int32(0), jax.random.key(2), jnp.array(True))
        lit.append(int(rec["lit"]))
        mem = goals.next_trial(mem, jnp.array(True))
    assert lit == [1, 1, 0] and int(mem.trials) == 3
    assert not bool(mem.spheres.present[1])
    mem = goals.next_trial(mem._replace(trials=jnp.int32(99)), jnp.array(True))
    assert bool(mem.spheres.present[1])  # appears at trial 100


def _state_at(g, compiled, memory, goal, expert):
    """A GRAIL state whose left arm (expert 7 of 8) touches sphere 2, with the given memory and goal."""
    p = ch6.params_of(CFG, "GRAIL")
    st = compiled["init"](jax.random.key(0), p)
    learns = g.goals.learns(memory, goal)
    return p, st._replace(arms=icub_reach.ArmsState(jnp.asarray(compiled["q"]), jnp.zeros(8)), memory=memory,
                          trial=st.trial._replace(goal=jnp.int32(goal), expert=jnp.int32(expert),
                                                  p_start=jnp.float32(0.0), learns=learns))


def test_a_trial_of_an_unformed_goal_learns_only_at_level_1(g, compiled):
    """§5.4: before a goal is formed, selections have no effect except which expert explores."""
    mem = g.goals.init(jax.random.key(0), gf.N_GOALS)
    p, st = _state_at(g, compiled, mem, goal=5, expert=6)
    assert not bool(st.trial.learns)
    out = compiled["step"](st, p)
    assert int(out.trials_done) == 1 and int(out.block.success[0]) == 0 and int(out.block.record["lit"][0]) == 1
    for name in ("goal_q", "expert_q", "tp", "competence"):
        np.testing.assert_array_equal(getattr(out, name), getattr(st, name), err_msg=name)
    np.testing.assert_array_equal(out.history.count, st.history.count)
    for a, b in zip(jax.tree.leaves(out.experts), jax.tree.leaves(st.experts)):
        np.testing.assert_array_equal(a, b)
    assert float(jnp.abs(out.memory.goals.v - mem.goals.v).sum()) > 0  # level 1 learnt from the event
    # an unformed goal draws its expert uniformly even where its selector row prefers one
    expert_q = jnp.zeros((10, 8)).at[5, 2].set(10.0)
    draw = jax.jit(jax.vmap(lambda k, m: g._new_trial(k, st.arms, jnp.eye(10)[5], expert_q, st.tp, p, memory=m)[1].expert,
                            in_axes=(0, None)))
    keys = jax.random.split(jax.random.key(1), 40)
    assert len(set(np.asarray(draw(keys, mem)).tolist())) > 4
    formed = formed_memory(g.goals, jax.random.key(0), [(5, 1)])
    assert set(np.asarray(draw(keys, formed)).tolist()) == {2}  # formed: the selector's choice (τ = 0.05)


def test_a_matched_formed_goal_rewards_every_level(g, compiled):
    mem = formed_memory(g.goals, jax.random.key(0), [(5, 1)])
    p, st = _state_at(g, compiled, mem, goal=5, expert=6)
    assert bool(st.trial.learns)
    out = compiled["step"](st, p)
    assert int(out.block.success[0]) == 1
    np.testing.assert_allclose(out.expert_q, np.zeros((10, 8)) + np.eye(10)[5][:, None] * np.eye(8)[6] * 0.35, rtol=1e-6)
    np.testing.assert_allclose(out.tp, np.eye(10)[5] * 0.05, rtol=1e-6)  # TP's teaching input: the match
    np.testing.assert_allclose(out.competence, np.eye(8)[6] * 0.0005, rtol=1e-6)
    assert int(out.history.count[5]) == 1


def test_a_test_selects_the_goal_that_matches_each_sphere(g, compiled):
    mem = formed_memory(g.goals, jax.random.key(0), [(7, 0), (2, 2)])
    unit, valid = jax.jit(g.goals.test_goals)(mem)
    np.testing.assert_array_equal(valid, [True, False, True, False])
    assert int(unit[0]) == 7 and int(unit[2]) == 2
    summary = g.goals.summary(mem)
    np.testing.assert_array_equal(summary["sphere_test_goal"], [7, -1, 2, -1])
    peaks = np.asarray(summary["goal_erm_peak"])
    assert peaks[7, 0] > gf.MATCH_THRESHOLD and peaks[7, 2] < gf.MATCH_THRESHOLD  # its own sphere only
    p = ch6.params_of(CFG, "GRAIL")
    st = compiled["init"](jax.random.key(0), p)._replace(memory=mem)
    rate = jax.jit(lambda s: g.test_success(s, jax.random.key(3), p, 2))(st)
    assert rate.shape == (4,) and float(rate[1]) == 0.0 and float(rate[3]) == 0.0  # no goal: 0


def test_pe_systems_use_their_own_temperature():
    assert float(ch6.params_of(CFG, "GRAIL_PE").tau_goal) == pytest.approx(0.01)
    assert float(ch6.params_of(CFG, "GRAIL").tau_goal) == pytest.approx(0.008)
    with pytest.raises(ValueError, match="PEI"):
        ch6.ge.GoalExpertSpec(goal_arms=(0,), max_steps=1, pei_window=1, signal="TD")


def test_ds_and_cs_refuse_a_sphere_schedule():
    from imjax.config import ConfigError

    with pytest.raises(ConfigError, match="DS and CS"):
        ch6.Ch6Config(systems=("DS",), world=ch6.Ch6World(light_probability=(1.0, 0.5, 1.0, 1.0))).validate()
    with pytest.raises(ConfigError, match="one entry per sphere"):
        ch6.Ch6World(light_limit=(0, 10)).validate()

"""Chapter 6's systems as one vmapped group (experiments/ch6.py, docs/decisions.md): a system inside the
group's larger shapes (its Variant) takes exactly the trials it takes alone. Compile-bound, so it runs in
the main test process (tests/conftest.py), not in test_grail.py's background worker."""

import dataclasses

import jax
import numpy as np

from imjax.engine.runner import SegmentRunner
from imjax.experiments import ch5, ch6
from imjax.systems import grail
from imjax.systems import icub_goal_expert as ge


def test_a_padded_system_runs_as_its_own():
    """A system inside larger shapes (GRAIL32Ex's: 10 goal units, 16 + 16 experts) takes the same trials as in
    its own (4 goals, 4 + 4 experts): the selectors skip the units outside its Variant (P = 0), which keep
    their initial values."""
    cfg = ch6.Ch6Config(systems=("GRAIL32Ex", "GRAIL4G", "DS", "CS"), replications=1,
                        world=ch6.Ch6World(sphere_radius=0.1),  # large spheres: touched, so level 1 learns
                        protocol=ch5.Ch5Protocol(trials=6, trials_per_segment=6, test_trials_per_goal=0, max_steps=50))
    names = cfg.systems[1:]
    padded = _segments(ch6.build_plan(cfg))
    # the others without GRAIL32Ex: their group's shapes are their own (4 goals × 4 + 4 experts)
    small = dataclasses.replace(cfg, systems=names)
    assert (ch6.group_spec(small).n_goals, ch6.group_spec(small).n_experts) == (4, 8)
    alone = _segments(ch6.build_plan(small))
    v_all = {n: grail.system_variant(ch6.group_spec(cfg), n) for n in names}
    for j, name in enumerate(names):
        a, b, v = {k: x[j + 1] for k, x in padded.items()}, {k: x[j] for k, x in alone.items()}, v_all[name]
        for key in ("trial_goal", "trial_success", "trial_steps", "trial_sphere", "sphere_test_goal", "trial_lit",
                    "trial_winner"):  # GRAIL4G's IR-V is its own 4 units (goal_formation.GoalMemory.active)
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name} {key}")
        experts = np.flatnonzero(v.expert_mask)  # the padded layout's expert k is the alone system's k-th
        np.testing.assert_array_equal(experts[b["trial_expert"]], a["trial_expert"], err_msg=name)
        n_goals = int(v.goal_mask.sum())
        np.testing.assert_allclose(a["expert_q"][:, :n_goals, experts], b["expert_q"][:, :n_goals, :len(experts)],
                                   rtol=1e-6, err_msg=name)
        assert not a["expert_q"][..., np.flatnonzero(~v.expert_mask)].any()  # never chosen, never learnt
    assert padded["trial_lit"][names.index("GRAIL4G") + 1].sum() >= 2  # events reached GRAIL4G's level 1


def _segments(plan, with_state=False):
    """Every segment's metrics by row, stacked along a segment axis (and with_state: the final state's arrays,
    as state_0, state_1, ...)."""
    runner = SegmentRunner(plan)
    state = runner.initial_state()
    out = []
    for k in range(plan.n_segments):
        state, m = runner.segment(state, k)
        out.append(runner.rows_of(m))
    metrics = {key: np.stack([o[key] for o in out], axis=1) for key in out[0]}
    if with_state:
        metrics.update({f"state_{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(state))})
    return metrics


def test_skipping_level_1_in_quiet_steps_changes_no_array(monkeypatch):
    """Level 1 (event map, matching, learning) runs for only the replications that see an event in a step
    (replications.only_where), and steps in which no trial ends skip a trial's end (its selector, TP, history and
    record updates and the next trial's draw with its start candidates' kinematics: a 0-or-1-iteration loop on
    whether any replication of the engine's vmapped group has one, icub_goal_expert.TRIAL_END_SKIP): the
    same metrics and final state (IR-V and ER-M weights included), bit for bit, as computing both for every
    replication in every step; the run has events (lit trials), trial ends and quiet steps. At XLA's default
    optimisation level, the runs': the whole suite runs it in its background worker (tests/conftest.py), since
    with LLVM's optimisation off (the main process's MAIN_XLA_FLAGS) the two programs round some arm angles
    differently in the last bit (measured: 8 of the final state's 24, 1.2e-7 rad)."""
    cfg = ch6.Ch6Config(systems=("GRAIL",), replications=3, world=ch6.Ch6World(sphere_radius=0.1),  # touched often
                        protocol=ch5.Ch5Protocol(trials=8, trials_per_segment=8, test_trials_per_goal=0, max_steps=150))
    # no test phase: both skips are in train_step alone (test_success computes level 1 its own way)
    skipping = _segments(ch6.build_plan(cfg), with_state=True)
    assert ch6.build_system(cfg).trial_end_skip  # on the CPU both skips are on by default
    monkeypatch.setattr(grail, "QUIET_STEP_SKIP", False)
    monkeypatch.setattr(ge, "TRIAL_END_SKIP", False)
    assert not ch6.build_system(cfg).goals.quiet_step_skip and not ch6.build_system(cfg).trial_end_skip
    every_step = _segments(ch6.build_plan(cfg), with_state=True)
    assert 0 < skipping["trial_lit"].sum() < skipping["trial_steps"].sum()
    for key in every_step:
        np.testing.assert_array_equal(skipping[key], every_step[key], err_msg=key)


def test_a_replication_whose_params_name_no_variant_is_the_goals_own_system():
    """GoalExpertSystem.init hands the goals its params' Variant as it is: with none, EventGoals' memory is a
    GRAIL replication's (goals formed, not given), not the spec's own DS-like variant."""
    cfg = ch6.Ch6Config(systems=("GRAIL",), replications=1,
                        protocol=ch5.Ch5Protocol(trials=2, trials_per_segment=2, test_trials_per_goal=0, max_steps=10))
    init, key = jax.jit(ch6.build_system(cfg).init), jax.random.key(0)  # jitted: eager, its ops compile one by one
    assert not bool(init(key, ch5.params_of(cfg)).memory.given)
    assert bool(init(key, ch6.params_of(cfg, "DS")).memory.given)


def test_the_bench_from_a_run_refuses_a_directory_without_a_chapter_6_checkpoint(tmp_path):
    """`imjax bench ch6 --from-run DIR` names what is missing before it compiles anything."""
    import pytest

    from imjax.bench import ch6 as bench

    with pytest.raises(SystemExit, match="checkpoint.npz does not exist"):
        bench.run_state_steps(tmp_path, 10)
    (tmp_path / "checkpoint.npz").write_bytes(b"")
    (tmp_path / "config.toml").write_text('experiment = "ch5"\n')
    with pytest.raises(SystemExit, match="not a chapter-6 run"):
        bench.run_state_steps(tmp_path, 10)
    (tmp_path / "config.toml").write_text('experiment = "ch6"\nsystems = ["GRAIL"]\nreplications = 1\n')
    np.savez(tmp_path / "checkpoint.npz", fingerprint=np.asarray("another config's"))
    with pytest.raises(SystemExit, match="belongs to another config"):
        bench.run_state_steps(tmp_path, 10)


def test_a_counterbalanced_replication_equals_the_config_that_swaps_the_two_spheres():
    """§5.5 exp. 3's counterbalanced roles (world.counterbalance): the odd-numbered replications' two spheres trade
    schedule entries (positions fixed), so such a replication takes the same trials, bit for bit, as the same
    replication of a config whose schedule lists the two entries the other way round; the even ones are as
    configured. Large spheres, stochastic lighting (p = 0.5 against 1) so that lighting differs by sphere."""
    protocol = ch5.Ch5Protocol(trials=6, trials_per_segment=6, test_trials_per_goal=0, max_steps=60)
    world = dict(sphere_radius=0.1, light_limit=(0, 0, 0, 0))
    cfg = ch6.Ch6Config(systems=("GRAIL",), replications=2, protocol=protocol,
                        world=ch6.Ch6World(light_probability=(1.0, 0.5, 1.0, 1.0), counterbalance=(0, 1), **world))
    direct = dataclasses.replace(cfg, world=ch6.Ch6World(light_probability=(0.5, 1.0, 1.0, 1.0), **world))
    table = ch6.replication_table(cfg)
    assert [r["roles"] for r in table] == ["as configured", grail.SWAPPED] and "roles" not in ch6.replication_table(direct)[0]
    mixed, swapped = _segments(ch6.build_plan(cfg)), _segments(ch6.build_plan(direct))
    for key in mixed:
        np.testing.assert_array_equal(mixed[key][1], swapped[key][1], err_msg=key)
    assert mixed["trial_lit"][1].sum() > 0  # events happened
    assert not np.array_equal(mixed["trial_lit"][0], swapped["trial_lit"][0]) or not np.array_equal(
        mixed["trial_sphere"][0], swapped["trial_sphere"][0])  # replication 0 keeps the configured roles
    with __import__("pytest").raises(ch6.ConfigError, match="counterbalance"):
        ch6.Ch6World(counterbalance=(1, 1)).validate()

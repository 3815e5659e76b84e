"""Chapter 6 on the engine (experiments/ch6.py, models.md §5.5): a smoke run of experiment 2's schedule
(sphere 3 lights only from trial 20, sphere 4 appears at trial 40) through `imjax run` and its report; the
schedule holds in the recorded trials, and the compact metrics are the run's, without loss."""

import json

import numpy as np

from imjax.config import dumps_toml, to_dict
from imjax.engine import io, store
from imjax.experiments import registry
from imjax.experiments.runs import report, run_config


class Args:
    resume, overwrite, max_segments, max_seconds, no_progress, no_report = False, False, None, None, True, True

    def __init__(self, out):
        self.out = out


def test_a_chapter_6_smoke_run_keeps_the_schedule_and_reports(tmp_path):
    cfg = registry.load_config("configs/ch6_exp2_smoke.toml", {"replications": 1, "protocol.test_trials_per_goal": 2})
    path = tmp_path / "ch6.toml"
    io.write_text(path, dumps_toml(to_dict(cfg)))
    run_config(path, Args(tmp_path / "a"))
    a = store.read_metrics(tmp_path / "a" / store.METRICS)

    trial = np.arange(60).reshape(3, 20)  # the run's trial index of each record (3 segments of 20)
    sphere, lit = a["trial_sphere"][0], a["trial_lit"][0] > 0
    assert not np.any(sphere[trial < 40] == 3)  # sphere 4 is not there before trial 40
    assert not np.any(lit[trial < 20] & (sphere[trial < 20] == 2))  # sphere 3 lights only from trial 20
    assert np.all(lit[sphere >= 0] | (sphere[sphere >= 0] == 2))  # every other touch lit its sphere
    assert a["test_success"].shape == (1, 3, 4) and a["goal_erm_peak"].shape == (1, 3, 10, 4)

    text = report(tmp_path / "a")
    assert "# Chapter 6" in text and "sphere 4 (left side, appears at 40)" in text
    stats = json.loads((tmp_path / "a" / "stats.json").read_text())
    assert stats["summary"]["GRAIL"]["n"] == 1
    for name in ("test_success", "goal_formation", "goal_matching", "unit_associations", "replications"):
        assert (tmp_path / "a" / "figures" / f"{name}.png").exists(), name
    assert (tmp_path / "a" / store.COMPACT).exists()
    compact = store.read_metrics(tmp_path / "a" / store.COMPACT)
    for name in compact:
        np.testing.assert_array_equal(compact[name], a[name], err_msg=name)  # packed without loss


def test_the_report_marks_where_the_schedule_changes_the_world():
    """Exp. 2's figures mark sphere 3's lighting from 15,000 trials and sphere 4's appearance at 25,000
    (§5.5); exp. 1 has no change to mark."""
    from imjax.analysis.ch6_report import schedule_changes
    assert schedule_changes(registry.load_config("configs/ch6_exp2.toml")) == [(15000, "sphere 3 lights"),
                                                                              (25000, "sphere 4 appears")]
    assert schedule_changes(registry.load_config("configs/ch6_exp1.toml")) == []


def test_exp3_scores_over_the_spheres_a_goal_can_form_for():
    """[D] exp. 3's third sphere lights only on its first 10 touches, so no goal forms for it (§5.5) and the
    score averages spheres 1-2; exps 1 and 2 score over every sphere."""
    from imjax.analysis.ch6_report import criterion_text, scored_spheres
    assert scored_spheres(registry.load_config("configs/ch6_exp3.toml")) == [0, 1]
    assert scored_spheres(registry.load_config("configs/ch6_exp2.toml")) == [0, 1, 2, 3]
    assert "not sphere 3, which lights only on its first 10 touches" in criterion_text(
        registry.load_config("configs/ch6_exp3.toml"))


def test_exp3_roles_per_replication_and_the_trial_each_goal_formed_at():
    """§5.5 exp. 3: a counterbalanced replication's two spheres trade roles (sphere_roles), and a sphere's goal
    forms at the first trial whose event of it takes the ER-M activation from IR-V to 0.25 (formation_trials),
    worked on a hand-made record of 6 trials."""
    import numpy as np

    from imjax.analysis.ch6_study import formation_trials, sphere_roles
    cfg = registry.load_config("configs/ch6_exp3.toml")
    assert cfg.world.counterbalance == (0, 1)
    assert sphere_roles(cfg, {"roles": "as configured"}) == ["normal", "stochastic (p = 0.75)", "first 10 touches"]
    assert sphere_roles(cfg, {"roles": "swapped"}) == ["stochastic (p = 0.75)", "normal", "first 10 touches"]
    m = {"trial_lit": np.array([[[1, 1, 0], [1, 1, 1]]]), "trial_sphere": np.array([[[1, 0, -1], [1, 0, 2]]]),
         "trial_erm_from_irv": np.array([[[0.1, 0.3, 0.0], [0.26, 0.1, 0.2]]])}
    # sphere 0 reaches 0.25 at trial 2; sphere 1 at trial 4 (trial 1 was 0.1); sphere 2's only event stays at 0.2
    assert formation_trials(m, 0, 3) == [2, 4, None]


def test_a_unit_matching_two_spheres_is_associated_with_one_and_matches_both():
    """associations keeps a unit's best sphere; matching_spheres says which spheres a test can find a goal
    for, so a unit formed for sphere 2 whose pattern also exceeds 0.95 on sphere 3's event counts for both."""
    from imjax.analysis.ch6_report import associations, matching_spheres
    formed = np.array([True, True, False])
    peaks = np.array([[1.0, 0.7, 0.7], [0.7, 1.0, 0.96], [0.7, 0.7, 1.0]])  # unit 3 not formed
    assert associations(formed, peaks).tolist() == [0, 1, -1]
    assert matching_spheres(formed, peaks).tolist() == [True, True, True]
    assert matching_spheres(formed, np.minimum(peaks, 0.95)).tolist() == [False, False, False]


def test_goal_selection_shares_count_each_trials_goal_by_its_units_sphere():
    """Two segments of 4 trials; units 0 → sphere 1, 1 → sphere 2, 2 → none; −1: no goal selected."""
    from imjax.analysis.ch6_report import goal_selection_shares, tail_segments
    trial_goal = np.array([[0, 0, 1, -1], [1, 1, 1, 2]])
    shares = goal_selection_shares(trial_goal, np.array([0, 1, -1]), n_spheres=2)
    np.testing.assert_allclose(shares, [[0.5, 0.25, 0.25], [0.0, 0.75, 0.25]])
    assert tail_segments(70) == slice(63, 70) and tail_segments(3) == slice(2, 3)


def test_expert_concentration_by_hand():
    """Goal 0's 4 trials: experts 2, 2, 2, 5 (top share 0.75, both used); goal 1's 20: expert 1 in 19, expert 3
    in 1 (0.95; expert 3's 5% counts as used); −1 (no goal) left out: means 0.85 and 2."""
    from imjax.analysis.ch6_report import expert_concentration, head_segments
    goals = np.array([0, 0, 0, 0] + [1] * 20 + [-1, -1])
    experts = np.array([2, 2, 2, 5] + [1] * 19 + [3] + [7, 7])
    top, used = expert_concentration(goals, experts)
    assert abs(top - 0.85) < 1e-12 and used == 2.0
    assert head_segments(70) == slice(0, 7) and head_segments(3) == slice(0, 1)


def test_a_system_rerun_in_the_whole_runs_shapes_replaces_its_rows(tmp_path):
    """`imjax merge --replace` (experiments/runs.merge_runs): GRAIL4G run alone in the shapes of a (GRAIL,
    GRAIL4G) run (shapes_of) puts in that run's GRAIL4G rows the same trials; its ER-M peaks may differ by an
    ulp (level 1 runs for the replications with an event, a batch of another make-up). Refusals come first:
    the same system twice without --replace; a part in other shapes."""
    from imjax.config import ConfigError
    from imjax.experiments.runs import merge_runs

    small = {"replications": 1, "protocol.trials_per_segment": 4, "protocol.trials": 8,
             "protocol.test_trials_per_goal": 1, "protocol.max_steps": 40, "world.sphere_radius": 0.1}
    for name, over in (("whole", {"systems": ["GRAIL", "GRAIL4G"]}),
                       ("part", {"systems": ["GRAIL4G"], "shapes_of": ["GRAIL"]})):
        cfg = registry.load_config("configs/ch6_exp1_smoke.toml", {**small, **over})
        io.write_text(tmp_path / f"{name}.toml", dumps_toml(to_dict(cfg)))
        run_config(tmp_path / f"{name}.toml", Args(tmp_path / name))
    whole, part = tmp_path / "whole", tmp_path / "part"
    merged = merge_runs([whole, part], tmp_path / "merged", replace=True)
    a, m = store.read_metrics(whole / store.METRICS), store.read_metrics(merged / store.METRICS)
    assert sorted(a) == sorted(m) and a["trial_lit"][1].sum() > 0  # GRAIL4G's level 1 saw events
    for k in a:
        if k in ("goal_erm_peak", "trial_erm_from_irv"):
            np.testing.assert_allclose(m[k], a[k], atol=3e-7, err_msg=k)
        else:
            np.testing.assert_array_equal(m[k], a[k], err_msg=k)
    manifest = json.loads((merged / "manifest.json").read_text())
    assert manifest["replaced"] == {"GRAIL4G": str(whole)}
    assert [p["merged_values"] for p in manifest["parts"]] == [["GRAIL"], ["GRAIL4G"]]
    assert "GRAIL4G" in report(merged) and (merged / store.COMPACT).exists()
    try:
        merge_runs([whole, part], tmp_path / "m2")
        raise AssertionError("merged the same system twice")
    except ConfigError as e:
        assert "system GRAIL4G is already in another run" in str(e)
    io.write_npz(part / store.METRICS, {k: (v[:, :, :4] if k == "goal_q" else v) for k, v in
                                        store.read_metrics(part / store.METRICS).items()})
    (part / store.COMPACT).unlink(missing_ok=True)
    try:
        merge_runs([whole, part], tmp_path / "m3", replace=True)
        raise AssertionError("merged a part of other shapes")
    except ConfigError as e:
        assert "metric goal_q has per-segment shape (4,)" in str(e)
    assert not (tmp_path / "m2").exists() and not (tmp_path / "m3").exists()

"""User IM signals in chapter 4 (issue 45, docs/add_a_signal.md): a signal written as a user function equals the
same signal built in, bit for bit; what the engine hands a signal (its history newest first, the attempt count);
parameter sweeps; malformed signals refused in one line before any compute; the worked example by hand; the
ranking section of the report beside a run of the built-in conditions."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from imjax import config as cfgmod
from imjax.cli import main
from imjax.config import ConfigError
from imjax.core import user_signals
from imjax.engine import run
from imjax.experiments import ch4
from imjax.experiments.registry import config_from_dict

CASES = "tests.signal_cases"
PROTOCOL = {"trials": 48, "trials_per_segment": 16, "test_trials_per_task": 2}


def _cfg(conditions, signals=(), **more):
    """A small run (one group of built-in conditions, one of user signals: two programs to compile)."""
    return config_from_dict({"experiment": "ch4", "seed": 7, "conditions": list(conditions), "replications": 1,
                             "replications_no_predictor": 1, "protocol": PROTOCOL, "predictor": {"lrs": [0.05]},
                             "engine": {"grouping": "single"}, "signals": [dict(s) for s in signals], **more})


def _same_keys(monkeypatch):
    """Every condition's replication r on the same key, so that two conditions computing the same signal
    take the same steps."""
    monkeypatch.setattr(ch4, "replication_key",
                        lambda seed, row: jax.random.fold_in(jax.random.key(seed), row.rep))


def _rows_by_condition(cfg):
    res = run(ch4.build_plan(cfg), None, progress=False)
    table = ch4.replication_table(cfg)
    return {row.condition: {k: np.asarray(v[i]) for k, v in res.metrics.items()} for i, row in enumerate(table)}


def test_the_study_signals_written_as_user_functions_equal_the_built_in_ones(monkeypatch):
    """PE-TP and TD as user functions (with the built-ins' predictor, τ and α) take the same steps as the
    built-in conditions: every metric equal bit for bit, though they run in another program group."""
    _same_keys(monkeypatch)
    sel = ch4.SelectorConfig()
    cfg = _cfg(["PE-TP", "TD", f"{CASES}:pe", f"{CASES}:td"],
               [{"name": f"{CASES}:pe", "predictor": "TP", "tau": sel.tau_pe, "alpha": sel.alpha},
                {"name": f"{CASES}:td", "predictor": "none", "tau": sel.tau_td, "alpha": sel.alpha_td}])
    plan = ch4.build_plan(cfg)
    assert any(g.startswith(ch4.USER_GROUP_PREFIX) for g in plan.groups)
    rows = _rows_by_condition(cfg)
    for built_in, user in (("PE-TP", f"{CASES}:pe"), ("TD", f"{CASES}:td")):
        for name, value in rows[built_in].items():
            np.testing.assert_array_equal(rows[user][name], value, err_msg=f"{user} vs {built_in}: {name}")
        assert rows[user]["train_selections"].sum() == 3 * 16


def test_what_the_engine_hands_a_signal():
    """The attempt history newest first (index 0: the attempt just ended; the error ring pushed before the
    signal), and the attempt count: a signal's per-task mean in a segment is exactly what these imply."""
    names = [f"{CASES}:newest_outcome", f"{CASES}:newest_error_gap", f"{CASES}:attempt_count"]
    cfg = _cfg(names, [{"name": names[1], "predictor": "TP"}])
    rows = _rows_by_condition(cfg)
    m = rows[names[0]]
    picked = m["train_selections"] > 0
    np.testing.assert_allclose(m["signal_mean"][picked] * m["train_selections"][picked],
                               m["train_successes"][picked], rtol=1e-6)  # the mean outcome: the success rate
    assert np.all(rows[names[1]]["signal_mean"] == 0.0)
    assert rows[names[1]]["prediction_mean"][rows[names[1]]["train_selections"] > 0].any()  # TP predicts
    m = rows[names[2]]
    sel = m["train_selections"]  # [segments, tasks]
    before = np.cumsum(sel, axis=0) - sel  # the task's attempts before the segment
    expected = before + (sel + 1) / 2.0  # the mean of before+1 … before+sel
    np.testing.assert_allclose(m["signal_mean"][sel > 0], expected[sel > 0], rtol=1e-6)


def test_a_parameter_sweep_is_one_group_each_point_as_if_run_alone(monkeypatch):
    """A list of values makes one condition per point, named signal[param=value], all in one program group;
    a point's replication equals that signal run alone at those values."""
    _same_keys(monkeypatch)
    name = f"{CASES}:scaled_outcome"
    swept = _cfg([name], [{"name": name, "params": {"scale": [1.0, 2.5], "offset": 0.5}}])
    points = ch4.condition_names(swept)
    assert points == [f"{name}[scale=1]", f"{name}[scale=2.5]"]
    plan = ch4.build_plan(swept)
    assert list(plan.groups) == ["user-all"] and sorted(plan.groups["user-all"]) == [0, 1]
    rows = _rows_by_condition(swept)
    alone = _rows_by_condition(_cfg([name], [{"name": name, "params": {"scale": 2.5, "offset": 0.5}}]))[name]
    for k, v in alone.items():
        np.testing.assert_array_equal(rows[points[1]][k], v, err_msg=k)
    m = rows[points[1]]
    picked = m["train_selections"] > 0
    np.testing.assert_allclose(m["signal_mean"][picked] * m["train_selections"][picked],
                               2.5 * m["train_successes"][picked] + 0.5 * m["train_selections"][picked], rtol=1e-5)


@pytest.mark.parametrize("function, message", [
    ("vector", "must return one number (shape ()), got shape (3,)"),
    ("infinite", "returned -inf on the probe inputs"),
    ("integer", "must return a floating-point number, got int32"),
    ("branching", "it does not trace (a Python `if`"),
    ("needs_default", "parameter 'window' needs a numeric default"),
    ("text_default", "parameter 'mode' needs a numeric default"),
    ("varargs", "no *args or **kwargs"),
    ("misspelt", "it fails on the engine's inputs: AttributeError"),
    ("NOT_A_FUNCTION", "has no function 'NOT_A_FUNCTION'"),
    ("nothing_here", "has no function 'nothing_here'"),
])
def test_a_malformed_signal_is_refused_in_one_line(function, message):
    name = f"{CASES}:{function}"
    with pytest.raises(ConfigError) as e:
        _cfg([name])
    assert message in str(e.value) and name in str(e.value) and "\n" not in str(e.value)


def test_bad_signal_settings_and_names_are_refused(tmp_path, monkeypatch):
    name = f"{CASES}:scaled_outcome"
    for conditions, signals, message in (
            ([name], [{"name": name, "params": {"scal": 2.0}}], "no parameter 'scal' in its signature"),
            ([name], [{"name": name, "params": {"scale": []}}], "an empty list of values"),
            ([name], [{"name": name, "predictor": "XYZ"}], "predictor"),
            ([name], [{"name": f"{CASES}:pe"}], "is not a user signal in conditions"),
            ([name], [{"name": name}, {"name": name}], "each signal may have one [[signals]] table"),
            ([name, f"{name}[scale=2]"], [{"name": name, "params": {"scale": [1.0, 2.0]}}],
             "'tests.signal_cases:scaled_outcome[scale=2]' is not allowed"),  # a point is no condition name
            (["no_such_module_here:f"], [], "module 'no_such_module_here' does not import: ModuleNotFoundError"),
            (["PE-XX"], [], "'PE-XX' is not allowed")):
        with pytest.raises(ConfigError) as e:
            _cfg(conditions, signals)
        assert message in str(e.value) and "\n" not in str(e.value), (conditions, signals, str(e.value))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "broken.py").write_text("import not_a_module_anywhere\n")
    for condition, message in (("broken.py:f", "broken.py does not import: ModuleNotFoundError"),
                               ("missing.py:f", "no file")):
        with pytest.raises(ConfigError) as e:
            _cfg([condition])
        assert message in str(e.value), str(e.value)


def test_the_command_line_refuses_a_malformed_signal_before_writing_anything(tmp_path, capsys, monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(Path(__file__).parent.parent)  # "tests.signal_cases" imports from the repository's root
    config = tmp_path / "bad.toml"
    config.write_text(cfgmod.dumps_toml(cfgmod.to_dict(_cfg(["RND"]))).replace('"RND"', f'"{CASES}:vector"'))
    assert main(["run", str(config), "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("imjax: error:") and "got shape (3,)" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_a_signal_from_a_file_and_the_config_round_trip(tmp_path, monkeypatch):
    """'file.py:function' (relative to the working directory) loads; a config with [[signals]] written by
    dumps_toml reads back equal."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.py").write_text("def novelty(inputs, c=1.0):\n    return c / (1.0 + inputs.count)\n")
    cfg = _cfg(["PE-TP", "mine.py:novelty"], [{"name": "mine.py:novelty", "predictor": "TP", "tau": 0.02,
                                                "params": {"c": [0.5, 1.0]}}])
    assert ch4.condition_names(cfg) == ["PE-TP", "mine.py:novelty[c=0.5]", "mine.py:novelty[c=1]"]
    text = cfgmod.dumps_toml(cfgmod.to_dict(cfg))
    assert "[[signals]]" in text
    (tmp_path / "c.toml").write_text(text)
    from imjax.experiments.registry import load_config

    assert load_config(tmp_path / "c.toml") == cfg


def test_history_ring_newest_first():
    """After 6 pushes into a ring of 4 (slots 0 1 2 3 0 1), newest first is the values 6 5 4 3; after 2, 2 1 0 0."""
    from imjax.core import signals

    def before(count):  # the error ring as it is before the push: its count says the slot
        return signals.ErrorHistory(jnp.zeros((1, 4)), jnp.asarray([count], jnp.int32))

    outcomes = user_signals.outcomes_init(1, 4)
    for i in range(6):
        outcomes = user_signals.outcomes_push(outcomes, before(i), 0, jnp.float32(i + 1), jnp.bool_(True))
        if i == 1:
            np.testing.assert_array_equal(user_signals.newest_first(outcomes[0], 2), [2, 1, 0, 0])
    np.testing.assert_array_equal(outcomes[0], [5, 6, 3, 4])
    np.testing.assert_array_equal(user_signals.newest_first(outcomes[0], 6), [6, 5, 4, 3])
    kept = user_signals.outcomes_push(outcomes, before(6), 0, jnp.float32(9), jnp.bool_(False))
    np.testing.assert_array_equal(kept, outcomes)  # a gated-off push changes nothing


def test_competence_progress_by_hand():
    """examples/signals.py: |mean of the w latest outcomes − mean of the w before|, 0 until 2w attempts."""
    from examples.signals import competence_progress

    def inputs(outcomes, count):
        z = jnp.float32(0.0)
        o = jnp.asarray(outcomes + [0.0] * (8 - len(outcomes)), jnp.float32)
        return user_signals.SignalInputs(z, z, z, z, z, jnp.int32(5), jnp.zeros(8), o, jnp.int32(count))

    # newest first: the 2 latest 1 1 (rate 1), the 2 before 0 1 (rate 0.5)
    assert float(competence_progress(inputs([1, 1, 0, 1, 1], 5), window=2.0)) == 0.5
    assert float(competence_progress(inputs([0, 0, 1, 1], 4), window=2.0)) == 1.0  # falling competence counts too
    assert float(competence_progress(inputs([1, 1, 0], 3), window=2.0)) == 0.0  # fewer than 2w attempts
    # w = 3: latest 1 0 1 (2/3), before 0 0 0
    np.testing.assert_allclose(float(competence_progress(inputs([1, 0, 1, 0, 0, 0, 1, 1], 8), window=3.0)),
                               2.0 / 3.0, rtol=1e-6)


def test_kernel_groups_beside_a_user_group_equal_the_xla_loop():
    """With the Pallas kernel (interpret mode off the GPU) for the built-in conditions, a user signal's group
    takes the XLA loop in the same segment program: the user rows equal the all-XLA run's bit for bit, the
    kernel's to the kernel-vs-XLA tolerance (tests/test_kernels.py)."""
    name = f"{CASES}:newest_outcome"
    runs = {}
    for kernel in ("xla", "pallas"):
        cfg = _cfg(["PEI-TP", name], engine={"grouping": "width", "step_kernel": kernel},
                   protocol={"trials": 16, "trials_per_segment": 8, "test_trials_per_task": 2})
        plan = ch4.build_plan(cfg)
        if kernel == "pallas":
            assert "user signals on the XLA path in group(s) user-" in ch4.describe(cfg, plan)
        runs[kernel] = _rows_by_condition(cfg)
    for k, v in runs["xla"][name].items():
        np.testing.assert_array_equal(runs["pallas"][name][k], v, err_msg=k)
    for k, v in runs["xla"]["PEI-TP"].items():
        np.testing.assert_allclose(runs["pallas"]["PEI-TP"][k], v, atol=1e-4, rtol=1e-4, err_msg=k)


def test_the_report_ranks_a_user_signal_against_a_run_of_the_built_in_ones(tmp_path, capsys, monkeypatch):
    """A user signal run alone, its report_with.toml naming a run of built-in conditions under [rank_with]: the
    report's ranking section, its figure and stats.json's user_signals; a merge of the two equals one run of
    all their conditions; a rank_with run of another world is refused."""
    from pathlib import Path

    monkeypatch.chdir(Path(__file__).parent.parent)
    name = "examples.signals:competence_progress"
    base = {"experiment": "ch4", "seed": 3, "replications": 2, "replications_no_predictor": 4,
            "protocol": {"trials": 60, "trials_per_segment": 30, "test_trials_per_task": 2},
            "predictor": {"lrs": [0.05]}, "engine": {"grouping": "single"}}
    signal = [{"name": name, "params": {"window": [2.0, 4.0]}}]
    for label, conditions, signals in (("builtin", ["PE-TP", "RND"], []), ("user", [name], signal),
                                       ("whole", ["PE-TP", "RND", name], signal)):
        text = cfgmod.dumps_toml(cfgmod.to_dict(config_from_dict({**base, "conditions": conditions,
                                                                  "signals": signals})))
        (tmp_path / f"{label}.toml").write_text(text)
        assert main(["run", str(tmp_path / f"{label}.toml"), "--out", str(tmp_path / label), "--no-progress",
                     "--no-report"]) == 0
    (tmp_path / "user" / "report_with.toml").write_text('[rank_with]\nbuiltin = "../builtin"\n')
    assert main(["report", str(tmp_path / "user")]) == 0
    report = (tmp_path / "user" / "report.md").read_text()
    assert "## Your signals against the others" in report and "`builtin`" in report
    assert (tmp_path / "user" / "figures" / "user_signals_ranking.png").stat().st_size > 10_000
    stats = json.loads((tmp_path / "user" / "stats.json").read_text())["user_signals"]
    assert stats["users"] == [f"{name}[window=2]", f"{name}[window=4]"]
    assert set(stats["order"]) == {*stats["users"], "PE-TP", "RND"}
    assert stats["summary"]["PE-TP"]["source"] == "builtin" and stats["summary"]["PE-TP"]["n"] == 2
    assert set(stats["versus"][stats["users"][0]]) == {stats["users"][1], "PE-TP", "RND"}
    # merged parts equal the whole run, swept points and [[signals]] included
    assert main(["merge", str(tmp_path / "builtin"), str(tmp_path / "user"), "--out", str(tmp_path / "merged")]) == 0
    assert cfgmod.read_toml(tmp_path / "merged" / "config.toml") == cfgmod.read_toml(tmp_path / "whole" / "config.toml")
    with np.load(tmp_path / "whole" / "metrics.npz") as w, np.load(tmp_path / "merged" / "metrics.npz") as m:
        for k in w.files:
            np.testing.assert_array_equal(w[k], m[k], err_msg=k)
    # a rank_with run of another world is not ranked beside this one
    other = tmp_path / "builtin" / "config.toml"
    other.write_text(other.read_text().replace("object_radius = 1.0", "object_radius = 1.5"))
    capsys.readouterr()
    with pytest.raises(ValueError, match="rank_with.builtin .* differs from this run in world.object_radius"):
        main(["report", str(tmp_path / "user")])

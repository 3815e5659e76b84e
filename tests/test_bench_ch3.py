"""`imjax bench ch3` end to end on the smallest batch: it writes its figures as JSON (the NumPy reference
loop included, whose trials end at the 40-step time-out); how it compares two step kernels' segments, on
hand-made ones (tests/test_ch3_kernel.py runs the kernel through the engine)."""

import json
from types import SimpleNamespace

import numpy as np
import pytest


def test_the_chapter_3_bench_writes_its_figures(tmp_path):
    from imjax.bench import ch3

    out = tmp_path / "bench.json"
    ch3.main(SimpleNamespace(batches="1", trials=1, numpy_steps=100, out=out, step_kernel="xla"))
    got = json.loads(out.read_text())
    ref, (batch,) = got["numpy_reference"], got["batches"]
    assert ref["steps"] == 100 and ref["trials"] >= 2 and ref["steps_per_second"] > 0
    assert batch["batch"] == 1 and batch["loop_iterations"] == batch["replication_steps"] >= 1  # one replication
    assert batch["ratio_vs_numpy"] > 0 and batch["step_kernel"] == "xla" and got["comparisons"] == []
    assert batch["groups"] == {"setup1": 1} and got["full_run_seconds_estimate"] > 0


def test_two_kernels_segments_are_compared_row_by_row():
    from imjax.bench import ch3

    a = {"steps": np.array([40, 12]), "eaten_trials": np.array([0, 1]),
         "reward_events_per_step": np.array([[0.1, 0.0, 0.2], [0.3, 0.0, 0.0]])}
    same = ch3.agreement(a, {k: v.copy() for k, v in a.items()})
    assert same == {"same_steps": True, "same_eaten": True, "max_reward_event_difference": 0.0}
    b = {**a, "steps": np.array([40, 13]), "reward_events_per_step": a["reward_events_per_step"] + [[0, 0, 0.05], [0, 0, 0]]}
    other = ch3.agreement(a, b)
    assert not other["same_steps"] and other["same_eaten"] and other["max_reward_event_difference"] == pytest.approx(0.05)


def test_an_unknown_step_kernel_is_refused():
    from imjax.bench import ch3

    with pytest.raises(ValueError, match="'cuda'"):
        ch3.step_kernels("xla,cuda")

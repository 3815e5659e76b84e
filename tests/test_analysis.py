import numpy as np
import pytest

from imjax.analysis.scores import trials_to_criterion
from imjax.analysis.stats import kruskal_dunn
from imjax.experiments import ch4_calibration as cal


def test_trials_to_criterion_by_hand():
    ts = np.zeros((2, 4, 8))
    ts[0, 2, :4] = 0.95  # replication 0 reaches at the 3rd test
    ts[0, 3, :4] = 1.0
    ts[1, :, :4] = 0.5  # replication 1 never
    ts[1, :, 4:] = 1.0  # impossible tasks do not count
    score, final = trials_to_criterion(ts, (0, 1, 2, 3), 500, 2000)
    assert score.tolist() == [1500, 2000]
    np.testing.assert_allclose(final, [1.0, 0.5])


def test_calibration_trials_to_threshold():
    s = np.array([[50, 96, 99], [10, 20, 30]])
    assert cal.trials_to_threshold(s, 100, 0.95, 999).tolist() == [200, 999]


def test_kruskal_dunn_detects_a_shift_and_not_noise():
    rng = np.random.default_rng(0)
    same = kruskal_dunn({"a": rng.normal(size=30), "b": rng.normal(size=30)})
    assert same["kruskal"]["p"] > 0.01
    shifted = kruskal_dunn({"a": rng.normal(size=30), "b": rng.normal(size=30), "c": rng.normal(size=30) + 3})
    assert shifted["kruskal"]["p"] < 1e-6 and shifted["kruskal"]["df"] == 2
    d = shifted["dunn_bonferroni"]
    assert d["a"]["c"] < 1e-4 and d["b"]["c"] < 1e-4 and d["a"]["b"] > 0.05
    assert d["a"]["c"] == pytest.approx(d["c"]["a"])
    assert kruskal_dunn({"a": np.ones(3)})["kruskal"] is None

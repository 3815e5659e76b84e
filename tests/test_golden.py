"""Arrays identical to the code before the experiment-contract refactor (tests/golden/, commit c72bc87):
every chapter-4 condition through the XLA loop and through the Pallas kernel in interpret mode, and a
short chapter-5 run (same seed, same arrays, whatever the session). Integer arrays (successes, choices,
steps) must be identical; float arrays equal to a few units in the last place, since an XLA CPU build
sums in another order on another CPU kind (seen: one element of 224 one ulp apart on an AVX2 machine)."""

import numpy as np
import pytest

from tests.golden_configs import CH5, GOLDEN, RUNS, metrics_of

FLOAT_RTOL, FLOAT_ATOL = 1e-6, 1e-7


@pytest.fixture(scope="module", params=sorted(RUNS))
def run(request):
    return request.param, metrics_of(request.param)


def test_arrays_equal_the_golden_file(run):
    name, got = run
    with np.load(GOLDEN / f"{name}.npz") as z:
        assert sorted(z.files) == sorted(got)
        for k in z.files:
            if z[k].dtype.kind == "f":  # float rounding may differ between CPU kinds (AVX2 vs AVX-512 sums)
                np.testing.assert_allclose(got[k], z[k], rtol=FLOAT_RTOL, atol=FLOAT_ATOL, err_msg=f"{name}: {k}")
            else:  # discrete outcomes: exactly
                np.testing.assert_array_equal(got[k], z[k], err_msg=f"{name}: {k}")
    if name == "ch5":  # [replications, segments, ...]: a test per goal, an entry per training trial
        p = CH5["protocol"]
        n_rows, n_segments = 2 * CH5["replications"], p["trials"] // p["trials_per_segment"]
        assert got["test_success"].shape == (n_rows, n_segments, 4)
        assert got["trial_goal"].shape == (n_rows, n_segments, p["trials_per_segment"])
        assert np.all((got["trial_steps"] >= 1) & (got["trial_steps"] <= p["max_steps"]))
        assert np.all(got["steps"] == got["trial_steps"].sum(axis=2))  # every active step belongs to a trial

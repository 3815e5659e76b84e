"""Arrays identical to the code before the experiment-contract refactor (tests/golden/, commit c72bc87):
every chapter-4 condition through the XLA loop and through the Pallas kernel in interpret mode, and a
short chapter-5 run."""

import numpy as np
import pytest

from tests.golden_configs import GOLDEN, RUNS, metrics_of


@pytest.mark.parametrize("name", sorted(RUNS))
def test_arrays_equal_the_golden_file(name):
    got = metrics_of(name)
    with np.load(GOLDEN / f"{name}.npz") as z:
        assert sorted(z.files) == sorted(got)
        for k in z.files:
            np.testing.assert_array_equal(got[k], z[k], err_msg=f"{name}: {k}")

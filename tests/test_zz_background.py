"""The tests that tests/conftest.py ran in its background worker (a whole-suite run only): they pass."""

from tests.conftest import background


def test_the_background_workers_tests_pass():
    process = background["process"]
    code = process.wait(timeout=1800)
    output = open(background["log"]).read()
    assert code == 0, "background worker's tests failed:\n" + output[-20000:]
    assert " passed" in output.strip().splitlines()[-1], output[-2000:]

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo's renderer without a display (a test skips where it has none)
# identical programs compiled twice in one test session (determinism checks, repeated plans, the same run
# resumed, the command line in a subprocess) are compiled once: a persistent compilation cache in one
# fresh temporary folder per session, shared by pytest-xdist's workers and by the tests' subprocesses
# (they inherit the environment)
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="imjax-jax-cache-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


# -- a second worker for the long-running tests -------------------------------------------------------
# The suite is compile-bound and one process keeps about one of CI's two cores busy. On a whole-suite run
# (plain `pytest`, no -k/-m/file arguments) the tests in BACKGROUND run in a second pytest process started
# at the beginning, while this one runs the rest; tests/test_zz_background.py then waits for it and
# fails with its output if any of its tests failed. The worker takes the tests whose time goes into
# running programs (learning runs, MJX's trials, the forced-4-device subprocess) and share no compiled
# program with the others; this process, whose tests mostly compile, compiles without LLVM's
# optimisations (MAIN_XLA_FLAGS). The split keeps both processes near 5.5 minutes on CI's 2 cores.
# pytest-xdist, which spreads tests by count, was slower here (docs/decisions.md).
BACKGROUND = ("tests/test_ch5_learning.py",
              "tests/test_ch5_calibration.py::test_a_smoke_calibration_runs_and_reports",
              "tests/test_dopamine.py::test_a_chapter_3_run_of_both_setups_reports",
              "tests/test_dopamine.py::test_in_the_intrinsic_condition_foveation_rises_and_a_run_is_deterministic",
              "tests/test_ch5_system.py", "tests/test_icub_world.py", "tests/test_icub_model.py",
              "tests/test_engine.py::test_sharded_equals_unsharded_and_the_scaling_bench",
              "tests/test_grail.py", "tests/test_ch6_run.py",
              "tests/test_ch6_groups.py::test_skipping_level_1_in_quiet_steps_changes_no_array",
              "tests/test_ch5_kernel.py::test_the_kernel_equals_the_xla_engine_on_chapter_6",
              "tests/test_ch5_kernel.py::test_the_kernel_follows_the_sphere_schedules",
              "tests/test_cli.py::test_merge_of_parts_equals_the_whole_run",
              "tests/test_user_signals.py::test_the_report_ranks_a_user_signal_against_a_run_of_the_built_in_ones",
              "tests/test_committed_results.py")  # the last: the committed reports rebuilt, drawing without compiling
MAIN_XLA_FLAGS = "--xla_backend_optimization_level=0"
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_WORKER_ENV = "IMJAX_TEST_BACKGROUND_WORKER"
background = {}


def _whole_suite(config) -> bool:
    o = config.option
    args = [os.path.relpath(os.path.abspath(a), _ROOT) for a in config.args]
    return (not os.environ.get(_WORKER_ENV) and args in ([], ["tests"]) and not o.keyword and not o.markexpr
            and not getattr(o, "numprocesses", None) and not o.collectonly)


def pytest_configure(config):
    if _whole_suite(config):
        import subprocess
        import sys

        log = tempfile.NamedTemporaryFile(prefix="imjax-background-tests-", suffix=".log", delete=False)
        background["log"] = log.name
        background["process"] = subprocess.Popen(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=20", *BACKGROUND], cwd=_ROOT,
            stdout=log, stderr=subprocess.STDOUT, env={**os.environ, _WORKER_ENV: "1"})
        # this process's tests are compile-bound (many small programs, each run for a few segments): LLVM's
        # optimisation off cuts their compile time by a quarter. The worker keeps XLA's default: its tests
        # run long (learning runs, MJX), which take 2.5 times as long unoptimised. Same arrays, bit for bit
        # (the golden tests run here). Set before JAX starts its backend (test modules import after this).
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {MAIN_XLA_FLAGS}".strip()


def pytest_collection_modifyitems(config, items):
    if "process" not in background:
        items[:] = [i for i in items if not i.nodeid.startswith("tests/test_zz_background.py")]
        return
    items[:] = [i for i in items if not (i.nodeid in BACKGROUND or i.nodeid.split("::")[0] in BACKGROUND)]


def pytest_terminal_summary(terminalreporter):
    if "log" in background:
        lines = open(background["log"]).read().strip().splitlines()
        terminalreporter.write_line(f"background worker ({len(BACKGROUND)} entries of conftest.BACKGROUND): "
                                    + (lines[-1] if lines else "no output"))


def pytest_unconfigure(config):
    process = background.get("process")
    if process is not None and process.poll() is None:  # the main session stopped early (-x, Ctrl-C)
        process.kill()

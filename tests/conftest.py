import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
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

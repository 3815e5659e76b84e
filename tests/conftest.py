import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

# identical programs compiled twice in one test session (determinism checks, repeated plans) are
# compiled once: a persistent compilation cache in a fresh temporary folder per session
jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="imjax-jax-cache-"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

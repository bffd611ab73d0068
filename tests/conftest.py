"""Test-wide settings: float64 everywhere, so that precision bugs fail loudly; and one JAX
persistent compilation cache for the session and the subprocesses it starts (examples, the
CLI, sweeps), so that the same programs compile once (keys include the program, the
options and the JAX version: no result depends on it)."""

import os
import tempfile

import jax

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(tempfile.gettempdir(), f"mtm-jax-tests-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
jax.config.update("jax_enable_x64", True)

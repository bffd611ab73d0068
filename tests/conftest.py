"""Test-wide settings: float64 everywhere, so that precision bugs fail loudly; XLA programs
compiled without LLVM's optimizations (below); and one JAX persistent compilation cache for
the session and the subprocesses it starts (examples, the CLI, sweeps), so that the same
programs compile once (keys include the program, the options, the XLA flags and the JAX
version: no result depends on it)."""

import os
import tempfile

# The suite compiles several hundred XLA programs, most of its time with a cold cache: compile
# them without LLVM's optimization passes (the same computations, compiled faster, run slower).
# CI's second leg runs the core's tests at XLA's default level (MTM_JAX_TEST_FULL_OPT=1), so
# that the code users run is tested too.
if os.environ.get("MTM_JAX_TEST_FULL_OPT") != "1":
    os.environ["XLA_FLAGS"] = " ".join(
        [os.environ.get("XLA_FLAGS", ""), "--xla_backend_optimization_level=0"]).strip()

import jax  # noqa: E402  (after XLA_FLAGS: read when the CPU backend starts)

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(tempfile.gettempdir(), f"mtm-jax-tests-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
jax.config.update("jax_enable_x64", True)

"""The exact solver's two backends, for tests that run on both: the native CPU kernel and the
pure-JAX solver (the kernel's oracle). Without a built kernel the native cases are skipped,
unless ``MTM_JAX_REQUIRE_NATIVE=1`` (set by CI), where that is a failure."""

import os

import pytest

import mtm_jax
from mtm_jax import _native

BACKENDS = ("native", "jax")


def exact_solver(backend: str, **options) -> mtm_jax.Exact:
    """``mtm_jax.Exact(backend=backend, **options)``, or a skip / failure as above."""
    if backend == "native" and not _native.available():
        reason = _native.unavailable_reason()
        if os.environ.get("MTM_JAX_REQUIRE_NATIVE") == "1":
            pytest.fail(f"MTM_JAX_REQUIRE_NATIVE=1 but {reason}")
        pytest.skip(reason)
    return mtm_jax.Exact(backend=backend, **options)

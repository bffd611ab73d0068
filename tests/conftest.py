"""Test-wide settings: float64 everywhere, so that precision bugs fail loudly."""

import jax

jax.config.update("jax_enable_x64", True)

"""JAX's persistent compilation cache, on by default for mtm-jax.

``morph_batch`` compiles its solver for every new problem shape (3.5-6 s on a CPU); the
persistent cache keeps those programs on disk, so a new process with the same shapes loads
them instead (keys hold the program, the options and the JAX version: no result depends on
the cache). Where it lives:

- ``$MTM_JAX_CACHE_DIR`` if set; ``MTM_JAX_CACHE_DIR=off`` (or ``0``, ``none``, empty)
  turns the default off;
- else ``$XDG_CACHE_HOME/mtm_jax/jax`` (``~/.cache/mtm_jax/jax``).

:func:`ensure_compilation_cache` is the library's default (the first ``morph_batch`` call
makes it): it sets JAX's cache folder only where nobody chose one, so a user's own
``jax.config.update("jax_compilation_cache_dir", ...)`` (or ``JAX_COMPILATION_CACHE_DIR``)
and ``jax_enable_compilation_cache = False`` win. :func:`enable_compilation_cache` is the
``mtm`` command's: it also caches every kernel, however fast it compiled.

Nothing here imports JAX until a function is called.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "MTM_JAX_CACHE_DIR"
_OFF = ("", "0", "off", "none", "false", "no")
_checked = False


def cache_dir() -> Path | None:
    """The cache folder mtm-jax uses, or None where ``$MTM_JAX_CACHE_DIR`` turns it off."""
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "mtm_jax" / "jax"


def _use(path: Path) -> bool:
    import jax

    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: compile every time, as without the cache
        return False
    jax.config.update("jax_compilation_cache_dir", str(path))
    return True


def ensure_compilation_cache() -> Path | None:
    """Turn the persistent cache on in :func:`cache_dir` unless JAX already has a cache
    folder, the cache is disabled in JAX, or ``$MTM_JAX_CACHE_DIR`` turns it off. Cheap
    after the first call (call it at the top of every public entry point that compiles).

    Returns:
        The folder set by this call, or None (nothing changed).
    """
    global _checked
    if _checked:
        return None
    _checked = True
    import jax

    path = cache_dir()
    if path is None or jax.config.jax_compilation_cache_dir or \
            not jax.config.jax_enable_compilation_cache:
        return None
    return path if _use(path) else None


def enable_compilation_cache(path: Path | None = None) -> Path | None:
    """The ``mtm`` command's cache: ``path`` (default :func:`cache_dir`; None if turned off),
    caching every compiled kernel, not only those that took more than a second.

    Returns:
        The folder in use, or None.
    """
    import jax

    global _checked
    _checked = True
    path = cache_dir() if path is None else Path(path)
    if path is None or not _use(path):
        return None
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


__all__ = ["ENV", "cache_dir", "enable_compilation_cache", "ensure_compilation_cache"]

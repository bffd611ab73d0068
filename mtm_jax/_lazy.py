"""Public names imported on first use (PEP 562): one module's ``__getattr__`` and ``__dir__``,
so that importing a package (``mtm_jax``, a command's package) costs nothing until a name
is used."""

from __future__ import annotations

import importlib
import sys


def lazy_exports(module: str, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for ``module`` whose names ``exports`` (name -> the module
    that defines it; one starting with ``.`` is relative to ``module``) are imported on first
    use and then kept in ``module``."""

    def __getattr__(name):
        if name not in exports:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        source = exports[name]
        value = getattr(importlib.import_module(module + source if source.startswith(".")
                                                else source), name)
        setattr(sys.modules[module], name, value)
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[module])) | set(exports))

    return __getattr__, __dir__


__all__ = ["lazy_exports"]

"""What every command reports beside its numbers: versions, the device, tables, figures.

One of each for ``mtm sweep``, the experiments and the benchmarks:

- :func:`versions` and :func:`device_info` for ``summary.json``;
- :func:`write_table` (CSV, or Parquet when pyarrow is installed) and :func:`read_csv`;
- :func:`pyplot` (matplotlib with the non-interactive Agg backend) and :func:`save_figure`
  (PNG, written atomically, the figure closed);
- :func:`write_summary` (``summary.json``, atomically).
"""

from __future__ import annotations

import csv
import io
import os
import platform
import sys
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from mtm_jax.tools.store import StoreError, json_bytes, write_atomic, write_bytes


def versions(*packages: str) -> dict[str, str]:
    """Versions of mtm_jax, jax, jaxlib, numpy, Python, the platform and ``packages``
    (distribution names; "not installed" where absent)."""
    from importlib.metadata import PackageNotFoundError, version

    import mtm_jax

    out = {"mtm_jax": mtm_jax.__version__}
    for name in ("jax", "jaxlib", "numpy", *packages):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    out |= {"python": platform.python_version(), "platform": platform.platform(),
            "machine": platform.machine(), "cpus": os.cpu_count()}
    return out


def device_info(devices=None, process_count: int = 1) -> dict:
    """The JAX devices that computed (those of one process): platform, kind, count, and
    the number of processes that computed."""
    import jax

    devices = list(jax.local_devices() if devices is None else devices)
    d = devices[0]
    return {"platform": d.platform, "kind": d.device_kind, "count": len(devices),
            "process_count": process_count}


def columns_of(rows: Sequence[dict]) -> dict[str, list]:
    """Rows (dicts with the same keys) as columns."""
    keys = list(rows[0]) if rows else []
    return {k: [r[k] for r in rows] for k in keys}


def csv_bytes(columns: dict[str, Sequence]) -> bytes:
    """CSV text of ``columns`` (floats written with ``repr``: they read back exactly)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(columns))
    cols = [c.tolist() if isinstance(c, np.ndarray) else list(c) for c in columns.values()]
    writer.writerows(zip(*cols))
    return buf.getvalue().encode()


def write_table(path_stem: str | Path, columns: dict[str, Sequence], fmt: str = "csv") -> Path:
    """Write a table atomically: ``fmt`` ``"csv"``, ``"parquet"`` or ``"auto"`` (Parquet if
    pyarrow is installed, else CSV). Returns the path (``path_stem`` + the suffix).

    Raises:
        StoreError: ``fmt="parquet"`` without pyarrow, or the file cannot be written.
    """
    path_stem = Path(path_stem)
    if fmt in ("auto", "parquet"):
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            if fmt == "parquet":
                raise StoreError("output.table: parquet needs pyarrow (pip install pyarrow), "
                                 "or set output.table: csv") from None
        else:
            table = pa.table({k: pa.array(v.tolist() if isinstance(v, np.ndarray)
                                          and v.dtype == object else v)
                              for k, v in columns.items()})
            return write_atomic(path_stem.with_suffix(".parquet"),
                                lambda f: pq.write_table(table, f))
    return write_bytes(path_stem.with_suffix(".csv"), csv_bytes(columns))


def read_csv(path: str | Path, *, ints: Iterable[str] = (), floats: Iterable[str] = ()) -> list[dict]:
    """Rows of a CSV file as dicts of strings, with the ``ints`` and ``floats`` columns
    converted."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    ints, floats = tuple(ints), tuple(floats)
    for row in rows:
        for k in ints:
            row[k] = int(row[k])
        for k in floats:
            row[k] = float(row[k])
    return rows


def pyplot():
    """``matplotlib.pyplot`` with the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


FIGURE_FORMATS = ("png", "pdf", "svg")


def save_figure(fig, path: str | Path, *, dpi: int = 110, tight: bool = False) -> Path:
    """Save ``fig`` atomically in the format of ``path``'s suffix (``.png``, ``.pdf`` or
    ``.svg``; ``dpi`` sets the resolution of a PNG and of the rasterized parts of the
    others) and close it; returns the path."""
    fmt = Path(path).suffix.lower().lstrip(".")
    try:
        if fmt not in FIGURE_FORMATS:
            raise ValueError(f"path: expected a figure file ending in "
                             f"{', '.join('.' + f for f in FIGURE_FORMATS)}, got {path}")
        kw = {"bbox_inches": "tight"} if tight else {}
        # a fixed date in PDF/SVG metadata: the same figure gives the same bytes
        meta = {"Creator": "mtm-jax", **({"CreationDate": None} if fmt == "pdf" else
                                         {"Date": None} if fmt == "svg" else {})}
        return write_atomic(path, lambda f: fig.savefig(f, format=fmt, dpi=dpi,
                                                        metadata=meta, **kw))
    finally:
        pyplot().close(fig)


def quantity(value: float, unit: str = "", digits: int = 3) -> str:
    """``value`` with ``digits`` significant digits and its unit (``"1.23e-06 mm"``,
    ``"0.0421 mm"``), for figures and logs: ``f"{v:.4f}"`` prints small errors as 0."""
    text = f"{value:.{digits}g}"
    return f"{text} {unit}" if unit else text


def write_summary(path: str | Path, summary: dict) -> Path:
    """``summary.json``: indented JSON, numpy values converted, written atomically."""
    return write_bytes(path, json_bytes(summary))


def status_names(codes) -> np.ndarray:
    """The :class:`mtm_jax.Status` names of status codes (any shape): ``"SUCCESS"``, ...,
    for the tables' ``status_name`` column (the codes stay in ``status``)."""
    from mtm_jax.results import Status

    codes = np.asarray(codes)
    names = np.array([m.name for m in Status], dtype=object)
    lookup = {int(m): i for i, m in enumerate(Status)}
    return names[np.vectorize(lookup.__getitem__, otypes=[np.intp])(codes)] if codes.size \
        else np.empty(codes.shape, object)


def status_counts(codes) -> dict[str, int]:
    """``{status name: count}`` of status codes (any shape), most frequent first."""
    names, counts = np.unique(status_names(codes).astype(str), return_counts=True)
    order = np.argsort(-counts, kind="stable")
    return {str(names[i]): int(counts[i]) for i in order}


def status_text(counts: dict[str, int], *, exclude_success: bool = False) -> str:
    """``{name: count}`` as ``"3 Status.MAX_STEPS, 1 Status.NOT_CERTIFIED"``, for logs."""
    items = [(k, n) for k, n in counts.items() if not (exclude_success and k == "SUCCESS")]
    return ", ".join(f"{n} Status.{k}" for k, n in items) or "none"


def log(message: str) -> None:
    """A one-line note on stderr (what every command prints besides its progress)."""
    print(message, file=sys.stderr, flush=True)


__all__ = [
    "columns_of",
    "csv_bytes",
    "device_info",
    "FIGURE_FORMATS",
    "log",
    "pyplot",
    "quantity",
    "read_csv",
    "save_figure",
    "status_counts",
    "status_names",
    "status_text",
    "versions",
    "write_summary",
    "write_table",
]

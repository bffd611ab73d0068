"""Sweep configurations: a strict YAML schema parsed into typed, frozen dataclasses.

Reusable strict parsing (for ``experiments/`` configs too)
----------------------------------------------------------
- :func:`load_yaml` reads a file with ``yaml.safe_load`` and returns the root
  :class:`Node`; a missing file, bad YAML or an empty document is a :class:`ConfigError`.
- A :class:`Node` is a value plus its key path (``queries.count``, ``bounds.segments[1].to``)
  and its file. Its methods check and convert, and raise a :class:`ConfigError` naming the
  file, the key path and what was expected:

  - ``node.mapping(allowed, required=())`` -- a mapping with only these keys (an unknown
    key is an error that suggests the closest allowed one);
  - ``node.variant(tag, {value: allowed keys})`` -- a mapping whose ``tag`` key (e.g.
    ``kind``) selects which other keys are allowed;
  - ``node.get(key, default)`` -- a child node (a missing key gives ``default``, wrapped;
    a missing required key is an error if no default is given);
  - ``node.as_int(min=, max=)``, ``node.as_float(min=, max=, finite=True)``,
    ``node.as_bool()``, ``node.as_str(choices=)``, ``node.as_list(min_len=)`` (child
    nodes with ``[i]`` paths), ``node.as_floats(length=)`` (a number or a list of numbers),
    ``node.is_null()``;
  - ``node.error(expected)`` -- a :class:`ConfigError` for this node, to raise for checks
    the getters do not cover.

  Example::

      root = load_yaml(path)
      root.mapping({"name", "queries"}, required={"queries"})
      count = root.get("queries").mapping({"count"}).get("count").as_int(min=1)

The sweep schema (see ``configs/*.yaml`` for annotated examples)
----------------------------------------------------------------
Top-level keys: ``name``, ``dataset``, ``queries``, ``bounds``, ``solver``, ``chunk_size``,
``output``, ``figures``, ``sweep``.

``dataset``: ``source: lasa`` (``shapes``: ``all`` or names, ``demos``: ``all`` or indices
0-6, ``resample``: null or T), ``source: files`` (``files``: paths relative to the config
file, one demo each, ``resample``), or ``source: sine`` (``samples``, ``periods``,
``amplitude``: the paper's Fig. 2 demo).

``queries`` (new starts and goals, drawn per demo): ``kind: random`` (``count``, ``seed``,
``start_offset``, ``goal_offset``: half-widths of uniform boxes around the demo's own start
and goal, a number or one per dimension), ``kind: grid`` (``points`` per axis, offsets as
for random; a zero half-width gives one point), or ``kind: explicit`` (``starts`` and
``goals``: lists of absolute points, the same for every demo).

``bounds``: ``kind: none``; ``kind: box`` (``lower``, ``upper``: a number, one per
dimension, or null for unbounded); ``kind: segments`` (``segments``: a list of
``{from, to, lower, upper}`` with ``from``/``to`` fractions of the trajectory, 0 = first
sample, 1 = last; sample ``t`` is in a segment when ``from <= t / (T - 1) < to``, and the
segment ending at 1 includes the last sample; segments must not overlap; samples outside
every segment are unbounded: the paper's Fig. 2); ``kind: band`` (a band around the
straight line from each query's new start to its new goal: ``width`` in data units, or
``relative_width``, a fraction of the demo's largest deviation from its own chord in each
dimension). The band always contains the start and goal, so it is always feasible; since
the unbounded reproduction (the demo plus a linear ramp) deviates from the new line exactly
as the demo deviates from its chord, a ``relative_width < 1`` cuts into every reproduction
on the part of the trajectory that deviates most.

``solver``: ``name`` (``exact``, ``lbfgsb``, ``scipy``) and ``options`` (the solver's
fields, e.g. ``max_ipm_iterations``). ``chunk_size``: queries per ``morph_batch`` call (the
last chunk is padded, so one compilation serves a whole run). The default, 140, keeps the
solver's arrays at T = 1000, D = 2 within a CPU core's L2 cache (measured: about twice the
throughput of 1050 on a 2-core Xeon); GPUs want thousands.

``output``: ``dir`` (relative to the working directory; ``--out`` overrides),
``trajectories`` (write ``.npz`` trajectories), ``table`` (``auto``: Parquet if pyarrow is
installed else CSV, ``parquet``, ``csv``). ``figures``: ``enabled``, ``overview``,
``per_shape``, ``queries_per_demo``.

``sweep``: a mapping from dotted key paths to lists of values, e.g.
``{dataset.resample: [250, 1000], bounds.relative_width: [0.3, 0.6]}``; the Cartesian
product expands to runs ``run0, run1, ...`` (without ``sweep``, one run ``run0``).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

_MISSING = object()


class ConfigError(ValueError):
    """A user's configuration is invalid. The message names the file, the key path and
    what was expected, e.g. ``sweep.yaml: queries.count: expected an integer >= 1, got 0``.

    Attributes:
        file: the configuration file (a string).
        key: the dotted key path, ``""`` for the whole document.
        expected: what was expected (and, usually, what was found).
    """

    def __init__(self, file: str, key: str, expected: str):
        self.file, self.key, self.expected = str(file), key, expected
        where = f"{self.file}: {key}" if key else self.file
        super().__init__(f"{where}: {expected}")


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


@dataclass(frozen=True)
class Node:
    """A configuration value with its key path and file, for strict parsing.

    Attributes:
        value: the parsed YAML value (mapping, list, str, int, float, bool or None).
        path: the dotted key path, ``""`` for the root.
        file: the file it came from.
    """

    value: Any
    path: str
    file: str

    def error(self, expected: str, *, show_value: bool = True) -> ConfigError:
        """A :class:`ConfigError` for this node: ``expected ..., got <value>``."""
        got = f", got {_show(self.value)}" if show_value else ""
        return ConfigError(self.file, self.path, f"expected {expected}{got}")

    def _child_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def is_null(self) -> bool:
        return self.value is None

    def mapping(self, allowed: Iterable[str], required: Iterable[str] = ()) -> "Node":
        """Check that this is a mapping whose keys are all in ``allowed`` and include every
        key of ``required``; returns ``self``."""
        allowed = list(allowed)
        if not isinstance(self.value, dict):
            raise self.error(f"a mapping with keys from {{{', '.join(sorted(allowed))}}}")
        for key in self.value:
            if not isinstance(key, str) or key not in allowed:
                close = difflib.get_close_matches(str(key), allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ConfigError(
                    self.file,
                    self._child_path(str(key)),
                    f"unknown key{hint}; expected one of {', '.join(sorted(allowed))}",
                )
        for key in required:
            if key not in self.value:
                raise ConfigError(self.file, self._child_path(key), "missing required key")
        return self

    def variant(self, tag: str, variants: dict[str, Iterable[str]]) -> str:
        """A mapping whose ``tag`` key picks a variant, each with its own allowed keys
        (the tag included); returns the tag's value. E.g.
        ``node.variant("kind", {"none": ("kind",), "box": ("kind", "lower", "upper")})``.
        """
        every = sorted({k for keys in variants.values() for k in keys} | {tag})
        self.mapping(every, required=(tag,))
        choice = self.get(tag).as_str(choices=list(variants))
        allowed = list(variants[choice])
        for key in self.value:
            if key != tag and key not in allowed:
                raise ConfigError(
                    self.file, self._child_path(key),
                    f"not a setting of {tag}: {choice}; expected one of {', '.join(allowed)}",
                )
        return choice

    def has(self, key: str) -> bool:
        return isinstance(self.value, dict) and key in self.value

    def get(self, key: str, default: Any = _MISSING) -> "Node":
        """The child ``key`` (call :meth:`mapping` first); ``default`` if it is absent."""
        if self.has(key):
            return Node(self.value[key], self._child_path(key), self.file)
        if default is _MISSING:
            raise ConfigError(self.file, self._child_path(key), "missing required key")
        return Node(default, self._child_path(key), self.file)

    def as_int(self, *, min: int | None = None, max: int | None = None) -> int:
        v = self.value
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(_range_text("an integer", min, max))
        if (min is not None and v < min) or (max is not None and v > max):
            raise self.error(_range_text("an integer", min, max))
        return v

    def as_float(
        self, *, min: float | None = None, max: float | None = None, finite: bool = True
    ) -> float:
        """A number (an int is accepted); ``finite=False`` also accepts ``.inf``/``-.inf``."""
        v = self.value
        kind = "a finite number" if finite else "a number"
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            raise self.error(_range_text(kind, min, max))
        v = float(v)
        if finite and not math.isfinite(v):
            raise self.error(_range_text(kind, min, max))
        if (min is not None and v < min) or (max is not None and v > max):
            raise self.error(_range_text(kind, min, max))
        return v

    def as_bool(self) -> bool:
        if not isinstance(self.value, bool):
            raise self.error("true or false")
        return self.value

    def as_str(self, *, choices: Iterable[str] | None = None) -> str:
        choices = None if choices is None else list(choices)
        what = "a string" if choices is None else f"one of {', '.join(choices)}"
        if not isinstance(self.value, str) or (choices is not None and self.value not in choices):
            raise self.error(what)
        return self.value

    def as_list(self, *, min_len: int = 0) -> list["Node"]:
        """A list, as child nodes with paths ``key[i]``."""
        if not isinstance(self.value, list) or len(self.value) < min_len:
            need = "a list" if min_len == 0 else f"a list of at least {min_len} item(s)"
            raise self.error(need)
        return [Node(v, f"{self.path}[{i}]", self.file) for i, v in enumerate(self.value)]

    def as_floats(
        self, *, length: int | None = None, min: float | None = None, finite: bool = True
    ) -> float | tuple[float, ...]:
        """A number, or a list of numbers (of ``length`` items if given)."""
        if isinstance(self.value, list):
            items = self.as_list(min_len=1)
            if length is not None and len(items) != length:
                raise self.error(f"a number or a list of {length} numbers")
            return tuple(n.as_float(min=min, finite=finite) for n in items)
        return self.as_float(min=min, finite=finite)


def _range_text(kind: str, lo, hi) -> str:
    if lo is not None and hi is not None:
        return f"{kind} in [{lo}, {hi}]"
    if lo is not None:
        return f"{kind} >= {lo}"
    if hi is not None:
        return f"{kind} <= {hi}"
    return kind


def load_yaml(path) -> Node:
    """Read a YAML file (``yaml.safe_load``) as a root :class:`Node`.

    Raises:
        ConfigError: no such file, a directory, unreadable or invalid YAML, an empty file,
            or a top level that is not a mapping.
    """
    import yaml

    path = Path(path)
    if not path.exists():
        raise ConfigError(str(path), "", "no such configuration file")
    if not path.is_file():
        raise ConfigError(str(path), "", "expected a YAML file, got a directory")
    try:
        text = path.read_text(encoding="utf-8")
        value = yaml.safe_load(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(path), "", f"cannot read the file ({exc})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(str(path), "", f"invalid YAML{where}: {problem}") from None
    if value is None:
        raise ConfigError(str(path), "", "the file is empty; expected a mapping of settings")
    root = Node(value, "", str(path))
    if not isinstance(value, dict):
        raise root.error("a mapping of settings at the top level")
    return root


# --------------------------------------------------------------------------- the schema

Floats = float | tuple[float, ...]  # a number, or one per dimension


@dataclass(frozen=True)
class LasaDataset:
    """LASA shapes: ``shapes`` names, ``demos`` indices (0-6), ``resample`` T or None."""

    shapes: tuple[str, ...]
    demos: tuple[int, ...]
    resample: int | None = None
    source: str = "lasa"


@dataclass(frozen=True)
class FileDataset:
    """User demos, one ``(T, D)`` file each (absolute paths); ``resample`` T or None."""

    files: tuple[str, ...]
    resample: int | None = None
    source: str = "files"


@dataclass(frozen=True)
class SineDataset:
    """The paper's Fig. 2 demo: ``amplitude * sin(2 pi periods s)``, ``s`` in [0, 1]."""

    samples: int
    periods: float = 1.0
    amplitude: float = 1.0
    source: str = "sine"


Dataset = LasaDataset | FileDataset | SineDataset


@dataclass(frozen=True)
class RandomQueries:
    """``count`` queries per demo; start/goal uniform within ``+-offset`` of the demo's."""

    count: int
    seed: int
    start_offset: Floats
    goal_offset: Floats
    kind: str = "random"


@dataclass(frozen=True)
class GridQueries:
    """Every combination of a start-offset grid and a goal-offset grid (``points`` per
    axis in ``[-offset, offset]``; one point where the offset is 0)."""

    points: int
    start_offset: Floats
    goal_offset: Floats
    kind: str = "grid"


@dataclass(frozen=True)
class ExplicitQueries:
    """Absolute ``starts`` and ``goals`` (lists of points), the same for every demo."""

    starts: tuple[tuple[float, ...], ...]
    goals: tuple[tuple[float, ...], ...]
    kind: str = "explicit"


Queries = RandomQueries | GridQueries | ExplicitQueries


@dataclass(frozen=True)
class NoBounds:
    kind: str = "none"


@dataclass(frozen=True)
class BoxBounds:
    """One box for every sample; ``None`` = unbounded on that side."""

    lower: Floats | None
    upper: Floats | None
    kind: str = "box"


@dataclass(frozen=True)
class Segment:
    """Bounds on the samples with ``start <= t / (T - 1) < stop`` (``stop == 1`` includes
    the last sample); ``None`` = unbounded on that side."""

    start: float
    stop: float
    lower: Floats | None
    upper: Floats | None


@dataclass(frozen=True)
class SegmentBounds:
    segments: tuple[Segment, ...]
    kind: str = "segments"


@dataclass(frozen=True)
class BandBounds:
    """A band around the straight line from the new start to the new goal: half-width
    ``width`` (data units) or ``relative_width`` (fraction of the demo's largest deviation
    from its chord, per dimension); exactly one is set."""

    width: Floats | None = None
    relative_width: float | None = None
    kind: str = "band"


Bounds = NoBounds | BoxBounds | SegmentBounds | BandBounds


@dataclass(frozen=True)
class SolverSpec:
    """A solver by name with its constructor options (the solver's dataclass fields)."""

    name: str = "exact"
    options: tuple[tuple[str, Any], ...] = ()

    def build(self):
        """The solver instance (``mtm_jax.Exact(**options)`` etc.)."""
        return _SOLVER_CLASSES()[self.name](**dict(self.options))


@dataclass(frozen=True)
class OutputSpec:
    dir: str
    trajectories: bool = True
    table: str = "auto"


@dataclass(frozen=True)
class FigureSpec:
    enabled: bool = True
    overview: bool = True
    per_shape: bool = True
    queries_per_demo: int = 3


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything that determines its numbers.

    Attributes:
        name: ``run0``, ``run1``, ...
        params: the sweep's values for this run, ``{dotted key: value}`` (empty without a
            ``sweep`` section).
    """

    name: str
    params: tuple[tuple[str, Any], ...]
    dataset: Dataset
    queries: Queries
    bounds: Bounds
    solver: SolverSpec
    chunk_size: int

    def hash(self, extra: dict | None = None) -> str:
        """A sha256 of everything that determines this run's results (not its name), plus
        ``extra`` (e.g. versions, file digests)."""
        payload = {"spec": _jsonable(dataclasses.asdict(self)), "extra": extra or {}}
        payload["spec"].pop("name")
        payload["spec"].pop("params")
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class SweepConfig:
    """A parsed sweep configuration.

    Attributes:
        file: the configuration file.
        name: the sweep's name (default: the file's stem).
        runs: the expanded runs (at least one).
        output, figures: output settings (do not change the numbers).
        raw: the parsed YAML document, echoed into ``summary.json``.
    """

    file: str
    name: str
    runs: tuple[RunSpec, ...]
    output: OutputSpec
    figures: FigureSpec
    raw: dict = field(compare=False, repr=False)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _SOLVER_CLASSES():
    import mtm_jax

    return {"exact": mtm_jax.Exact, "lbfgsb": mtm_jax.LBFGSB, "scipy": mtm_jax.ScipyLBFGSB}


_TOP_KEYS = (
    "name", "dataset", "queries", "bounds", "solver", "chunk_size", "output", "figures",
    "sweep",
)
_RUN_KEYS = ("dataset", "queries", "bounds", "solver", "chunk_size")


def load_config(path) -> SweepConfig:
    """Parse and validate a sweep configuration file (schema in the module docstring).

    Raises:
        ConfigError: naming the file, the key path and what was expected.
    """
    root = load_yaml(path)
    root.mapping(_TOP_KEYS, required=("dataset", "queries", "output"))
    base_dir = Path(root.file).resolve().parent
    name = root.get("name", Path(root.file).stem).as_str()
    output = _parse_output(root.get("output"))
    figures = _parse_figures(root.get("figures", {}))
    runs = []
    for i, params in enumerate(_expand_sweep(root)):
        doc = copy.deepcopy(root.value)
        for key, value_node in params:
            _set_path(doc, key, value_node.value, root.file)
        run_root = Node(doc, "", root.file)
        try:
            runs.append(_parse_run(run_root, f"run{i}", params, base_dir))
        except ConfigError as exc:
            if not params:
                raise
            values = ", ".join(f"{k} = {_show(n.value)}" for k, n in params)
            raise ConfigError(exc.file, exc.key, f"{exc.expected} (in the sweep run with {values})") from None
    return SweepConfig(root.file, name, tuple(runs), output, figures, root.value)


def _expand_sweep(root: Node) -> list[tuple[tuple[str, Node], ...]]:
    if not root.has("sweep"):
        return [()]
    sweep = root.get("sweep")
    if not isinstance(sweep.value, dict) or not sweep.value:
        raise sweep.error("a mapping from dotted key paths (e.g. dataset.resample) to lists of values")
    axes = []
    for key in sweep.value:
        node = sweep.get(key) if isinstance(key, str) else None
        if node is None:
            raise sweep.error("string keys (dotted key paths)")
        head = key.split(".")[0]
        if head not in _RUN_KEYS:
            raise ConfigError(
                root.file, f"sweep.{key}",
                f"can only vary keys under {', '.join(_RUN_KEYS)}",
            )
        values = node.as_list(min_len=1)
        axes.append([(key, v) for v in values])
    return [tuple(combo) for combo in itertools.product(*axes)]


def _set_path(doc: dict, dotted: str, value, file: str) -> None:
    parts = dotted.split(".")
    if not all(parts):
        raise ConfigError(file, f"sweep.{dotted}", "expected a dotted key path like bounds.width")
    cur = doc
    for i, part in enumerate(parts[:-1]):
        nxt = cur.setdefault(part, {})
        if not isinstance(nxt, dict):
            prefix = ".".join(parts[: i + 1])
            raise ConfigError(
                file, f"sweep.{dotted}", f"{prefix} is not a mapping, so it has no key {parts[i + 1]!r}"
            )
        cur = nxt
    cur[parts[-1]] = value


def _parse_run(root: Node, name: str, params, base_dir: Path) -> RunSpec:
    dataset = _parse_dataset(root.get("dataset"), base_dir)
    queries = _parse_queries(root.get("queries"))
    bounds = _parse_bounds(root.get("bounds", {"kind": "none"}))
    solver = _parse_solver(root.get("solver", {"name": "exact"}))
    chunk = root.get("chunk_size", 140).as_int(min=1)
    frozen_params = tuple((k, _freeze(n.value)) for k, n in params)
    return RunSpec(name, frozen_params, dataset, queries, bounds, solver, chunk)


def _freeze(value):
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((k, _freeze(v)) for k, v in value.items()))
    return value


def _resample_of(node: Node) -> int | None:
    r = node.get("resample", None)
    return None if r.is_null() else r.as_int(min=3)


def _parse_dataset(node: Node, base_dir: Path) -> Dataset:
    source = node.variant("source", {
        "lasa": ("shapes", "demos", "resample"),
        "files": ("files", "resample"),
        "sine": ("samples", "periods", "amplitude"),
    })
    if source == "lasa":
        return _parse_lasa(node)
    if source == "files":
        items = node.get("files").as_list(min_len=1)
        paths = []
        for item in items:
            rel = item.as_str()
            full = (base_dir / rel).resolve()
            if not full.is_file():
                raise item.error(f"an existing demo file (looked for {full})")
            if full.suffix.lower() not in (".npy", ".npz", ".csv"):
                raise item.error("a .npy, .npz or .csv file")
            paths.append(str(full))
        return FileDataset(tuple(paths), _resample_of(node))
    return SineDataset(
        node.get("samples").as_int(min=3),
        node.get("periods", 1.0).as_float(min=0.0),
        node.get("amplitude", 1.0).as_float(),
    )


def _parse_lasa(node: Node) -> LasaDataset:
    from mtm_jax.data import lasa_shapes

    available = lasa_shapes()
    shapes_node = node.get("shapes", "all")
    if shapes_node.value == "all":
        shapes = tuple(available)
    else:
        items = shapes_node.as_list(min_len=1) if isinstance(shapes_node.value, list) else None
        if items is None:
            raise shapes_node.error("'all' or a list of LASA shape names")
        shapes = []
        for item in items:
            s = item.as_str()
            if s not in available:
                close = difflib.get_close_matches(s, available, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise item.error(f"a LASA shape name{hint}; available: {', '.join(available)}")
            if s in shapes:
                raise item.error("each shape once")
            shapes.append(s)
        shapes = tuple(shapes)
    demos_node = node.get("demos", "all")
    if demos_node.value == "all":
        demos = tuple(range(7))
    else:
        if not isinstance(demos_node.value, list):
            raise demos_node.error("'all' or a list of demo indices 0-6")
        demos = tuple(n.as_int(min=0, max=6) for n in demos_node.as_list(min_len=1))
        if len(set(demos)) != len(demos):
            raise demos_node.error("each demo index once")
    return LasaDataset(shapes, demos, _resample_of(node))


def _parse_offset(node: Node) -> Floats:
    return node.as_floats(min=0.0)


def _parse_queries(node: Node) -> Queries:
    kind = node.variant("kind", {
        "random": ("count", "seed", "start_offset", "goal_offset"),
        "grid": ("points", "start_offset", "goal_offset"),
        "explicit": ("starts", "goals"),
    })
    if kind == "random":
        return RandomQueries(
            node.get("count").as_int(min=1),
            node.get("seed").as_int(min=0),
            _parse_offset(node.get("start_offset")),
            _parse_offset(node.get("goal_offset")),
        )
    if kind == "grid":
        return GridQueries(
            node.get("points").as_int(min=1),
            _parse_offset(node.get("start_offset")),
            _parse_offset(node.get("goal_offset")),
        )
    starts_n, goals_n = node.get("starts"), node.get("goals")
    starts = _parse_points(starts_n)
    goals = _parse_points(goals_n)
    if len(goals) != len(starts):
        raise goals_n.error(f"as many goals as starts ({len(starts)})", show_value=False)
    if len({len(p) for p in starts + goals}) != 1:
        raise goals_n.error("points of one dimension, like every start", show_value=False)
    return ExplicitQueries(starts, goals)


def _parse_points(node: Node) -> tuple[tuple[float, ...], ...]:
    points = []
    for item in node.as_list(min_len=1):
        value = item.as_floats()
        points.append(value if isinstance(value, tuple) else (value,))
    return tuple(points)


def _parse_bound_value(node: Node) -> Floats | None:
    return None if node.is_null() else node.as_floats(finite=True)


def _parse_bounds(node: Node) -> Bounds:
    kind = node.variant("kind", {
        "none": (),
        "box": ("lower", "upper"),
        "segments": ("segments",),
        "band": ("width", "relative_width"),
    })
    if kind == "none":
        return NoBounds()
    if kind == "box":
        lower = _parse_bound_value(node.get("lower", None))
        upper = _parse_bound_value(node.get("upper", None))
        if lower is None and upper is None:
            raise node.error("at least one of lower, upper (or kind: none)", show_value=False)
        _check_order(node, lower, upper)
        return BoxBounds(lower, upper)
    if kind == "segments":
        segs = []
        for item in node.get("segments").as_list(min_len=1):
            item.mapping(("from", "to", "lower", "upper"), required=("from", "to"))
            start = item.get("from").as_float(min=0.0, max=1.0)
            stop_node = item.get("to")
            stop = stop_node.as_float(min=0.0, max=1.0)
            if stop <= start:
                raise stop_node.error(f"a fraction > from ({start})")
            lower = _parse_bound_value(item.get("lower", None))
            upper = _parse_bound_value(item.get("upper", None))
            if lower is None and upper is None:
                raise item.error("at least one of lower, upper", show_value=False)
            _check_order(item, lower, upper)
            segs.append(Segment(start, stop, lower, upper))
        order = sorted(range(len(segs)), key=lambda i: segs[i].start)
        for a, b in zip(order, order[1:]):
            if segs[b].start < segs[a].stop:
                raise ConfigError(
                    node.file, f"{node.path}.segments[{b}]",
                    f"segments must not overlap; from = {segs[b].start} is inside "
                    f"segment [{a}] ({segs[a].start} to {segs[a].stop})",
                )
        return SegmentBounds(tuple(segs))
    has_w, has_r = node.has("width"), node.has("relative_width")
    if has_w == has_r:
        raise node.error("exactly one of width, relative_width", show_value=False)
    if has_w:
        return BandBounds(width=node.get("width").as_floats(min=0.0))
    return BandBounds(relative_width=node.get("relative_width").as_float(min=0.0))


def _check_order(node: Node, lower, upper) -> None:
    if lower is None or upper is None:
        return
    lo = lower if isinstance(lower, tuple) else (lower,)
    hi = upper if isinstance(upper, tuple) else (upper,)
    if len(lo) > 1 and len(hi) > 1 and len(lo) != len(hi):
        raise node.get("upper").error(f"as many values as lower ({len(lo)})")
    for i in range(max(len(lo), len(hi))):
        a, b = lo[i % len(lo)], hi[i % len(hi)]
        if a > b:
            raise node.get("upper").error(f"upper >= lower ({_show(lower)}) in every dimension")


def _parse_solver(node: Node) -> SolverSpec:
    node.mapping(("name", "options"))
    name = node.get("name", "exact").as_str(choices=("exact", "lbfgsb", "scipy"))
    opts_node = node.get("options", {})
    cls = _SOLVER_CLASSES()[name]
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    opts_node.mapping(fields)
    options = []
    for key in sorted(opts_node.value):
        child = opts_node.get(key)
        default = fields[key].default
        if isinstance(default, bool):
            val = child.as_bool()
        elif isinstance(default, int):
            val = child.as_int(min=0)
        elif isinstance(default, float):
            val = child.as_float(min=0.0)
        else:
            raise child.error("an option this configuration format can set (numbers, booleans)")
        options.append((key, val))
    spec = SolverSpec(name, tuple(options))
    try:
        spec.build()
    except (TypeError, ValueError) as exc:
        raise opts_node.error(f"valid options for solver {name} ({exc})") from None
    return spec


def _parse_output(node: Node) -> OutputSpec:
    node.mapping(("dir", "trajectories", "table"), required=("dir",))
    out_dir = node.get("dir").as_str()
    if not out_dir.strip():
        raise node.get("dir").error("a non-empty folder path")
    return OutputSpec(
        out_dir,
        node.get("trajectories", True).as_bool(),
        node.get("table", "auto").as_str(choices=("auto", "parquet", "csv")),
    )


def _parse_figures(node: Node) -> FigureSpec:
    node.mapping(("enabled", "overview", "per_shape", "queries_per_demo"))
    return FigureSpec(
        node.get("enabled", True).as_bool(),
        node.get("overview", True).as_bool(),
        node.get("per_shape", True).as_bool(),
        node.get("queries_per_demo", 3).as_int(min=0),
    )


__all__ = [
    "BandBounds",
    "BoxBounds",
    "ConfigError",
    "ExplicitQueries",
    "FigureSpec",
    "FileDataset",
    "GridQueries",
    "LasaDataset",
    "NoBounds",
    "Node",
    "OutputSpec",
    "RandomQueries",
    "RunSpec",
    "Segment",
    "SegmentBounds",
    "SineDataset",
    "SolverSpec",
    "SweepConfig",
    "load_config",
    "load_yaml",
]

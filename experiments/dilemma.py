"""The stability / pattern-preserving dilemma (paper, section 4 and Fig. 4) on LASA.

For every LASA shape, the first ``demos`` demos, and ``count`` new start/goal pairs per demo
(uniform boxes around the demo's own start and goal), three methods imitate the demo:

- MTM: :func:`mtm_jax.morph_batch`, unbounded (the closed form; no parameter);
- DMP: :class:`mtm_jax.baselines.DMP` on a grid of time constants ``tau = c * tau_demo``
  (``c`` in ``tau_factors``) times canonical decays ``alpha_s``, for each forcing-term
  ``scaling``; the rollout horizon is fixed to the demo's duration (``T`` samples at the
  demo's ``dt``), so ``c > 1`` leaves the motion unfinished and ``c < 1`` finishes it early
  (see :mod:`mtm_jax.baselines.dmp` for exactly what tau means);
- LTE: :class:`mtm_jax.baselines.LTE` with soft endpoint constraints of weight ``weight``.

Every trajectory is scored with :func:`mtm_jax.metrics.evaluate`. Outputs, in the output
folder (each file written atomically):

- ``results.csv``: one row per (shape, demo, query, method setting);
- ``summary.md``: median and 90th percentile of every metric per method setting, over the
  queries every setting could run, and findings stated from those numbers;
- ``pareto.png``: median goal error against median shape error, one point per DMP tau;
- ``overlay.png``: Fig. 4-style paths for a few shapes;
- ``run.json``: timings, versions, the parsed configuration.

Each finished shape is saved under ``parts/`` (keyed by a hash of the configuration), so an
interrupted run resumes where it stopped. Run it with ``mtm dilemma CONFIG [--out DIR]`` or
``python -m experiments.dilemma CONFIG [--out DIR]``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from mtm_jax.atomic import write_bytes_atomic
from mtm_jax.config import ConfigError, Node, load_yaml

_SCALINGS = ("goal", "none")
_SUMMARY_METRICS = ("goal_error", "final_speed", "start_error", "frechet", "dtw", "area",
                    "sea", "pattern_cost")
_METRIC_TEXT = {
    "goal_error": "goal error (mm)",
    "final_speed": "final speed (mm/s)",
    "start_error": "start error (mm)",
    "frechet": "Frechet (norm.)",
    "dtw": "DTW (norm.)",
    "area": "area (norm.)",
    "sea": "SEA (norm.)",
    "pattern_cost": "J (mm^2/sample^4)",
}


# --------------------------------------------------------------------------- configuration

@dataclass(frozen=True)
class DilemmaConfig:
    """The parsed ``configs/dilemma.yaml`` (see that file for every key's meaning)."""

    file: str
    shapes: tuple[str, ...]
    demos: int
    resample: int
    count: int
    seed: int
    start_offset: float
    goal_offset: float
    n_weights: int
    alpha_y: float
    substeps: int
    scalings: tuple[str, ...]
    tau_factors: tuple[float, ...]
    alpha_s: tuple[float, ...]
    lte_weight: float
    overlay_shapes: tuple[str, ...]
    pareto_metric: str
    out_dir: str

    def digest(self) -> str:
        """Hash of everything that changes the results (not the output folder)."""
        fields = dataclasses.asdict(self)
        for key in ("file", "out_dir", "overlay_shapes", "pareto_metric"):
            fields.pop(key)
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]


def _floats(node: Node, *, min: float, strictly: bool = True) -> tuple[float, ...]:
    items = node.as_list(min_len=1)
    out = []
    for item in items:
        val = item.as_float(min=min)
        if strictly and val <= min:
            raise item.error(f"a number > {min}")
        out.append(val)
    if len(set(out)) != len(out):
        raise node.error("distinct numbers")
    return tuple(out)


def load_config(path) -> DilemmaConfig:
    """Parse and check a dilemma configuration strictly.

    Raises:
        ConfigError: naming the file, the key path and what was expected.
    """
    from mtm_jax.data import lasa_shapes

    root = load_yaml(path).mapping(
        {"name", "data", "queries", "dmp", "lte", "plots", "output"},
        required={"data", "queries", "dmp", "lte"},
    )
    data = root.get("data").mapping({"shapes", "demos", "resample"}, required={"shapes"})
    known = lasa_shapes()
    shapes_node = data.get("shapes")
    if shapes_node.value == "all":
        shapes = tuple(known)
    else:
        shapes = tuple(n.as_str(choices=known) for n in shapes_node.as_list(min_len=1))
        if len(set(shapes)) != len(shapes):
            raise shapes_node.error("distinct shape names")
    demos = data.get("demos", 7).as_int(min=1, max=7)
    resample = data.get("resample", 100).as_int(min=10)

    q = root.get("queries").mapping({"count", "seed", "start_offset", "goal_offset"},
                                    required={"count"})
    count = q.get("count").as_int(min=1)
    seed = q.get("seed", 0).as_int(min=0)
    start_offset = q.get("start_offset", 15.0).as_float(min=0.0)
    goal_offset = q.get("goal_offset", 10.0).as_float(min=0.0)

    dmp = root.get("dmp").mapping(
        {"n_weights", "alpha_y", "substeps", "scaling", "tau_factors", "alpha_s"},
        required={"tau_factors", "alpha_s"},
    )
    n_weights = dmp.get("n_weights", 10).as_int(min=2, max=resample)
    alpha_y = dmp.get("alpha_y", 25.0).as_float(min=0.0)
    if alpha_y <= 0:
        raise dmp.get("alpha_y").error("a number > 0")
    substeps = dmp.get("substeps", 4).as_int(min=1)
    scaling_node = dmp.get("scaling", ["goal"])
    if isinstance(scaling_node.value, str):
        scalings = (scaling_node.as_str(choices=_SCALINGS),)
    else:
        scalings = tuple(n.as_str(choices=_SCALINGS) for n in scaling_node.as_list(min_len=1))
        if len(set(scalings)) != len(scalings):
            raise scaling_node.error("distinct scalings")
    tau_factors = _floats(dmp.get("tau_factors"), min=0.0)
    alpha_s = _floats(dmp.get("alpha_s"), min=0.0)

    lte = root.get("lte").mapping({"weight"}, required={"weight"})
    lte_weight = lte.get("weight").as_float(min=0.0)
    if lte_weight <= 0:
        raise lte.get("weight").error("a number > 0")

    plots = root.get("plots", {}).mapping({"overlay_shapes", "pareto_metric"})
    ov_node = plots.get("overlay_shapes", [])
    overlay = tuple(n.as_str(choices=shapes) for n in ov_node.as_list())
    pareto_metric = plots.get("pareto_metric", "frechet").as_str(
        choices=("frechet", "dtw", "area", "sea"))
    output = root.get("output", {}).mapping({"dir"})
    out_dir = output.get("dir", "results/dilemma").as_str()
    return DilemmaConfig(str(path), shapes, demos, resample, count, seed, start_offset,
                         goal_offset, n_weights, alpha_y, substeps, scalings, tau_factors,
                         alpha_s, lte_weight, overlay, pareto_metric, out_dir)


# --------------------------------------------------------------------------- method settings

@dataclass(frozen=True)
class Setting:
    """One method with its parameters; DMP fields are ``None`` for MTM and LTE."""

    method: str
    scaling: str | None = None
    tau_factor: float | None = None
    alpha_s: float | None = None

    @property
    def label(self) -> str:
        if self.method != "dmp":
            return self.method.upper()
        return f"DMP {self.scaling} tau={self.tau_factor:g} alpha_s={self.alpha_s:g}"

    def key(self) -> tuple:
        return (self.method, self.scaling or "", _num(self.tau_factor), _num(self.alpha_s))


def _num(x) -> str:
    return "" if x is None else f"{x:g}"


def settings(cfg: DilemmaConfig) -> list[Setting]:
    """MTM, LTE, then DMP for every scaling x alpha_s x tau factor."""
    out = [Setting("mtm"), Setting("lte")]
    for sc in cfg.scalings:
        for a in cfg.alpha_s:
            for c in cfg.tau_factors:
                out.append(Setting("dmp", sc, c, a))
    return out


# --------------------------------------------------------------------------- computation

class ShapeQueries:
    """The demos of one shape and the queries drawn for them (``n = demos * count``)."""

    def __init__(self, cfg: DilemmaConfig, shape: str):
        from mtm_jax.data import load_lasa

        data = load_lasa(shape, resample=cfg.resample)
        if data.positions.shape[0] < cfg.demos:
            raise ValueError(
                f"{shape}: has {data.positions.shape[0]} demos, the config asks for {cfg.demos}"
            )
        self.demos = data.positions[: cfg.demos]
        times = data.times[: cfg.demos]
        steps = np.diff(times, axis=1)
        self.dt = steps.mean(axis=1)
        uneven = np.abs(steps - self.dt[:, None]).max(axis=1) > 1e-9 * self.dt
        if uneven.any():
            raise ValueError(f"{shape}: demo {int(np.argmax(uneven))} is not uniformly sampled")
        # One generator per shape, seeded by the shape's index in the full list: the
        # queries of a shape do not depend on which other shapes are run.
        from mtm_jax.data import lasa_shapes

        rng = np.random.default_rng([cfg.seed, lasa_shapes().index(shape)])
        n_d, d = self.demos.shape[0], self.demos.shape[2]
        self.demo_index = np.repeat(np.arange(n_d), cfg.count)
        self.query_index = np.tile(np.arange(cfg.count), n_d)
        box = lambda half: rng.uniform(-half, half, size=(n_d * cfg.count, d))
        self.starts = self.demos[self.demo_index, 0] + box(cfg.start_offset)
        self.goals = self.demos[self.demo_index, -1] + box(cfg.goal_offset)


def _dmp_fits(cfg: DilemmaConfig, sq: ShapeQueries, scaling: str, alpha_s: float):
    """Stacked fits ``(n_demos, ...)``; demos the scaling cannot represent get NaN weights.

    Returns the fits and a bool ``(n_demos,)`` mask of the fitted demos.
    """
    from mtm_jax.baselines import DMP

    model = DMP(n_weights=cfg.n_weights, alpha_y=cfg.alpha_y, alpha_s=alpha_s,
                scaling=scaling, substeps=cfg.substeps)
    ok = np.ones(len(sq.demos), bool)
    if scaling == "goal":
        ok = ~(sq.demos[:, -1] == sq.demos[:, 0]).any(axis=1)
    template = dataclasses.replace(model, scaling="none").fit(sq.demos, sq.dt)
    fields = {k: np.array(v, copy=True) for k, v in template._asdict().items()}
    fields["goal_scaled"][:] = scaling == "goal"
    fields["weights"][~ok] = np.nan
    if ok.any():
        fitted = model.fit(sq.demos[ok], sq.dt[ok])
        for k, v in fitted._asdict().items():
            fields[k][ok] = v
    return type(template)(**fields), ok


def compute_shape(cfg: DilemmaConfig, shape: str) -> tuple[ShapeQueries, dict, dict]:
    """All trajectories of one shape.

    Returns:
        The queries, ``{setting: (n, T, D) trajectories}`` and ``{setting: (n,) bool}``
        (False where the method could not run: a DMP scaling that cannot represent a demo).
    """
    import jax

    import mtm_jax
    from mtm_jax.baselines import DMP, LTE

    sq = ShapeQueries(cfg, shape)
    n, t_count = len(sq.demo_index), sq.demos.shape[1]
    demos_q = sq.demos[sq.demo_index]
    traj, valid = {}, {}
    mtm = mtm_jax.morph_batch(demos_q, sq.starts, sq.goals)
    traj[Setting("mtm")] = np.asarray(mtm.x)
    valid[Setting("mtm")] = np.asarray(mtm.converged).all(axis=1)
    traj[Setting("lte")] = LTE(cfg.lte_weight).edit(demos_q, sq.starts, sq.goals)
    valid[Setting("lte")] = np.ones(n, bool)

    # Every DMP setting of the shape in one batched rollout.
    combos, fits, oks = [], [], []
    for sc in cfg.scalings:
        for a in cfg.alpha_s:
            w, ok = _dmp_fits(cfg, sq, sc, a)
            for c in cfg.tau_factors:
                combos.append(Setting("dmp", sc, c, a))
                fits.append(w)
                oks.append(ok[sq.demo_index])
    stacked = jax.tree_util.tree_map(
        lambda *leaves: np.concatenate([leaf[sq.demo_index] for leaf in leaves]), *fits)
    taus = np.concatenate([s.tau_factor * stacked.tau[i * n:(i + 1) * n]
                           for i, s in enumerate(combos)])
    rep = lambda a: np.concatenate([a] * len(combos))
    x = DMP(substeps=cfg.substeps).rollout(stacked, rep(sq.starts), rep(sq.goals), taus,
                                           t_count, rep(sq.dt[sq.demo_index]))
    for i, s in enumerate(combos):
        traj[s] = x[i * n:(i + 1) * n]
        valid[s] = oks[i] & np.isfinite(traj[s]).all(axis=(1, 2))
    return sq, traj, valid


def _shape_rows(cfg: DilemmaConfig, shape: str) -> list[dict]:
    from mtm_jax import metrics

    sq, traj, valid = compute_shape(cfg, shape)
    demos_q = sq.demos[sq.demo_index]
    dt_q = sq.dt[sq.demo_index]
    rows = []
    for s, x in traj.items():
        ok = valid[s]
        scores = {m: np.full(len(ok), np.nan) for m in metrics.METRICS}
        if ok.any():
            got = metrics.evaluate(x[ok], demos_q[ok], sq.starts[ok], sq.goals[ok], dt_q[ok])
            for m, val in got.items():
                scores[m][ok] = val
        status = "ok" if s.method != "dmp" else None
        for i in range(len(ok)):
            if status is None:
                st = "ok" if ok[i] else "unfittable"
            else:
                st = status if ok[i] else "not converged"
            rows.append({
                "shape": shape, "demo": int(sq.demo_index[i]), "query": int(sq.query_index[i]),
                "method": s.method, "scaling": s.scaling or "", "tau_factor": _num(s.tau_factor),
                "alpha_s": _num(s.alpha_s), "status": st,
                **{m: float(scores[m][i]) for m in metrics.METRICS},
            })
    return rows


# --------------------------------------------------------------------------- files

def _csv_bytes(rows: list[dict]) -> bytes:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue().encode()


def _read_csv(path: Path) -> list[dict]:
    from mtm_jax import metrics

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        row["demo"], row["query"] = int(row["demo"]), int(row["query"])
        for m in metrics.METRICS:
            row[m] = float(row[m])
    return rows


# --------------------------------------------------------------------------- summary

def _row_key(row: dict) -> tuple:
    return (row["method"], row["scaling"], row["tau_factor"], row["alpha_s"])


def summarize(rows: list[dict], cfg: DilemmaConfig) -> tuple[list[dict], int, int]:
    """Median and 90th percentile per setting, over the queries every setting ran.

    Returns:
        ``(table, n_common, n_total)``: one dict per setting (in :func:`settings` order)
        with ``label``, ``n`` and ``{metric}_median`` / ``{metric}_p90``.
    """
    by_query: dict[tuple, set] = {}
    for row in rows:
        q = (row["shape"], row["demo"], row["query"])
        by_query.setdefault(q, set())
        if row["status"] == "ok":
            by_query[q].add(_row_key(row))
    wanted = {s.key() for s in settings(cfg)}
    common = {q for q, keys in by_query.items() if wanted <= keys}
    table = []
    for s in settings(cfg):
        sel = [r for r in rows if _row_key(r) == s.key()
               and (r["shape"], r["demo"], r["query"]) in common]
        entry = {"setting": s, "label": s.label, "n": len(sel)}
        for m in _SUMMARY_METRICS:
            vals = np.array([r[m] for r in sel])
            entry[f"{m}_median"] = float(np.median(vals)) if len(vals) else math.nan
            entry[f"{m}_p90"] = float(np.percentile(vals, 90)) if len(vals) else math.nan
        table.append(entry)
    return table, len(common), len(by_query)


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "nan"
    if x == 0:
        return "0"
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.2e}"
    return f"{x:.3g}"


def _tau_sweep_finding(dmps: list[dict], scaling: str, alpha_s: float, shape: str) -> str:
    """One line on the ends of a tau sweep, relative to tau = the demo's duration."""
    row = sorted((e for e in dmps if e["setting"].scaling == scaling
                  and e["setting"].alpha_s == alpha_s), key=lambda e: e["setting"].tau_factor)
    lo, hi = row[0], row[-1]
    ref = next((e for e in row if e["setting"].tau_factor == 1.0), None)

    def describe(e):
        text = (f"tau x{e['setting'].tau_factor:g}: goal error {_fmt(e['goal_error_median'])} mm, "
                f"final speed {_fmt(e['final_speed_median'])} mm/s, {shape} "
                f"{_fmt(e[f'{shape}_median'])}")
        if ref is not None and ref is not e:
            r_shape = e[f"{shape}_median"] / ref[f"{shape}_median"]
            r_sea = e["sea_median"] / ref["sea_median"]
            text += f" ({r_shape:.2f}x tau x1; SEA {r_sea:.2f}x)"
        return text

    line = f"- DMP {scaling}, alpha_s={alpha_s:g}: {describe(lo)}; {describe(hi)}."
    if ref is not None and lo is not ref:
        kept = lo[f"{shape}_median"] <= 1.25 * ref[f"{shape}_median"]
        settled = (lo["goal_error_median"] <= 1.25 * ref["goal_error_median"]
                   and lo["final_speed_median"] <= ref["final_speed_median"])
        if kept and settled:
            line += (f" The small tau reaches the goal and keeps the path (goal error and "
                     f"{shape} within 25% of tau x1's, slower at the end); what it loses is "
                     f"the timing (SEA).")
        elif not kept and not settled:
            line += " The small tau neither keeps the path nor settles at the goal."
        elif kept:
            line += " The small tau keeps the path but ends farther from the goal than tau x1."
        else:
            line += " The small tau settles at the goal but loses the path."
    return line


def _findings(table: list[dict], cfg: DilemmaConfig) -> list[str]:
    """Plain statements read off the medians (nothing here is written by hand)."""
    mtm = next(e for e in table if e["setting"].method == "mtm")
    lte = next(e for e in table if e["setting"].method == "lte")
    dmps = [e for e in table if e["setting"].method == "dmp"]
    out = []
    for m in _SUMMARY_METRICS:
        med = f"{m}_median"
        best = min(table, key=lambda e: e[med])
        line = (f"- **{_METRIC_TEXT[m]}**: lowest median {_fmt(best[med])} by {best['label']}; "
                f"MTM {_fmt(mtm[med])}, LTE {_fmt(lte[med])}")
        if dmps:
            bd = min(dmps, key=lambda e: e[med])
            line += f", best DMP {_fmt(bd[med])} ({bd['label']})"
            if bd[med] < mtm[med]:
                line += ". **DMP beats MTM on this metric.**"
            else:
                line += "."
        out.append(line)
    shape = cfg.pareto_metric
    if dmps:
        both = [e for e in dmps if e["goal_error_median"] <= mtm["goal_error_median"]
                and e[f"{shape}_median"] <= mtm[f"{shape}_median"]]
        if both:
            out.append(f"- DMP settings at least as good as MTM on both median goal error and "
                       f"median {shape}: {', '.join(e['label'] for e in both)}.")
        else:
            out.append(f"- No DMP setting matches MTM on both median goal error and median "
                       f"{shape} at once.")
        for sc in cfg.scalings:
            for a in cfg.alpha_s:
                out.append(_tau_sweep_finding(dmps, sc, a, shape))
    if mtm["final_speed_median"] > 0:
        out.append(
            f"- MTM reaches the goal exactly but arrives moving (median final speed "
            f"{_fmt(mtm['final_speed_median'])} mm/s): unbounded MTM adds a linear ramp from the "
            f"start offset to the goal offset, whose slope is still there at the last sample "
            f"(the LASA demos themselves end at rest).")
    out.append("- J (the paper's eq. 2) is MTM's own objective, 0 for unbounded MTM by "
               "construction: it shows what MTM optimizes, not an independent judgement.")
    return out


def summary_markdown(table, n_common, n_total, cfg: DilemmaConfig, seconds: float,
                     resumed: int = 0) -> str:
    """The ``summary.md`` text: the table of :func:`summarize` and the findings."""
    resumed_text = f" ({resumed} shapes resumed from parts/)" if resumed else ""
    lines = [
        "# Stability / pattern-preserving dilemma on LASA (paper section 4, Fig. 4)",
        "",
        f"Config `{cfg.file}` (hash {cfg.digest()}): {len(cfg.shapes)} shapes x {cfg.demos} "
        f"demos x {cfg.count} queries, T = {cfg.resample}; new starts within "
        f"+-{cfg.start_offset:g} mm and goals within +-{cfg.goal_offset:g} mm of the demo's. "
        f"DMP: K = {cfg.n_weights} basis functions, alpha_y = {cfg.alpha_y:g}, "
        f"beta_y = alpha_y/4, horizon = the demo's duration, tau = factor x the demo's "
        f"duration. LTE weight {cfg.lte_weight:g}. Wall time {seconds:.1f} s{resumed_text}.",
        "",
        f"Statistics over the {n_common} of {n_total} queries that every setting could run"
        + ("" if n_common == n_total else
           " (the others have a demo whose start and goal coincide exactly in one dimension, "
           "which the goal-scaled DMP forcing term cannot represent)") + ".",
        "Cells: median / 90th percentile. Shape metrics (Frechet, DTW, area, SEA) are on "
        "shape-normalized trajectories (requested start -> 0, goal -> (1, 0)), in units of "
        "the start-goal distance; goal error, final speed and J are raw.",
        "",
    ]
    head = "| setting | n | " + " | ".join(_METRIC_TEXT[m] for m in _SUMMARY_METRICS) + " |"
    lines += [head, "|" + "---|" * (len(_SUMMARY_METRICS) + 2)]
    for e in table:
        cells = [f"{_fmt(e[f'{m}_median'])} / {_fmt(e[f'{m}_p90'])}" for m in _SUMMARY_METRICS]
        lines.append(f"| {e['label']} | {e['n']} | " + " | ".join(cells) + " |")
    lines += ["", "## Findings (from the medians above)", ""] + _findings(table, cfg)
    lines += ["", "## How to read this (properties of the methods, not results)", "",
              "- DMP: tau only rescales time (a rollout at c x tau is the one at tau played 1/c "
              "times as fast). With the horizon fixed to the demo's duration, a big tau cuts "
              "the same path short (goal missed, still moving: the paper's \"pattern "
              "preserved but falls short of stability\"); a small tau finishes it early, and "
              "the forcing term, extrapolated beyond the fitted phase, then either fades "
              "(fast phase decay, large alpha_s) or pushes the motion on (slow decay).",
              "- DMP goal scaling multiplies each dimension of the pattern by "
              "(g' - y0') / (g - y0) of that dimension: where a demo starts and ends at "
              "nearly the same coordinate (common in LASA, whose demos all end at the "
              "origin), a new start stretches or mirrors that dimension many times over.",
              "- Unbounded MTM is the demo plus a linear ramp between the endpoint offsets "
              "(J = 0); LTE solves the same second-difference fit with soft endpoint rows plus "
              "first-difference rows at both ends (the path graph's end vertices), which is "
              "all that separates it from MTM here.", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots

def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save_fig(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    _pyplot().close(fig)
    write_bytes_atomic(path, buf.getvalue())


def pareto_plot(table, cfg: DilemmaConfig, path: Path) -> None:
    """Median goal error against median shape error; DMP: one point per tau."""
    plt = _pyplot()
    shape = cfg.pareto_metric
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    markers = {"goal": "o", "none": "s"}
    cmap = plt.get_cmap("viridis")
    n_a = max(len(cfg.alpha_s) - 1, 1)
    for sc in cfg.scalings:
        for j, a in enumerate(cfg.alpha_s):
            pts = [e for e in table if e["setting"].method == "dmp"
                   and e["setting"].scaling == sc and e["setting"].alpha_s == a]
            xs = [e["goal_error_median"] for e in pts]
            ys = [e[f"{shape}_median"] for e in pts]
            ax.plot(xs, ys, marker=markers[sc], color=cmap(j / n_a), lw=1,
                    label=f"DMP {sc}, alpha_s={a:g}")
            for e, x, y in zip(pts, xs, ys):
                ax.annotate(f"{e['setting'].tau_factor:g}", (x, y), fontsize=7,
                            textcoords="offset points", xytext=(3, 3))
    for method, mk, col, ms in (("lte", "D", "black", 9), ("mtm", "*", "red", 14)):
        e = next(e for e in table if e["setting"].method == method)
        ax.plot(e["goal_error_median"], e[f"{shape}_median"], mk, color=col, ms=ms,
                ls="none", label=e["label"], zorder=5)
    ax.set_xscale("symlog", linthresh=1e-2)
    ax.set_yscale("log")
    ax.set_xlabel("median goal error (mm; symlog, linear below 0.01)")
    ax.set_ylabel(f"median {shape} on shape-normalized trajectories")
    ax.set_title("Goal error vs shape error (numbers: tau / demo duration)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save_fig(fig, path)


def overlay_plot(cfg: DilemmaConfig, path: Path) -> None:
    """Fig. 4 style: for each overlay shape (columns), demo 0 and its first query, MTM, LTE
    and DMP at every tau (one row per scaling, at the alpha_s closest to 4.605). Each DMP
    path ends in a dot: tau only changes how far along the same path the horizon gets."""
    plt = _pyplot()
    shapes = cfg.overlay_shapes
    alpha = min(cfg.alpha_s, key=lambda a: abs(a - 4.605))
    rows = len(cfg.scalings)
    fig, axes = plt.subplots(rows, len(shapes), figsize=(4.0 * len(shapes), 4.0 * rows),
                             squeeze=False)
    cmap = lambda u: plt.get_cmap("plasma")(0.85 * u)
    n_t = max(len(cfg.tau_factors) - 1, 1)
    for col, shape in enumerate(shapes):
        sq, traj, valid = compute_shape(cfg, shape)
        i = 0
        demo = sq.demos[sq.demo_index[i]]
        for row, scaling in enumerate(cfg.scalings):
            ax = axes[row, col]
            ax.plot(demo[:, 0], demo[:, 1], "o", color="tab:blue", ms=2.5, mfc="none",
                    label="demo")
            for j, c in enumerate(cfg.tau_factors):
                s = Setting("dmp", scaling, c, alpha)
                if not valid[s][i]:
                    continue
                x = traj[s][i]
                ax.plot(x[:, 0], x[:, 1], "-", color=cmap(j / n_t), lw=3.0 - 2.0 * j / n_t,
                        label=f"DMP tau x{c:g}")
                ax.plot(*x[-1], "o", color=cmap(j / n_t), ms=5)
            x = traj[Setting("lte")][i]
            ax.plot(x[:, 0], x[:, 1], "--", color="black", lw=1.0, label="LTE")
            x = traj[Setting("mtm")][i]
            ax.plot(x[:, 0], x[:, 1], "x", color="red", ms=3.5, label="MTM")
            ax.plot(*sq.starts[i], "o", color="black", ms=6, mfc="none")
            ax.plot(*sq.goals[i], "*", color="black", ms=10)
            ax.set_title(f"{shape}: DMP {scaling}, alpha_s={alpha:g}", fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    _save_fig(fig, path)


# --------------------------------------------------------------------------- entry points

def _versions() -> dict:
    import jax
    import similaritymeasures

    return {"python": platform.python_version(), "jax": jax.__version__,
            "numpy": np.__version__, "similaritymeasures": similaritymeasures.__version__,
            "machine": platform.machine(), "cpus": os.cpu_count()}


def run(config_path: str, out_dir: str | None = None, *,
        progress: Callable | None = None) -> Path:
    """Run the dilemma experiment; returns the output folder.

    Args:
        config_path: a YAML file in the format of ``configs/dilemma.yaml``.
        out_dir: output folder; ``None`` uses the config's ``output.dir``.
        progress: optional ``progress(iterable, total=...)`` wrapper (default: a tqdm bar
            on stderr).

    Raises:
        ConfigError: an invalid configuration (file, key path, expectation).
    """
    t0 = time.perf_counter()
    cfg = load_config(config_path)
    out = Path(out_dir if out_dir is not None else cfg.out_dir)
    digest = cfg.digest()
    parts = out / "parts"
    if progress is None:
        from tqdm import tqdm

        progress = lambda it, total: tqdm(it, total=total, desc="dilemma", unit="shape",
                                          file=sys.stderr)
    rows, computed = [], 0
    for shape in progress(cfg.shapes, total=len(cfg.shapes)):
        part = parts / f"{shape}.{digest}.csv"
        if part.is_file():
            rows += _read_csv(part)
            continue
        shape_rows = _shape_rows(cfg, shape)
        write_bytes_atomic(part, _csv_bytes(shape_rows))
        rows += shape_rows
        computed += 1
    t_compute = time.perf_counter() - t0
    write_bytes_atomic(out / "results.csv", _csv_bytes(rows))
    table, n_common, n_total = summarize(rows, cfg)
    pareto_plot(table, cfg, out / "pareto.png")
    if cfg.overlay_shapes:
        overlay_plot(cfg, out / "overlay.png")
    seconds = time.perf_counter() - t0
    write_bytes_atomic(out / "summary.md",
                  summary_markdown(table, n_common, n_total, cfg, seconds,
                                   len(cfg.shapes) - computed).encode())
    info = {"config": dataclasses.asdict(cfg), "hash": digest, "seconds_total": seconds,
            "seconds_shapes": t_compute, "shapes_computed": computed,
            "shapes_resumed": len(cfg.shapes) - computed, "queries": n_total,
            "queries_in_summary": n_common, "versions": _versions()}
    write_bytes_atomic(out / "run.json", (json.dumps(info, indent=2) + "\n").encode())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.dilemma",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--out", default=None, help="output folder (default: output.dir)")
    args = parser.parse_args(argv)
    try:
        out = run(args.config, args.out)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

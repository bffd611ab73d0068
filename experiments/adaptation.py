"""Online adaptation on LASA: obstacles (paper Fig. 6a) and goal perturbations (Fig. 6b).

Two experiments, selected by the config's ``experiment`` key (``configs/fig6a_obstacles.yaml``,
``configs/fig6b_perturbation.yaml``):

- ``obstacles``: for each shape, ``count`` new start/goal pairs around the demo's; each
  reproduction (:func:`mtm_jax.morph_batch`) gets 1-3 circles placed on it (centres near
  samples along the path, clear of the endpoints and of each other), and is adapted with
  ``morph_batch(..., obstacles=...)`` (Algorithms 1 and 2).
- ``perturbation``: the goal moves at the fractions ``at`` of the trajectory (the paper: at
  T/2; several entries compose), each time to a point drawn uniformly within
  ``goal_shift`` of the current goal; :func:`mtm_jax.replan_batch` re-plans and
  :func:`mtm_jax.retime` rescales the time step (Algorithm 4, lines 8-18). The paper's plain
  Algorithm 3 (a new MTM on the remaining demo) is run alongside, to measure the velocity
  and acceleration jumps it makes at the switch.

Outputs (each written atomically): ``results.csv`` (one row per query), ``summary.json``
(status counts, distributions, timings, versions, the parsed configuration), ``fig6a.png`` /
``fig6b.png``. The solved arrays are kept in ``parts/<digest>.npz`` (keyed by a hash of the
configuration), so a rerun with the same configuration reuses them.

Run it with ``mtm adapt CONFIG [--out DIR]`` or ``python -m experiments.adaptation CONFIG``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mtm_jax.atomic import write_bytes_atomic
from mtm_jax.config import ConfigError, Node, load_yaml


# --------------------------------------------------------------------------- configuration

@dataclass(frozen=True)
class AdaptConfig:
    """The parsed configuration (see ``configs/fig6a_obstacles.yaml`` for every key)."""

    file: str
    name: str
    experiment: str  # "obstacles" or "perturbation"
    shapes: tuple[str, ...]
    demo: int
    resample: int
    count: int
    seed: int
    start_offset: float
    goal_offset: float
    # obstacles
    obstacle_count: tuple[int, int] = (1, 3)
    radius: tuple[float, float] = (2.0, 5.0)
    place: tuple[float, float] = (0.2, 0.8)
    offset: float = 0.4
    window: int | None = None
    margin: float = 0.0
    max_iterations: int = 10
    # perturbation
    at: tuple[float, ...] = (0.5,)
    goal_shift: float = 10.0
    # figures and output
    figure_shapes: int = 6
    out_dir: str = "results/adaptation"

    def digest(self) -> str:
        d = asdict(self)
        d.pop("file")
        d.pop("out_dir")
        d.pop("figure_shapes")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _pair(node: Node, kind, lo, hi=None):
    items = node.as_list(min_len=2)
    if len(items) != 2:
        raise node.error("a list [low, high]")
    if kind is int:
        a, b = (n.as_int(min=lo, max=hi) for n in items)
    else:
        a, b = (n.as_float(min=lo, max=hi) for n in items)
    if b < a:
        raise node.error("[low, high] with low <= high")
    return a, b


def load_config(path) -> AdaptConfig:
    """Parse and check an adaptation config; a :class:`ConfigError` names the key."""
    from mtm_jax.data import lasa_shapes

    root = load_yaml(path)
    experiment = root.variant("experiment", {
        "obstacles": ("name", "experiment", "data", "queries", "obstacles", "avoid", "figures",
                      "output"),
        "perturbation": ("name", "experiment", "data", "queries", "perturbation", "figures",
                         "output"),
    })
    name = root.get("name", experiment).as_str()
    data = root.get("data").mapping(("shapes", "demo", "resample"))
    available = lasa_shapes()
    shapes_node = data.get("shapes", "all")
    if shapes_node.value == "all":
        shapes = tuple(available)
    else:
        shapes = []
        for item in shapes_node.as_list(min_len=1):
            s = item.as_str()
            if s not in available:
                raise item.error(f"a LASA shape name; available: {', '.join(available)}")
            if s in shapes:
                raise item.error("each shape once")
            shapes.append(s)
        shapes = tuple(shapes)
    demo = data.get("demo", 0).as_int(min=0, max=6)
    resample = data.get("resample", 200).as_int(min=8)
    q = root.get("queries").mapping(("count", "seed", "start_offset", "goal_offset"),
                                    required=("count",))
    kw = dict(
        file=str(path), name=name, experiment=experiment, shapes=shapes, demo=demo,
        resample=resample, count=q.get("count").as_int(min=1),
        seed=q.get("seed", 0).as_int(min=0),
        start_offset=q.get("start_offset", 5.0).as_float(min=0.0),
        goal_offset=q.get("goal_offset", 3.0).as_float(min=0.0),
    )
    if experiment == "obstacles":
        ob = root.get("obstacles", {}).mapping(("count", "radius", "place", "offset"))
        kw["obstacle_count"] = _pair(ob.get("count", [1, 3]), int, 1, 8)
        kw["radius"] = _pair(ob.get("radius", [2.0, 5.0]), float, 1e-9)
        kw["place"] = _pair(ob.get("place", [0.2, 0.8]), float, 0.0, 1.0)
        kw["offset"] = ob.get("offset", 0.4).as_float(min=0.0, max=0.99)
        av = root.get("avoid", {}).mapping(("window", "margin", "max_iterations"))
        w = av.get("window", None)
        kw["window"] = None if w.is_null() else w.as_int(min=0)
        kw["margin"] = av.get("margin", 0.0).as_float(min=0.0)
        kw["max_iterations"] = av.get("max_iterations", 10).as_int(min=1)
    else:
        pt = root.get("perturbation").mapping(("at", "goal_shift"), required=("at",))
        at_node = pt.get("at")
        at = at_node.as_floats(min=0.0)
        at = at if isinstance(at, tuple) else (at,)
        if any(not 0.0 < a < 1.0 for a in at) or list(at) != sorted(set(at)):
            raise at_node.error("fractions in (0, 1), increasing")
        if int(max(at) * (resample - 1)) > resample - 4:
            raise at_node.error(f"fractions that leave at least 3 samples after the last "
                                f"switch at T = {resample}")
        kw["at"] = tuple(at)
        kw["goal_shift"] = pt.get("goal_shift", 10.0).as_float(min=0.0)
    fig = root.get("figures", {}).mapping(("shapes",))
    kw["figure_shapes"] = fig.get("shapes", 6).as_int(min=0)
    out = root.get("output", {}).mapping(("dir",))
    kw["out_dir"] = out.get("dir", f"results/{name}").as_str()
    return AdaptConfig(**kw)


# --------------------------------------------------------------------------- queries

def lasa_queries(cfg: AdaptConfig, rng: np.random.Generator):
    """``(demos, dts, starts, goals, shape_index)``: ``count`` queries per shape."""
    from mtm_jax.data import load_lasa

    demos, dts = [], []
    for shape in cfg.shapes:
        data = load_lasa(shape, resample=cfg.resample)
        demos.append(data.positions[cfg.demo])
        dts.append(data.times[cfg.demo, 1] - data.times[cfg.demo, 0])
    reps = np.repeat(np.arange(len(cfg.shapes)), cfg.count)
    demos = np.stack(demos)[reps]
    b = len(reps)
    starts = demos[:, 0] + rng.uniform(-cfg.start_offset, cfg.start_offset, (b, 2))
    goals = demos[:, -1] + rng.uniform(-cfg.goal_offset, cfg.goal_offset, (b, 2))
    return demos, np.asarray(dts)[reps], starts, goals, reps


def obstacles_on_path(rng, x, count, radius, place, offset, k_max=None):
    """Circles on the paths ``x`` ``(B, T, 2)``: ``count = (lo, hi)`` per query, radii
    uniform in ``radius``, centred within ``offset * r`` of a sample taken in the
    ``k``-th of ``hi`` equal parts of the ``place`` range of the trajectory.

    A circle that would contain the start or goal (with 0.5 to spare) or overlap an
    earlier one is dropped (radius 0, inert), so a few queries get fewer circles.

    Returns ``(centers (B, K, 2), radii (B, K))`` with ``K = hi``.
    """
    b, t, _ = x.shape
    k = count[1] if k_max is None else k_max
    n = rng.integers(count[0], count[1] + 1, b)
    centers = np.zeros((b, k, 2))
    radii = np.zeros((b, k))
    edges = np.linspace(place[0], place[1], k + 1)
    for j in range(k):
        lo = int(edges[j] * (t - 1))
        idx = rng.integers(lo, max(int(edges[j + 1] * (t - 1)), lo + 1), b)
        r = rng.uniform(radius[0], radius[1], b)
        ang = rng.uniform(0.0, 2.0 * np.pi, b)
        off = offset * r * rng.uniform(0.0, 1.0, b)
        c = x[np.arange(b), idx] + off[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
        keep = j < n
        for end in (x[:, 0], x[:, -1]):
            keep &= np.linalg.norm(end - c, axis=1) > r + 0.5
        for i in range(j):
            keep &= np.linalg.norm(c - centers[:, i], axis=1) > r + radii[:, i]
        centers[:, j] = c
        radii[:, j] = np.where(keep, r, 0.0)
    return centers, radii


# --------------------------------------------------------------------------- experiments

def _obstacles(cfg: AdaptConfig):
    import mtm_jax
    from mtm_jax.avoid import morph_avoiding

    rng = np.random.default_rng(cfg.seed)
    demos, _, starts, goals, reps = lasa_queries(cfg, rng)
    free = mtm_jax.morph_batch(demos, starts, goals)
    x_free = np.asarray(free.x)
    centers, radii = obstacles_on_path(rng, x_free, cfg.obstacle_count, cfg.radius, cfg.place,
                                       cfg.offset)
    t0 = time.perf_counter()
    res = morph_avoiding(demos, starts, goals, obstacles=mtm_jax.Spheres(centers, radii),
                         window=cfg.window, margin=cfg.margin,
                         max_iterations=cfg.max_iterations)
    seconds = time.perf_counter() - t0
    return dict(demos=demos, starts=starts, goals=goals, reps=reps, x_free=x_free,
                cost_free=np.asarray(free.cost), centers=centers, radii=radii, x=res.x,
                cost=res.cost, status=res.status, converged=res.converged.all(axis=1),
                collision_free=res.collision_free, clearance=res.clearance, rounds=res.rounds,
                merges=res.merges, safe_radii=res.safe_radii, seconds=np.array(seconds))


def _jumps(x_new, x_old, ts):
    """Velocity and acceleration jumps ``(B,)`` of ``x_new`` against ``x_old`` at ``ts``."""
    rows = np.arange(len(ts))
    v = lambda a: a[rows, ts + 1] - a[rows, ts]  # noqa: E731
    acc = lambda a: a[rows, ts + 1] - 2 * a[rows, ts] + a[rows, ts - 1]  # noqa: E731
    return (np.linalg.norm(v(x_new) - v(x_old), axis=1),
            np.linalg.norm(acc(x_new) - acc(x_old), axis=1))


def _perturbation(cfg: AdaptConfig):
    import mtm_jax

    rng = np.random.default_rng(cfg.seed)
    demos, dts, starts, goals, reps = lasa_queries(cfg, rng)
    b, t = demos.shape[:2]
    x0 = np.asarray(mtm_jax.morph_batch(demos, starts, goals).x)
    x, plain, dt = x0, x0, dts
    goal = goals
    switches = [max(1, int(a * (t - 1))) for a in cfg.at]
    rows = {"v_jump": [], "a_jump": [], "v_jump_plain": [], "a_jump_plain": [], "ratio": []}
    new_goals = []
    t0 = time.perf_counter()
    for ts in switches:
        goal = goal + rng.uniform(-cfg.goal_shift, cfg.goal_shift, (b, 2))
        new_goals.append(goal)
        x_next = np.asarray(mtm_jax.replan_batch(demos, x, ts, goal).x)
        # The paper's Algorithm 3: a new MTM on d_{ts..T-1}, from x_{ts}, on the plain plan.
        rest = np.asarray(mtm_jax.morph_batch(demos[:, ts:], plain[:, ts], goal).x)
        plain_next = np.concatenate([plain[:, :ts], rest], axis=1)
        tsv = np.full(b, ts)
        for key, val in zip(("v_jump", "a_jump"), _jumps(x_next, x, tsv)):
            rows[key].append(val)
        for key, val in zip(("v_jump_plain", "a_jump_plain"), _jumps(plain_next, plain, tsv)):
            rows[key].append(val)
        timing = mtm_jax.retime(dt, x, x_next, ts)
        rows["ratio"].append(timing.ratio)
        x, plain, dt = x_next, plain_next, timing.dt
    seconds = time.perf_counter() - t0
    out = {k: np.stack(v, axis=1) for k, v in rows.items()}
    return dict(demos=demos, starts=starts, goals=goals, reps=reps, x0=x0, x=x, plain=plain,
                new_goals=np.stack(new_goals, axis=1), switches=np.array(switches),
                dt=dt, cost=np.asarray(mtm_jax.dissimilarity(demos, x)),
                cost_plain=np.asarray(mtm_jax.dissimilarity(demos, plain)),
                seconds=np.array(seconds), **out)


# --------------------------------------------------------------------------- outputs

def _csv_bytes(rows: list[dict]) -> bytes:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue().encode()


def _pct(a) -> dict:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {}
    return {f"p{p}": float(np.percentile(a, p)) for p in (10, 50, 90, 99)} | {
        "max": float(a.max())}


def _obstacle_rows(cfg, r):
    from mtm_jax.avoid import STATUS

    demo_energy = np.sum(np.diff(r["demos"], n=2, axis=1) ** 2, axis=(1, 2))
    rows = []
    for i in range(len(r["reps"])):
        rows.append({
            "shape": cfg.shapes[r["reps"][i]], "demo": cfg.demo, "query": i % cfg.count,
            "obstacles": int((r["radii"][i] > 0).sum()), "status": int(r["status"][i]),
            "reason": STATUS[int(r["status"][i])].split(":")[0],
            "converged": bool(r["converged"][i]), "collision_free": bool(r["collision_free"][i]),
            "clearance": float(r["clearance"][i]), "cost": float(r["cost"][i].sum()),
            "cost_free": float(r["cost_free"][i].sum()),
            "cost_over_demo": float(r["cost"][i].sum() / demo_energy[i]),
            "rounds": int(r["rounds"][i]), "merges": int(r["merges"][i]),
        })
    n = len(rows)
    summary = {
        "queries": n,
        "collision_free": int(r["collision_free"].sum()),
        "status_counts": {STATUS[s].split(":")[0]: int((r["status"] == s).sum())
                          for s in sorted(STATUS)},
        "colliding_marked_converged": int((r["converged"] & ~r["collision_free"]).sum()),
        "cost": _pct(r["cost"].sum(1)),
        "cost_free": _pct(r["cost_free"].sum(1)),
        "cost_over_demo_energy": _pct(r["cost"].sum(1) / demo_energy),
        "rounds": np.bincount(r["rounds"]).tolist(),
        "merges": int((r["merges"] > 0).sum()),
        "solve_seconds": float(r["seconds"]),
    }
    return rows, summary


def _perturbation_rows(cfg, r):
    rows = []
    for i in range(len(r["reps"])):
        row = {"shape": cfg.shapes[r["reps"][i]], "demo": cfg.demo, "query": i % cfg.count}
        for s, ts in enumerate(r["switches"]):
            row |= {f"t_switch_{s}": int(ts), f"v_jump_{s}": float(r["v_jump"][i, s]),
                    f"a_jump_{s}": float(r["a_jump"][i, s]),
                    f"v_jump_plain_{s}": float(r["v_jump_plain"][i, s]),
                    f"a_jump_plain_{s}": float(r["a_jump_plain"][i, s]),
                    f"dt_ratio_{s}": float(r["ratio"][i, s])}
        row |= {"cost": float(r["cost"][i].sum()), "cost_plain": float(r["cost_plain"][i].sum()),
                "goal_error": float(np.abs(r["x"][i, -1] - r["new_goals"][i, -1]).max())}
        rows.append(row)
    summary = {
        "queries": len(rows), "switches": r["switches"].tolist(),
        "velocity_jump": _pct(r["v_jump"]), "acceleration_jump": _pct(r["a_jump"]),
        "velocity_jump_plain_algorithm_3": _pct(r["v_jump_plain"]),
        "acceleration_jump_plain_algorithm_3": _pct(r["a_jump_plain"]),
        "dt_ratio": _pct(r["ratio"]), "cost": _pct(r["cost"].sum(1)),
        "cost_plain_algorithm_3": _pct(r["cost_plain"].sum(1)),
        "max_goal_error": float(max(row["goal_error"] for row in rows)),
        "solve_seconds": float(r["seconds"]),
    }
    return rows, summary


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _panels(n):
    plt = _pyplot()
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return plt, fig, axes.flat


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    write_bytes_atomic(path, buf.getvalue())


def obstacle_figure(cfg, r, path: Path) -> None:
    """Fig. 6a: demo (blue), reproduction without obstacles (green crosses), adapted
    (red circles), obstacles (red) and the safe radius Algorithm 2 used (cyan)."""
    shown = [s for s in range(len(cfg.shapes))][: cfg.figure_shapes]
    plt, fig, axes = _panels(len(shown))
    for ax, s in zip(axes, shown):
        i = int(np.flatnonzero(r["reps"] == s)[0])
        ax.plot(*r["demos"][i].T, color="tab:blue", lw=1.2, label="demo")
        ax.plot(*r["x_free"][i].T, "x", color="tab:green", ms=3, label="without obstacle")
        ax.plot(*r["x"][i].T, "o", mfc="none", color="tab:red", ms=3, label="adapted")
        for c, rad, safe in zip(r["centers"][i], r["radii"][i], r["safe_radii"][i]):
            if rad <= 0:
                continue
            ax.add_patch(plt.Circle(c, rad, color="tab:red", alpha=0.25))
            if np.isfinite(safe) and safe > 0:
                ax.add_patch(plt.Circle(c, safe, fill=False, color="c", lw=1.2))
        status = "collision-free" if r["collision_free"][i] else "NOT collision-free"
        ax.set_title(f"{cfg.shapes[s]}: {status}, {int(r['rounds'][i])} round(s)", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
    handles, labels = next(iter(fig.axes)).get_legend_handles_labels()
    handles.append(plt.Line2D([], [], color="c"))
    labels.append("safe radius (Alg. 2)")
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    _save(fig, path)


def perturbation_figure(cfg, r, path: Path) -> None:
    """Fig. 6b: demo (cyan), the executed part before the first switch (blue), the
    re-planned trajectory (red), the paper's plain Algorithm 3 (grey, dashed), goals."""
    shown = list(range(len(cfg.shapes)))[: cfg.figure_shapes]
    plt, fig, axes = _panels(len(shown))
    ts0 = int(r["switches"][0])
    for ax, s in zip(axes, shown):
        i = int(np.flatnonzero(r["reps"] == s)[0])
        ax.plot(*r["demos"][i].T, "^", color="c", ms=2, label="demo")
        ax.plot(*r["plain"][i, ts0:].T, "--", color="0.5", lw=1, label="plain Alg. 3")
        ax.plot(*r["x"][i, ts0:].T, "v", color="tab:red", ms=2, label="re-planned")
        ax.plot(*r["x0"][i, : ts0 + 1].T, "v", color="tab:blue", ms=2, label="before switch")
        ax.plot(*r["goals"][i], "x", color="k", ms=7, label="old goal")
        for g in r["new_goals"][i]:
            ax.plot(*g, "*", color="tab:red", ms=9)
        ax.set_title(f"{cfg.shapes[s]}: goal moved at t = {', '.join(map(str, r['switches']))}",
                     fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
    handles, labels = next(iter(fig.axes)).get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8)
    _save(fig, path)


def _versions() -> dict:
    import jax

    import mtm_jax

    return {"mtm_jax": mtm_jax.__version__, "jax": jax.__version__, "numpy": np.__version__,
            "python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count()}


def run(config_path: str, out_dir: str | None = None) -> Path:
    """Run one adaptation experiment; returns the output folder.

    Args:
        config_path: a YAML file (``configs/fig6a_obstacles.yaml``,
            ``configs/fig6b_perturbation.yaml``).
        out_dir: overrides the config's ``output.dir``.

    Raises:
        ConfigError: an invalid configuration (names the key).
    """
    cfg = load_config(config_path)
    out = Path(out_dir if out_dir is not None else cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    parts = out / "parts"
    parts.mkdir(exist_ok=True)
    part = parts / f"{cfg.experiment}.{cfg.digest()}.npz"
    n = len(cfg.shapes) * cfg.count
    t0 = time.perf_counter()
    if part.exists():
        with np.load(part) as z:
            r = {k: z[k] for k in z.files}
        print(f"{cfg.name}: reusing {part}", file=sys.stderr)
    else:
        print(f"{cfg.name}: {cfg.experiment}, {n} queries ({len(cfg.shapes)} shapes x "
              f"{cfg.count}) at T = {cfg.resample} ...", file=sys.stderr)
        r = _obstacles(cfg) if cfg.experiment == "obstacles" else _perturbation(cfg)
        buf = io.BytesIO()
        np.savez_compressed(buf, **r)
        write_bytes_atomic(part, buf.getvalue())
    if cfg.experiment == "obstacles":
        rows, summary = _obstacle_rows(cfg, r)
        figure = out / "fig6a.png"
        if cfg.figure_shapes:
            obstacle_figure(cfg, r, figure)
    else:
        rows, summary = _perturbation_rows(cfg, r)
        figure = out / "fig6b.png"
        if cfg.figure_shapes:
            perturbation_figure(cfg, r, figure)
    write_bytes_atomic(out / "results.csv", _csv_bytes(rows))
    summary |= {"name": cfg.name, "experiment": cfg.experiment, "T": cfg.resample,
                "config": {k: v for k, v in asdict(cfg).items()}, "versions": _versions(),
                "wall_seconds": time.perf_counter() - t0,
                "figure": figure.name if cfg.figure_shapes else None}
    write_bytes_atomic(out / "summary.json", json.dumps(summary, indent=2, default=list).encode())
    print(f"{cfg.name}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.adaptation",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--out")
    args = parser.parse_args(argv)
    try:
        print(f"results in {run(args.config, args.out)}")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

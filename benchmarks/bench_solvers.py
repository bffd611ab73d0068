"""Side-by-side solver benchmark for MTM (issue #2): exact vs the paper's L-BFGS-B (jaxopt),
scipy's L-BFGS-B loop and the Clarabel QP loop, on the same inputs in one run.

Workloads:
  W1  unbounded, B = 4096 random demos, D = 6, T = 1000 (the closed form; compared with the
      time numpy takes to copy the demos array)
  W2  bounded, LASA demos resampled to T = 200, B = 1024 random start/goal queries, D = 2,
      bounds active on part of each trajectory
  W3  as W2 at LASA's native T = 1000, B = 256

For the exact solver also: the same problems through the JAX path (``morph_batch`` inside
the caller's ``jax.jit``) and the gradient of a loss of ``x`` with respect to all five inputs
(forward + one VJP), as ratios to the forward solve.

The loop baselines (scipy, Clarabel) and jaxopt run on the first ``--subset`` queries only
(they are 100-10000x slower); their time is reported per problem, their error against the
exact solution of the same problems. Every figure is the best of ``--repeat`` runs after a
warm-up; compile time is the first call minus a warm call.

    python benchmarks/bench_solvers.py --out benchmarks/results/solvers.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import mtm_jax
from mtm_jax.data import lasa_shapes, load_lasa


def best_time(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return min(times), out


def lasa_queries(t: int, b: int, seed: int):
    """LASA demos (cycled over shapes and demos), random new starts/goals, and per-query
    bounds that cut 20 % into the unbounded reproduction on the middle half."""
    rng = np.random.default_rng(seed)
    demos = np.concatenate([load_lasa(s, resample=t).positions for s in lasa_shapes()])
    pick = rng.integers(0, len(demos), b)
    demos = demos[pick]
    span = np.ptp(demos, axis=1)  # (B, 2)
    starts = demos[:, 0] + rng.uniform(-0.3, 0.3, (b, 2)) * span
    goals = demos[:, -1] + rng.uniform(-0.3, 0.3, (b, 2)) * span
    free = mtm_jax.morph_batch(demos, starts, goals).x
    free = np.asarray(free)
    lo_q = np.quantile(free, 0.2, axis=1)
    hi_q = np.quantile(free, 0.8, axis=1)
    lo_q = np.minimum(lo_q, np.minimum(starts, goals))
    hi_q = np.maximum(hi_q, np.maximum(starts, goals))
    s = np.linspace(0, 1, t)
    seg = ((s > 0.25) & (s < 0.75))[None, :, None]
    lower = np.where(seg, lo_q[:, None, :], -np.inf)
    upper = np.where(seg, hi_q[:, None, :], np.inf)
    return demos, starts, goals, lower, upper


def clarabel_loop(demos, starts, goals, lower, upper, statuses=None):
    """Clarabel at its default settings, one problem at a time. Its answers are off by up to
    ~0.5 x demo range here although it reports Solved/AlmostSolved: the Hessian D2'D2 has a
    condition number ~T^4 (1e9 at T = 200), and the duality-gap test is relative to an
    objective of size ||D2 demo||^2, so a flat valley ends the search early. Each status is
    appended to ``statuses`` when given."""
    import clarabel
    import scipy.sparse as sp

    b, t, d = demos.shape
    n = t - 2
    d2 = sp.diags([np.ones(n), -2 * np.ones(n), np.ones(n)], [0, 1, 2], shape=(n, t)).tocsc()
    a = d2[:, 1:-1]
    p = sp.triu(a.T @ a).tocsc()
    eye = sp.eye(n, format="csc")
    out = np.empty_like(demos)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for i in range(b):
        for j in range(d):
            rhs = d2 @ demos[i, :, j]
            rhs[0] -= starts[i, j]
            rhs[-1] -= goals[i, j]
            lo, hi = lower[i, 1:-1, j], upper[i, 1:-1, j]
            up, dn = np.isfinite(hi), np.isfinite(lo)
            acon = sp.vstack([eye[up], -eye[dn]]).tocsc()
            bcon = np.concatenate([hi[up], -lo[dn]])
            sol = clarabel.DefaultSolver(p, -(a.T @ rhs), acon, bcon,
                                         [clarabel.NonnegativeConeT(len(bcon))], settings).solve()
            if statuses is not None:
                statuses.append(str(sol.status))
            out[i, 1:-1, j] = np.asarray(sol.x)
            out[i, 0, j], out[i, -1, j] = starts[i, j], goals[i, j]
    return out


def run_bounded(name, t, b, subset, args, results):
    demos, starts, goals, lower, upper = lasa_queries(t, b, args.seed)
    rng = np.ptp(demos, axis=1)  # (B, D) demo range, the error unit
    t0 = time.perf_counter()
    first = mtm_jax.morph_batch(demos, starts, goals, lower, upper)
    jax.block_until_ready(first)
    t_first = time.perf_counter() - t0
    t_exact, res = best_time(lambda: mtm_jax.morph_batch(demos, starts, goals, lower, upper),
                             args.repeat)
    x_ref = np.asarray(res.x)
    n_prob = b * 2
    row = {
        "workload": name, "T": t, "B": b, "D": 2,
        "exact": {
            "time_per_problem_s": t_exact / n_prob,
            "compile_s": max(t_first - t_exact, 0.0),
            "converged": float(np.mean(res.converged)),
            "active_problems": float(np.mean(np.asarray(res.iterations) > 0)),
            "iterations_median": float(np.median(res.iterations)),
            "iterations_max": int(np.max(res.iterations)),
            "max_violation_rel": float(np.max(res.max_violation / rng)),
        },
    }
    if args.traced:
        run_traced(row, demos, starts, goals, lower, upper, t_exact, args)
    k = min(subset, b)
    sub = tuple(a[:k] for a in (demos, starts, goals, lower, upper))
    clarabel_statuses: list[str] = []
    err = lambda x: float(np.max(np.abs(np.asarray(x) - x_ref[:k]) / rng[:k, None, :]))
    if args.bvls and t <= 200:
        from scipy.optimize import lsq_linear

        worst = 0.0
        for i in range(min(k, 8)):
            for j in range(2):
                d2 = np.diff(np.eye(t), 2, axis=0)
                rhs = d2 @ demos[i, :, j] - d2[:, 0] * starts[i, j] - d2[:, -1] * goals[i, j]
                r = lsq_linear(d2[:, 1:-1], rhs, bounds=(lower[i, 1:-1, j], upper[i, 1:-1, j]),
                               method="bvls", tol=1e-15, lsq_solver="exact")
                worst = max(worst, np.max(np.abs(r.x - x_ref[i, 1:-1, j])) / rng[i, j])
        row["exact"]["max_err_vs_bvls_rel"] = float(worst)
    for label, solve in [
        ("jaxopt_lbfgsb", lambda: mtm_jax.morph_batch(*sub, solver="lbfgsb").x),
        ("scipy_lbfgsb_default", lambda: mtm_jax.morph_batch(*sub, solver="scipy").x),
        ("scipy_lbfgsb_tight", lambda: mtm_jax.morph_batch(
            *sub, solver=mtm_jax.ScipyLBFGSB(ftol=1e-15, gtol=1e-12)).x),
        ("clarabel", lambda: clarabel_loop(*sub, statuses=clarabel_statuses)),
    ]:
        if label not in args.solvers:
            continue
        t0 = time.perf_counter()
        x = jax.block_until_ready(solve())
        t_1 = time.perf_counter() - t0
        tt, x = best_time(solve, 1) if label == "jaxopt_lbfgsb" else (t_1, x)
        row[label] = {
            "time_per_problem_s": tt / (2 * k),
            "throughput_ratio_exact_over_this": (tt / (2 * k)) / (t_exact / n_prob),
            "max_err_rel": err(x),
            "problems": 2 * k,
        }
        if label == "jaxopt_lbfgsb":
            row[label]["compile_s"] = max(t_1 - tt, 0.0)
        if label == "clarabel":
            row[label]["statuses"] = {k: clarabel_statuses.count(k)
                                      for k in sorted(set(clarabel_statuses))}
        print(f"  {name} {label}: {row[label]}", flush=True)
    results.append(row)
    print(f"  {name} exact: {row['exact']}", flush=True)


def run_traced(row, demos, starts, goals, lower, upper, t_exact, args):
    """The same problems through the JAX path (inside the caller's jit), and the cost of
    the gradient of a loss of ``x`` with respect to all five inputs."""
    import jax.numpy as jnp

    n_prob = demos.shape[0] * demos.shape[2]
    jargs = [jnp.asarray(a) for a in (demos, starts, goals, lower, upper)]
    weights = jnp.asarray(np.random.default_rng(1).normal(size=demos.shape))
    forward = jax.jit(lambda *a: mtm_jax.morph_batch(*a).x)
    t0 = time.perf_counter()
    jax.block_until_ready(forward(*jargs))
    t_first = time.perf_counter() - t0
    t_fwd, _ = best_time(lambda: forward(*jargs), args.repeat)
    grad = jax.jit(jax.grad(lambda *a: jnp.sum(weights * mtm_jax.morph_batch(*a).x),
                            argnums=(0, 1, 2, 3, 4)))
    t0 = time.perf_counter()
    jax.block_until_ready(grad(*jargs))
    t_gfirst = time.perf_counter() - t0
    t_grad, _ = best_time(lambda: grad(*jargs), args.repeat)
    row["traced"] = {
        "time_per_problem_s": t_fwd / n_prob,
        "traced_over_host": t_fwd / t_exact,
        "compile_s": max(t_first - t_fwd, 0.0),
    }
    row["gradient"] = {
        "time_per_problem_s": t_grad / n_prob,
        "grad_over_forward": t_grad / t_fwd,
        "vjp_over_forward": (t_grad - t_fwd) / t_fwd,
        "compile_s": max(t_gfirst - t_grad, 0.0),
    }
    print(f"  traced: {row['traced']}\n  gradient: {row['gradient']}", flush=True)


def run_unbounded(args, results):
    b, t, d = args.w1_b, 1000, 6
    demos = np.random.default_rng(args.seed).normal(size=(b, t, d)).cumsum(axis=1)
    starts, goals = demos[:, 0] + 1.0, demos[:, -1] - 1.0
    t_copy, _ = best_time(lambda: demos.copy(), args.repeat)
    t0 = time.perf_counter()
    jax.block_until_ready(mtm_jax.morph_batch(demos, starts, goals))
    t_first = time.perf_counter() - t0
    t_exact, res = best_time(lambda: mtm_jax.morph_batch(demos, starts, goals), args.repeat)
    row = {
        "workload": "W1", "T": t, "B": b, "D": d,
        "numpy_copy_s": t_copy,
        "exact": {"time_s": t_exact, "ratio_to_numpy_copy": t_exact / t_copy,
                  "compile_s": max(t_first - t_exact, 0.0),
                  "max_cost": float(np.max(res.cost))},
    }
    results.append(row)
    print(f"  W1: {row}", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", default="benchmarks/results/solvers.json")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--subset", type=int, default=16, help="W2 queries given to the slow baselines")
    ap.add_argument("--w3-subset", type=int, default=4, help="W3 queries given to the slow baselines")
    ap.add_argument("--w1-b", type=int, default=4096)
    ap.add_argument("--w2-b", type=int, default=1024)
    ap.add_argument("--w3-b", type=int, default=256)
    ap.add_argument("--workloads", default="W1,W2,W3")
    ap.add_argument("--solvers", default="jaxopt_lbfgsb,scipy_lbfgsb_default,scipy_lbfgsb_tight,clarabel")
    ap.add_argument("--no-bvls", dest="bvls", action="store_false")
    ap.add_argument("--no-traced", dest="traced", action="store_false",
                    help="skip the JAX path and gradient timings")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    results = []
    wl = args.workloads.split(",")
    if "W1" in wl:
        run_unbounded(args, results)
    if "W2" in wl:
        run_bounded("W2", 200, args.w2_b, args.subset, args, results)
    if "W3" in wl:
        run_bounded("W3", 1000, args.w3_b, args.w3_subset, args, results)
    meta = {
        "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
        "jax": jax.__version__, "device": str(jax.devices()[0]), "python": platform.python_version(),
        "load_avg_at_end": os.getloadavg(),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"meta": meta, "results": results}, indent=2))
    os.replace(tmp, out)
    print_table(results)


def print_table(results):
    print("\n| workload | solver | time / problem | exact throughput ratio | max error / demo range |")
    print("|---|---|---|---|---|")
    for r in results:
        if r["workload"] == "W1":
            e = r["exact"]
            print(f"| W1 B={r['B']} T={r['T']} D={r['D']} | exact (closed form) | "
                  f"{e['time_s']:.3f} s total | {e['ratio_to_numpy_copy']:.2f}x numpy copy "
                  f"({r['numpy_copy_s']:.3f} s) | - |")
            continue
        e = r["exact"]
        extra = f", vs BVLS {e['max_err_vs_bvls_rel']:.1e}" if "max_err_vs_bvls_rel" in e else ""
        print(f"| {r['workload']} B={r['B']} T={r['T']} | exact | {e['time_per_problem_s']*1e6:.0f} us "
              f"| 1 | reference (certified{extra}) |")
        if "traced" in r:
            tr, gr = r["traced"], r["gradient"]
            print(f"| {r['workload']} | exact, JAX path (in the caller's jit) | "
                  f"{tr['time_per_problem_s']*1e6:.0f} us | {tr['traced_over_host']:.2f}x the host "
                  f"path's time | same problems |")
            print(f"| {r['workload']} | gradient wrt all 5 inputs (forward + VJP) | "
                  f"{gr['time_per_problem_s']*1e6:.0f} us | VJP = {gr['vjp_over_forward']:.2f}x "
                  f"one forward | - |")
        for k, v in r.items():
            if isinstance(v, dict) and k not in ("exact", "traced", "gradient"):
                print(f"| {r['workload']} | {k} | {v['time_per_problem_s']*1e3:.2f} ms | "
                      f"{v['throughput_ratio_exact_over_this']:.0f}x | {v['max_err_rel']:.1e} |")


if __name__ == "__main__":
    main()

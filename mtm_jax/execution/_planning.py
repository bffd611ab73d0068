"""Algorithm 4's planning steps for the executor, on the core and kinematics APIs.

- :func:`plan_batch`: lines 1-6: MTM of every task dimension (Algorithm 1), then obstacle
  avoidance (Algorithm 2) in the obstacle dimensions.
- :func:`replan_batch`: lines 13-15: the continuous Algorithm 3 (:func:`mtm_jax.replan_batch`:
  samples ``0 .. k + 1`` kept, so the plan stays C2 at the switch), then Algorithm 2 on the
  re-planned part with the kept samples pinned.
- :func:`joints`: lines 7 and 16: IK along the plan, seeded with the given joints so the arm
  stays on its solution branch.

Each takes many executions at once (one morph, one IK call for all of them).
- :func:`paper_ratio`, :func:`smooth_ratio`: lines 11 and 17-18.

Task space is :func:`kinematics.poses_to_task`'s: position (m) and rotation vector (rad)
relative to the demo's mean orientation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

import mtm_jax


class Replanned(NamedTuple):
    """A plan ``x`` ``(T, 6)`` and, if obstacles were avoided, whether it is collision-free
    and the avoidance's verdict in words (empty when no obstacle was involved)."""

    x: np.ndarray
    collision_free: bool
    note: str


def _avoid(x: np.ndarray, demo: np.ndarray, spheres, dims, lower=None, upper=None) -> Replanned:
    d = list(dims)
    res = mtm_jax.avoid(x[None][..., d], demo[None][..., d], spheres,
                        None if lower is None else lower[None][..., d],
                        None if upper is None else upper[None][..., d])
    out = x.copy()
    out[:, d] = np.asarray(res.x)[0]
    ok = bool(np.asarray(res.converged)[0])
    note = "" if ok else f"avoidance: {mtm_jax.Status(int(np.asarray(res.status)[0])).message}"
    return Replanned(out, ok, note)


def plan_batch(demos: np.ndarray, starts: np.ndarray, goals: np.ndarray, spheres: list,
               dims) -> list[Replanned]:
    """Algorithm 4 lines 1-6 for ``B`` queries: ``demos`` ``(B, T, 6)``, ``starts``/``goals``
    ``(B, 6)``, ``spheres``: ``B`` entries (:class:`mtm_jax.Spheres` or None). One morph for
    all; the avoidance per query that has obstacles."""
    x = np.asarray(mtm_jax.morph_batch(demos, starts, goals).x, dtype=np.float64)
    return [Replanned(x[i], True, "") if sp is None else _avoid(x[i], demos[i], sp, dims)
            for i, sp in enumerate(spheres)]


def replan_batch(demos: np.ndarray, plans: np.ndarray, ks: np.ndarray, goals: np.ndarray,
                 spheres: list, dims) -> list[Replanned]:
    """Algorithm 4 lines 13-15 for ``R`` executions: re-plan ``plans`` ``(R, T, 6)`` from the
    samples ``ks`` ``(R,)`` to ``goals`` ``(R, 6)`` (one continuous re-plan for all), then
    avoid ``spheres[r]`` (None: no obstacle) with the kept samples pinned."""
    res = mtm_jax.replan_batch(demos, plans, np.asarray(ks, dtype=np.int64), goals)
    new = np.asarray(res.x, dtype=np.float64)
    t = plans.shape[1]
    out = []
    for r, sp in enumerate(spheres):
        if sp is None:
            out.append(Replanned(new[r], True, ""))
            continue
        kept = np.arange(t)[:, None] <= ks[r] + 1
        out.append(_avoid(new[r], demos[r], sp, dims, np.where(kept, new[r], -np.inf),
                          np.where(kept, new[r], np.inf)))
    return out


def joints(robot, poses: list, q0: np.ndarray | None, mask: str, ik_options: dict,
           length: int, seed: int = 0):
    """IK along each of the ``R`` pose sequences ``poses[r]`` ``(n_r, 4, 4)`` (``n_r <=
    length``), in one call.

    Each sequence is padded with copies of its last pose to ``length``, so every call reuses
    one compiled program; the padding is dropped from the result.

    Args:
        q0: ``(R, J)`` the joints each starts from (the arm's current joints), or None: the
            seedless branch search of :meth:`kinematics.Robot.ik_trajectory`, with the same
            ``seed`` for every sequence (each gets what it gets alone).

    Returns:
        ``R`` tuples ``(q (n_r, J), success (n_r,))``.
    """
    targets = np.stack([np.concatenate([p, np.repeat(p[-1:], length - len(p), axis=0)])
                        for p in poses])
    seeds = None if q0 is not None else np.full(len(poses), seed)
    res = robot.ik_trajectory(targets, q0=q0, mask=mask,
                              **({} if seeds is None else {"seed": seeds}), **ik_options)
    q, ok = np.asarray(res.q), np.asarray(res.success, dtype=bool)
    return [(q[r, :len(p)], ok[r, :len(p)]) for r, p in enumerate(poses)]


def paper_ratio(dt: float, before: np.ndarray, after: np.ndarray, k: int) -> tuple[float, str]:
    """Lines 11, 17-18: ``dist_new / dist_old`` of the joint samples (``mtm_jax.retime``).

    Returns ``(ratio, note)``; where the paper's ratio is undefined (the old remainder's
    chord ``max_j |E_k - E_T|`` is zero but the new one's is not) the ratio is 1 and the note
    says so. Any other error of ``retime`` propagates.
    """
    dist_old = np.max(np.abs(before[k] - before[-1]))
    dist_new = np.max(np.abs(after[k] - after[-1]))
    if dist_old == 0 and dist_new > 0:
        return 1.0, (f"paper ratio undefined (dist_old = 0 at sample {k}, dist_new = "
                     f"{dist_new:.6g} rad); time step kept")
    out = mtm_jax.retime(dt, before[None], after[None], np.int64(k))
    return float(np.asarray(out.ratio)[0]), ""


def smooth_ratio(before: np.ndarray, after: np.ndarray, k: int) -> float:
    """The ``"smooth"`` mode's ratio: remaining joint path lengths, new over old.

    Lines 11 and 17 compare chords (``max_j |E_k - E_T|``); a pattern-preserving remainder
    is much longer than its chord and its length hardly changes when only the goal moves, so
    the chord ratio can rush the rest (0.19, a 5x speed-up, for a 3.6 cm goal move on the
    Katana S). Here ``dist = max_j sum_{t >= k} |E_{t+1} - E_t|`` (same max over joints,
    path length instead of chord), defined whenever the old remainder moves at all.
    """
    old = np.max(np.sum(np.abs(np.diff(before[k:], axis=0)), axis=0))
    new = np.max(np.sum(np.abs(np.diff(after[k:], axis=0)), axis=0))
    return float(new / old) if old > 0 else 1.0

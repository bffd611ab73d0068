"""Choosing the solution branch of a whole trajectory when no start configuration is given.

An arm has several joint configurations for one pose (a 6-joint arm up to 8 "branches":
shoulder left/right, elbow up/down, wrist flipped or not), and a revolute joint whose range
spans more than one turn has copies ``q_j +- 2 pi`` of each. Which one sample 0 takes decides the
whole joint path of :meth:`kinematics.Robot.ik_trajectory`: continuation stays on its branch,
and a branch that meets a joint limit half-way fails for the rest of the trajectory.

The search (host side, numpy), given the first-sample solutions from many random starts:

1. :func:`distinct_solutions` keeps up to ``count`` distinct ones per trajectory, counting
   configurations that differ by whole turns of a multi-turn joint as one.
2. The caller rolls every one out over the whole trajectory in one batched call, with the
   multi-turn joints unbounded (pose and continuation are the same for ``q_j`` and
   ``q_j + 2 pi``, so one rollout serves every copy).
3. :func:`turns_into_limits` picks, per rollout and multi-turn joint, the whole number of turns
   that puts most of the rolled-out path within the joint's limits, and :func:`best_branch`
   keeps the rollout with the most solved samples within the limits (ties: the most room to
   the limits along the path).

The caller then runs the ordinary (limited) rollout from the chosen, shifted start.
"""

from __future__ import annotations

import numpy as np

from ._chain import Chain

TURN = 2 * np.pi


def multi_turn_joints(chain: Chain) -> np.ndarray:
    """``(n,)`` bool: revolute joints with finite limits more than one turn (2 pi) apart, so
    that a configuration may have a copy one turn away within the limits."""
    span = chain.upper - chain.lower
    return chain.revolute & np.isfinite(span) & (span > TURN)


def distinct_solutions(q: np.ndarray, ok: np.ndarray, multi_turn: np.ndarray, count: int,
                       tol: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``count`` distinct successful solutions per trajectory.

    Args:
        q: ``(B, S, n)`` first-sample solutions from S starts each.
        ok: ``(B, S)`` which of them succeeded.
        multi_turn: ``(n,)`` from :func:`multi_turn_joints`: these joints are compared modulo
            one turn.
        count: the most to keep per trajectory.
        tol: rad or m: solutions closer than this in every joint are the same.
    Returns:
        ``(candidates (B, count, n), found (B,))``: the first ``found[b]`` rows of trajectory b
        are distinct solutions in the order of the starts; the remaining rows repeat row 0
        (or, where none succeeded, hold ``q[b, 0]``).
    """
    B, S, n = q.shape
    cand = np.repeat(q[:, :1], count, axis=1)
    found = np.zeros(B, dtype=np.int64)
    rows = np.arange(B)
    for s in range(S):
        d = q[:, s][:, None, :] - cand
        d = np.where(multi_turn, (d + np.pi) % TURN - np.pi, d)
        seen = np.abs(d).max(axis=2) <= tol  # (B, count)
        seen &= np.arange(count)[None, :] < found[:, None]
        new = ok[:, s] & ~seen.any(axis=1) & (found < count)
        cand[rows[new], found[new]] = q[new, s]
        found += new
    first = cand[:, :1].copy()
    cand = np.where(np.arange(count)[None, :, None] < np.maximum(found, 1)[:, None, None], cand,
                    first)
    return cand, found


def turns_into_limits(paths: np.ndarray, ok: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      multi_turn: np.ndarray) -> np.ndarray:
    """Whole turns per joint that bring rolled-out joint paths within the limits.

    Args:
        paths: ``(..., T, n)`` joint paths rolled out with the multi-turn joints unbounded.
        ok: ``(..., T)`` which samples were solved (only they are counted).
        lower, upper: ``(n,)`` joint limits.
        multi_turn: ``(n,)`` joints that may be shifted.
    Returns:
        ``(..., n)`` int: per joint the number of turns ``k`` (0 for the other joints) such that
        sample 0 shifted by ``2 pi k`` is within the limits and, among those, the most solved
        samples are (ties: the path centred best in the range).
    """
    v0 = paths[..., 0, :]
    k_lo = np.ceil((lower - v0) / TURN)
    k_hi = np.floor((upper - v0) / TURN)
    width = int(np.max(np.where(multi_turn, k_hi - k_lo, 0), initial=0))
    best_k = np.zeros(v0.shape)
    best_count = np.full(v0.shape, -1)
    best_offset = np.full(v0.shape, np.inf)
    centre = (lower + upper) / 2
    mid = (paths.max(axis=-2) + paths.min(axis=-2)) / 2
    for m in range(width + 1):
        k = k_lo + m
        shifted = paths + TURN * k[..., None, :]
        count = ((shifted >= lower) & (shifted <= upper) & ok[..., None]).sum(axis=-2)
        offset = np.abs(mid + TURN * k - centre)
        take = (k <= k_hi) & ((count > best_count)
                              | ((count == best_count) & (offset < best_offset)))
        best_k = np.where(take, k, best_k)
        best_count = np.where(take, count, best_count)
        best_offset = np.where(take, offset, best_offset)
    return np.where(multi_turn, best_k, 0).astype(np.int64)


def best_branch(paths: np.ndarray, ok: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                exact: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The rollout to keep per trajectory.

    Args:
        paths: ``(B, K, T, n)`` shifted joint paths (see :func:`turns_into_limits`).
        ok: ``(B, K, T)`` solved samples.
        lower, upper: ``(n,)`` joint limits.
        exact: ``(B, K, T)`` or None: of the solved samples, those that met every tolerance
            (position first: the orientation too); counted after ``ok``, before the room.
    Returns:
        ``(index (B,), solved (B,))``: the rollout with the most samples solved within the
        limits (ties: the most ``exact`` ones, then the largest smallest distance to a limit
        along the path, relative to each joint's range), and that number of samples.
    """
    inside = np.all((paths >= lower) & (paths <= upper), axis=-1) & ok
    solved = inside.sum(axis=-1)  # (B, K)
    met = (inside & exact).sum(axis=-1) if exact is not None else np.zeros_like(solved)
    span = upper - lower
    finite = np.isfinite(span)
    room = np.minimum(paths - lower, upper - paths) / np.where(finite, span, 1.0)
    room = np.where(finite, room, 0.5).min(axis=-1)  # unbounded joints: never binding
    room = np.where(inside, room, np.inf).min(axis=-1)
    room = np.where(np.isfinite(room), room, -1.0)
    order = np.lexsort((room, met, solved), axis=-1)  # last key first: solved, met, room
    index = order[:, -1]
    return index, solved[np.arange(len(index)), index]

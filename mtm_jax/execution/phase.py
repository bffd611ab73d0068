"""The phase ``s(t)`` that drives the joint reference, and its map to the plan's samples.

The reference is ``S(sigma(s(t)))``: ``S`` the spline through the plan's joint samples
(:mod:`~mtm_jax.execution.reference`, ``sigma = k`` at sample ``k``), ``sigma`` the
*rest-to-rest warp* (:func:`warp`) and ``s`` the phase. The warp eases in over the first
``delta`` samples and out over the last ``delta``: ``sigma(s) = s - delta`` in between, and on
``[0, 2 delta]`` a quartic with ``sigma = sigma' = sigma'' = 0`` at 0 that joins the line with
``sigma' = 1``, ``sigma'' = 0`` (mirrored at the end). So the arm starts and stops at rest with
continuous acceleration whatever the plan's first and last velocities (a demo that does not end
at rest, like LASA's, is brought to rest over ``2 delta`` phase units instead of within one
sample), and the phase runs over ``[0, L]``, ``L = T - 1 + 2 delta``.

Nominally ``ds/dt = v = L / duration``, so the motion takes ``duration`` (Algorithm 4 line 8,
``dt = t_desired / (T - 1)`` per interval, is the case ``delta = 0``; the paper prints ``/ T``
for T samples, which have T - 1 intervals). The rate follows a target ``r`` through a
critically damped second-order filter,

    s''' = w^2 (r - s') - 2 w s'',      w = 1 / time_constant,

so ``s``, ``s'`` and ``s''`` are continuous whatever ``r`` does; with the C2 spline and warp,
``q_ref(t)`` is then C2. Between two supervisor ticks ``r`` is constant and the filter has the
closed form used by :func:`advance` (no per-step Python). Two things set ``r``:

- re-timing after a re-plan (Algorithm 4 lines 17-18): ``v <- v / ratio``. In ``"smooth"``
  mode the filter blends the rate (C2); in ``"paper"`` mode the rate jumps at once, as the
  paper's ``dt <- dt * ratio`` does (a velocity step of the reference).
- phase stopping (an extension beyond the paper, after Ijspeert, Nakanishi, Hoffmann, Pastor
  and Schaal, "Dynamical movement primitives", Neural Computation 25, 2013, section 3.3, where
  the phase rate is divided by ``1 + alpha |y_actual - y_desired|^2`` and coupling terms pull
  the desired state toward the actual one): ``r = v g(e) + (1 - g(e)) (s_arm - s) / t_r``
  with ``e`` the TCP tracking error, ``g(e) = 1 / (1 + (max(e - e_free, 0) / e_scale)^2)``
  and ``s_arm`` the phase of the plan's point nearest the TCP. A held or pushed arm falls
  behind, the reference stops and comes back to where the arm is (instead of running away,
  which would make the arm jump after it when released), and catches up smoothly once the arm
  follows again. ``e_free`` keeps nominal tracking (well below it) at full speed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class PhaseState(NamedTuple):
    """Phase, rate and its derivative, each ``(B,)`` (phase units, per s, per s^2)."""

    s: np.ndarray
    rate: np.ndarray
    accel: np.ndarray


def advance(state: PhaseState, target, omega: float, tau) -> tuple[np.ndarray, ...]:
    """The phase at times ``tau`` after ``state`` under a constant rate target.

    Args:
        state: at ``tau = 0``.
        target: ``(B,)`` rate target ``r``.
        omega: ``1 / time_constant`` of the filter (1/s).
        tau: ``(n,)`` times >= 0 (s).

    Returns:
        ``s, rate, accel``, each ``(B, n)``.
    """
    tau = np.asarray(tau, dtype=np.float64)[None, :]
    r = np.asarray(target, dtype=np.float64)[:, None]
    a = state.rate[:, None] - r  # u = rate - r obeys u'' + 2 w u' + w^2 u = 0
    b = state.accel[:, None] + omega * a  # u(t) = (a + b t) exp(-w t)
    decay = np.exp(-omega * tau)
    rate = r + (a + b * tau) * decay
    accel = (b - omega * (a + b * tau)) * decay
    s = (state.s[:, None] + r * tau + a * (1.0 - decay) / omega
         + b * (1.0 - (1.0 + omega * tau) * decay) / omega ** 2)
    return s, rate, accel


def warp(s, last: float, delta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sigma(s)``, ``dsigma/ds``, ``d2sigma/ds2`` of the rest-to-rest warp (module docstring).

    Args:
        s: phases, any shape (clamped to ``[0, last + 2 delta]``).
        last: ``T - 1``.
        delta: ``> 0``, scalar or broadcastable to ``s`` (samples eased at each end).
    """
    s = np.asarray(s, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    w = 2.0 * delta
    end = last + w
    s = np.clip(s, 0.0, end)
    head = s < w
    tail = s > end - w
    u = np.where(head, s / w, np.where(tail, (end - s) / w, 0.0))
    f = u ** 3 - 0.5 * u ** 4  # f(0) = f'(0) = f''(0) = 0, f(1) = 1/2, f'(1) = 1, f''(1) = 0
    df = 3.0 * u ** 2 - 2.0 * u ** 3
    ddf = (6.0 * u - 6.0 * u ** 2) / w
    sig = np.where(head, w * f, np.where(tail, last - w * f, s - delta))
    dsig = np.where(head | tail, df, 1.0)
    ddsig = np.where(head, ddf, np.where(tail, -ddf, 0.0))
    return sig, dsig, ddsig


def unwarp(sigma, last: float, delta):
    """The phases ``s`` with ``warp(s) = sigma`` (bisection in the eased ends).

    Args:
        sigma: sample coordinates, any shape (clamped to ``[0, last]``).
        last: ``T - 1``.
        delta: ``> 0``, scalar or broadcastable to ``sigma``.
    """
    sigma = np.clip(np.asarray(sigma, dtype=np.float64), 0.0, last)
    delta = np.asarray(delta, dtype=np.float64)
    w = 2.0 * delta
    head = sigma < delta
    target = np.where(head, sigma, last - sigma) / w  # f(u) = target, f increasing
    lo, hi = np.zeros(np.broadcast(sigma, delta).shape), np.ones(np.broadcast(sigma, delta).shape)
    for _ in range(50):  # f(u) = u^3 - u^4 / 2
        mid = 0.5 * (lo + hi)
        below = mid ** 3 - 0.5 * mid ** 4 < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    u = 0.5 * (lo + hi)
    eased = np.where(head, w * u, last + w - w * u)
    return np.where((delta <= sigma) & (sigma <= last - delta), sigma + delta, eased)


def nearest_samples(paths: np.ndarray, points: np.ndarray, sigma: np.ndarray,
                    window: int, ahead: int = 0) -> np.ndarray:
    """Per row, the sample coordinate of the point of the polyline ``paths[r]`` ``(T, 3)``
    nearest ``points[r]`` ``(3,)``, searched on the segments from ``floor(sigma[r]) - window``
    to ``floor(sigma[r]) + ahead`` (the arm is mostly behind its reference; ``ahead`` lets a
    reference that retreated past the arm find it again); at most ``sigma[r] + ahead``.
    ``paths`` ``(R, T, 3)``, ``points`` ``(R, 3)``, ``sigma`` ``(R,)``."""
    t = paths.shape[1]
    base = np.floor(sigma).astype(np.int64)
    hi = np.minimum(base + ahead, t - 2)
    lo = np.maximum(np.minimum(base, t - 2) - window, 0)
    seg = lo[:, None] + np.arange(window + ahead + 1)[None, :]
    valid = seg <= hi[:, None]  # segments lo .. hi
    seg = np.minimum(seg, t - 2)
    r = np.arange(paths.shape[0])
    a, b = paths[r[:, None], seg], paths[r[:, None], seg + 1]
    ab = b - a
    u = np.clip(np.sum((points[:, None] - a) * ab, axis=-1)
                / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    d = np.linalg.norm(points[:, None] - (a + u[..., None] * ab), axis=-1)
    k = np.argmin(np.where(valid, d, np.inf), axis=1)
    return np.minimum(lo + k + u[r, k], sigma + ahead)


def stop_factor(error, free: float, scale: float) -> np.ndarray:
    """``g(e) = 1 / (1 + (max(e - free, 0) / scale)^2)`` (module docstring), ``e`` in m."""
    excess = np.maximum(np.asarray(error, dtype=np.float64) - free, 0.0) / scale
    return 1.0 / (1.0 + excess * excess)

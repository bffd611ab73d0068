"""Templates learned by gradient descent through ``morph_batch``: the computation.

The paper imitates a single demonstration. With seven demonstrations of a motion (one LASA
shape), which template should be morphed to a new start and goal? This experiment fits one
template to the other demonstrations by gradient descent *through the morph*: the template
``tau`` minimises the mean squared distance between ``morph(tau, start_i, goal_i)`` and each
training demo ``i`` (all ``D`` dimensions, under the workspace bounds the demonstrations
cover), with the exact implicit derivatives of :func:`mtm_jax.morph_batch`. It is scored
leave-one-out: the template fitted on six demos is morphed to the held-out demo's start and
goal and compared with that demo. Baselines on the same folds:

- ``single`` — the paper's choice, one demonstration as the template (every one of the six
  in turn: the expected error of an arbitrary pick);
- ``best single`` — the training demo that reproduces the other five best (a choice a user
  could make from the training data alone);
- ``mean`` — the sample-wise mean of the six demos (the fit's starting point).

Everything is one jitted JAX computation: each Adam step is one ``morph_batch`` of all
``shapes x 7 folds x 6`` training queries and its ``jax.grad``.

A fact that frames the result: without active bounds the morph is ``template + ramp``, and
adding a straight line to the template does not change any morph (the ramp absorbs it), so
the least-squares optimum is the mean demo up to such a line. The fit can only move away
from the mean where the workspace bounds are active.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import mtm_jax
from mtm_jax import _boundary as v
from mtm_jax.data import lasa_shapes, load_lasa


class Folds(NamedTuple):
    """Leave-one-out folds of several shapes, ``F = shapes x 7``.

    Attributes:
        train: ``(F, 6, T, D)`` the training demos of each fold.
        held_out: ``(F, T, D)`` the demo each fold leaves out.
        lower, upper: ``(F, T, D)`` the workspace bounds: the box the shape's seven demos
            cover (mm), the same at every sample.
        scale: ``(F,)`` the shape's range (mm), the unit of the errors.
        shape: ``(F,)`` the shape names.
    """

    train: np.ndarray
    held_out: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray
    shape: np.ndarray


def lasa_folds(shapes=None, samples: int = 200) -> Folds:
    """The leave-one-out folds of LASA shapes (all 30 by default), resampled to ``samples``."""
    shapes = lasa_shapes() if shapes is None else list(shapes)
    train, held, lo, hi, scale, names = [], [], [], [], [], []
    for name in shapes:
        demos = load_lasa(name, resample=samples).positions  # (7, T, 2)
        box_lo, box_hi = demos.min(axis=(0, 1)), demos.max(axis=(0, 1))
        for k in range(len(demos)):
            train.append(np.delete(demos, k, axis=0))
            held.append(demos[k])
            lo.append(np.broadcast_to(box_lo, demos.shape[1:]))
            hi.append(np.broadcast_to(box_hi, demos.shape[1:]))
            scale.append(float(np.max(box_hi - box_lo)))
            names.append(name)
    return Folds(np.stack(train), np.stack(held), np.stack(lo), np.stack(hi),
                 np.asarray(scale), np.asarray(names))


def _training_loss(templates, train, lower, upper, scale):
    """Mean squared distance (units of each fold's ``scale``) of each fold's template morphed
    to its training demos' starts and goals from those demos: ``(F,)``. One ``morph_batch``
    of all ``F x M`` queries (each fold's template repeated for its ``M`` queries)."""
    f, m, t, d = train.shape
    demos = jnp.repeat(templates, m, axis=0)
    targets = train.reshape(f * m, t, d)
    lo, hi = jnp.repeat(lower, m, axis=0), jnp.repeat(upper, m, axis=0)
    res = mtm_jax.morph_batch(demos, targets[:, 0], targets[:, -1], lo, hi)
    err = ((res.x - targets) / jnp.repeat(scale, m)[:, None, None]) ** 2
    return jnp.mean(err.reshape(f, m * t * d), axis=1)


@partial(jax.jit, static_argnames=("steps",))
def _adam(train, lower, upper, scale, steps, learning_rate):
    """Adam (Kingma & Ba 2015) from the mean demo, keeping each fold's best iterate."""
    grad = jax.grad(lambda tau: jnp.sum(_training_loss(tau, train, lower, upper, scale)))

    def step(carry, _):
        tau, mom1, mom2, k, best, best_loss = carry
        g = grad(tau) * scale[:, None, None]
        mom1 = 0.9 * mom1 + 0.1 * g
        mom2 = 0.999 * mom2 + 0.001 * g * g
        k = k + 1
        move = (mom1 / (1 - 0.9 ** k)) / (jnp.sqrt(mom2 / (1 - 0.999 ** k)) + 1e-12)
        tau = tau - learning_rate * scale[:, None, None] * move
        loss = _training_loss(tau, train, lower, upper, scale)
        best = jnp.where((loss < best_loss)[:, None, None], tau, best)
        best_loss = jnp.minimum(loss, best_loss)
        return (tau, mom1, mom2, k, best, best_loss), best_loss

    start = jnp.mean(train, axis=1)
    zeros = jnp.zeros_like(start)
    first = _training_loss(start, train, lower, upper, scale)
    carry = (start, zeros, zeros, 0.0, start, first)
    (*_, best, _), history = jax.lax.scan(step, carry, None, length=steps)
    return best, jnp.concatenate([first[None], history])


@v.numpy_boundary
def fit_templates(folds: Folds, steps: int = 300, learning_rate: float = 1e-3):
    """Fit one template per fold by Adam through the morph (float64, one jitted scan).

    The templates start from the mean of each fold's demos. The folds are independent, so
    the gradient of the summed loss is every fold's own gradient.

    Args:
        folds: :class:`Folds`.
        steps: Adam steps.
        learning_rate: Adam's step in units of the shape's range.

    Returns:
        ``(templates (F, T, D), loss (steps + 1, F))``: per fold the template of the lowest
        training loss met (mean squared error / range^2), and that lowest loss before every
        step and after the last (Adam's steps are of a fixed size and can overshoot).
    """
    return _adam(jnp.asarray(folds.train), jnp.asarray(folds.lower), jnp.asarray(folds.upper),
                 jnp.asarray(folds.scale), steps, learning_rate)


def _errors(templates, targets, lower, upper, scale):
    """RMS distance (units of ``scale``) of each template morphed to its target's endpoints,
    and whether every morph was certified. ``templates``, ``targets`` ``(F, T, D)``."""
    res = mtm_jax.morph_batch(templates, targets[:, 0], targets[:, -1], lower, upper)
    rms = np.sqrt(np.mean(((res.x - targets) / scale[:, None, None]) ** 2, axis=(1, 2)))
    return rms, np.asarray(res.success).all(axis=1)


def leave_one_out(folds: Folds, templates: np.ndarray) -> dict[str, np.ndarray]:
    """Held-out errors ``(F,)`` (RMS, units of the shape's range) of every method.

    Returns:
        ``{"fitted", "mean", "single", "best single": (F,) errors, "certified": (F,) bool}``
        (``single`` averaged over the six possible picks).
    """
    f, m = folds.train.shape[:2]
    held, lo, hi, sc = folds.held_out, folds.lower, folds.upper, folds.scale
    fitted, ok_fit = _errors(templates, held, lo, hi, sc)
    mean, ok_mean = _errors(folds.train.mean(axis=1), held, lo, hi, sc)
    singles = np.empty((f, m))
    train_score = np.empty((f, m))
    ok = ok_fit & ok_mean
    for i in range(m):
        singles[:, i], ok_i = _errors(folds.train[:, i], held, lo, hi, sc)
        ok &= ok_i
        # How well demo i reproduces the other five training demos (training data only).
        others = [j for j in range(m) if j != i]
        scores = []
        for j in others:
            e, ok_j = _errors(folds.train[:, i], folds.train[:, j], lo, hi, sc)
            scores.append(e)
            ok &= ok_j
        train_score[:, i] = np.mean(scores, axis=0)
    best = singles[np.arange(f), np.argmin(train_score, axis=1)]
    return {"fitted": fitted, "mean": mean, "single": singles.mean(axis=1),
            "best single": best, "certified": ok}


__all__ = ["Folds", "fit_templates", "lasa_folds", "leave_one_out"]

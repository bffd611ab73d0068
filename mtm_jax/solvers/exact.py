"""The exact MTM solver: an active-set pass from the closed form, a banded primal-dual
interior point where that pass does not certify the optimum, and an exact face solve.

Why this method (measurements in issue #2): the box QP's Hessian ``D2^T D2`` is
pentadiagonal with condition number ~T^4 (1e11 at T = 1000), which stalls first-order and
quasi-Newton methods (the paper's L-BFGS-B) and generic QP solvers.

- Every answer is the exact minimizer on a face (the pinned samples at their bounds),
  computed by Givens QR of ``D2`` itself (error ~T^2 times the rounding unit, not the T^4
  of the normal equations), and certified by the KKT conditions: free samples inside their
  bounds, multipliers of pinned samples of the right sign.
- Most MTM problems touch their bounds at a few places, so starting from the closed form
  and pinning the local peaks of the violation reaches the optimal face in a few QR solves
  (``method="active_set"``).
- Otherwise a Mehrotra predictor-corrector interior point, whose iteration count does not
  grow with T and whose Newton systems ``(D2^T D2 + Sigma) dx = r`` are one O(T) banded
  Cholesky each, identifies the face; the same face solve and a primal-dual active-set
  repair finish it (``method="interior_point"``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array, lax

from mtm_jax._banded import (
    masked_second_difference_lstsq,
    penta_back_solve,
    penta_cholesky,
    penta_solve,
)
from mtm_jax.solvers.base import BoxQP, SolveOutput, normal_product

_EPS = float(jnp.finfo(jnp.float64).eps)


class _IPMState(NamedTuple):
    delta: Array  # (T, N)
    zl: Array  # (T, N) multipliers of delta >= lower
    zu: Array  # (T, N) multipliers of delta <= upper
    mu0: Array  # (N,)
    iterations: Array  # (N,) int32
    done: Array  # (N,) bool


class _FaceState(NamedTuple):
    delta: Array
    at_lower: Array  # (T, N) bool
    at_upper: Array
    steps: Array  # (N,) int32
    done: Array  # (N,) bool


def _penta_bands(fixed: Array, dtype) -> tuple[Array, Array, Array]:
    """Bands of ``D2^T D2`` with identity rows/columns at fixed samples (loop invariant:
    the Newton matrix of each iteration only adds the barrier diagonal to ``m0``)."""
    t = fixed.shape[0]
    idx = jnp.arange(t)[:, None]
    row = ((idx >= 1) & (idx <= t - 2)).astype(dtype)  # a second difference centred at t
    prev = jnp.concatenate([jnp.zeros_like(row[:1]), row[:-1]])
    nxt = jnp.concatenate([row[1:], jnp.zeros_like(row[:1])])
    free = (~fixed).astype(dtype)
    free1 = jnp.concatenate([free[1:], jnp.zeros_like(free[:1])])
    free2 = jnp.concatenate([free[2:], jnp.zeros_like(free[:2])])
    m0 = jnp.where(fixed, 1.0, prev + 4.0 * row + nxt)
    m1 = (-2.0 * row - 2.0 * nxt) * free * free1
    m2 = nxt * free * free2
    return m0, m1, m2


def _max_step(x: Array, dx: Array, mask: Array) -> Array:
    """Largest ``a <= 1`` with ``x + a dx >= 0`` where ``mask``, per column."""
    ratio = jnp.where(mask & (dx < 0), -x / jnp.where(dx < 0, dx, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio, axis=0))


def _violation_peaks(candidate: Array, violation: Array) -> Array:
    """Candidates with ``violation >= 0`` that are local maxima of the violation in time."""
    v = jnp.where(candidate & (violation >= 0.0), violation, -jnp.inf)
    ninf = jnp.full_like(v[:1], -jnp.inf)
    prev = jnp.concatenate([ninf, v[:-1]])
    nxt = jnp.concatenate([v[1:], ninf])
    return (v >= 0.0) & (v >= prev) & (v >= nxt)


@dataclass(frozen=True)
class Exact:
    """Exact solver for the MTM box QP (the default, ``solver="exact"``).

    Attributes:
        max_ipm_iterations: interior-point iteration limit (14-25 are typical, at any T).
        ipm_tol: the interior point stops when the mean complementarity has dropped by
            this factor from its start.
        max_face_steps: limit of the primal-dual active-set finish (1-3 are typical).
        multiplier_tol: a pinned sample is released only when its multiplier is below
            ``-multiplier_tol * scale`` (rounding level, relative to the problem scale).
        block_size: columns solved at once (see :meth:`solve`).
        method: ``"interior_point"`` (interior point, then the exact finish),
            ``"active_set"`` (the exact finish started from the closed form, at most
            ``cold_steps`` solves: fast, certifies most problems, may end unconverged), or
            ``"auto"`` (the active-set pass, then the interior point where it did not
            certify the optimum).
        cold_steps: limit of the active-set pass's search (normal-equation face solves).
        certify_steps: limit of its exact (QR) face solves that follow the search; 1 when
            the search found the optimal face.
    """

    max_ipm_iterations: int = 60
    ipm_tol: float = 1e-16
    max_face_steps: int = 20
    multiplier_tol: float = 1e-12
    block_size: int | None = None
    method: str = "auto"
    cold_steps: int = 16
    certify_steps: int = 3

    name = "exact"
    jittable = True

    def solve(self, problem: BoxQP) -> SolveOutput:
        """Solve every column of ``problem``; on a CPU in blocks of ``block_size`` columns.

        Blocks run one after another (``lax.map``) so that a block's ``(T, block)`` arrays
        stay in cache: measured 1.4x the throughput of one wide batch at T = 1000 on a
        2-core CPU. ``block_size=None`` picks 256 on a CPU and no blocking elsewhere (a GPU
        wants the whole batch at once); 0 disables blocking.
        """
        n = problem.scale.shape[0]
        block = self.block_size
        if block is None:
            block = 256 if jax.default_backend() == "cpu" else 0
        if not block or n <= block:
            return self._solve_block(problem)
        k = -(-n // block)
        pad = k * block - n

        def to_blocks(a):
            if pad:
                a = jnp.concatenate([a, jnp.repeat(a[..., -1:], pad, axis=-1)], axis=-1)
            return jnp.moveaxis(a.reshape(a.shape[:-1] + (k, block)), -2, 0)

        out = lax.map(self._solve_block, BoxQP(*(to_blocks(a) for a in problem)))
        unblock = lambda a: jnp.moveaxis(a, 0, -2).reshape(a.shape[1:-1] + (k * block,))[..., :n]
        return SolveOutput(*(unblock(a) for a in out))

    def passes(self) -> tuple["Exact", ...]:
        """The solvers :func:`mtm_jax.morph_batch` applies in turn, each to the problems the
        previous one did not certify: for ``method="auto"`` the cheap active-set pass first,
        then the interior point for the rest (so that most problems never pay for it)."""
        if self.method != "auto":
            return (self,)
        return (replace(self, method="active_set"), replace(self, method="interior_point"))

    def _solve_block(self, problem: BoxQP) -> SolveOutput:
        if self.method not in ("auto", "active_set", "interior_point"):
            raise ValueError(
                f"Exact.method: expected 'auto', 'active_set' or 'interior_point', "
                f"got {self.method!r}"
            )
        lo, hi = problem.lower, problem.upper
        fixed = lo == hi
        has_lo = jnp.isfinite(lo) & ~fixed
        has_hi = jnp.isfinite(hi) & ~fixed
        # The closed form (delta = 0) is optimal wherever it is feasible: J = 0.
        trivial = jnp.all((lo <= 0.0) & (hi >= 0.0), axis=0)
        none = jnp.zeros_like(fixed)

        def interior_point() -> SolveOutput:
            ipm = self._interior_point(problem, fixed, has_lo, has_hi, trivial)
            at_lower = has_lo & (ipm.zl > ipm.delta - lo)
            at_upper = has_hi & (ipm.zu > hi - ipm.delta)
            face = self._active_set_finish(problem, fixed, has_lo, has_hi, at_lower,
                                           at_upper, trivial, self.max_face_steps)
            return SolveOutput(face.delta, face.done, ipm.iterations + face.steps)

        if self.method == "interior_point":
            out = interior_point()
        else:
            # From the closed form, pin the violation peaks until the face is optimal: a few
            # QR solves where the bounds touch the trajectory at a few places (most
            # problems); the interior point is the fallback for the rest.
            # The search runs on the normal equations (a third of the cost of a QR face
            # solve); its last face is then solved exactly and certified.
            search = self._active_set_finish(problem, fixed, has_lo, has_hi, none, none,
                                             trivial, self.cold_steps, exact=False)
            face = self._active_set_finish(problem, fixed, has_lo, has_hi, search.at_lower,
                                           search.at_upper, trivial, self.certify_steps)
            out = SolveOutput(face.delta, face.done, search.steps + face.steps)
            if self.method == "auto":
                def fallback(cold: SolveOutput) -> SolveOutput:
                    warm = interior_point()
                    keep = cold.converged
                    return SolveOutput(
                        jnp.where(keep[None, :], cold.delta, warm.delta),
                        keep | warm.converged,
                        cold.iterations + jnp.where(keep, 0, warm.iterations),
                    )

                out = lax.cond(jnp.all(out.converged), lambda c: c, fallback, out)
        delta = jnp.where(trivial[None, :], 0.0, out.delta)
        iterations = jnp.where(trivial, 0, out.iterations).astype(jnp.int32)
        return SolveOutput(delta, out.converged | trivial, iterations)

    def _interior_point(self, problem, fixed, has_lo, has_hi, trivial) -> _IPMState:
        lo, hi, scale = problem.lower, problem.upper, problem.scale
        n_bounds = jnp.maximum(jnp.sum(has_lo, axis=0) + jnp.sum(has_hi, axis=0), 1)
        # A strictly interior start near the closed form.
        gap = jnp.minimum(0.1 * scale[None, :], 0.25 * (hi - lo))
        delta = jnp.where(fixed, lo, jnp.clip(0.0, lo + gap, hi - gap))
        sl = jnp.where(has_lo, delta - lo, 1.0)
        su = jnp.where(has_hi, hi - delta, 1.0)
        g = normal_product(delta)
        z_init = jnp.maximum(jnp.max(jnp.abs(g), axis=0), 1e-3 * scale)[None, :]
        zl = jnp.where(has_lo, z_init, 0.0)
        zu = jnp.where(has_hi, z_init, 0.0)
        mu0 = (jnp.sum(zl * sl, axis=0) + jnp.sum(zu * su, axis=0)) / n_bounds
        no_bounds = ~jnp.any(has_lo | has_hi, axis=0)
        state = _IPMState(delta, zl, zu, mu0, jnp.zeros_like(mu0, jnp.int32),
                          trivial | no_bounds)

        m0, m1, m2 = _penta_bands(fixed, lo.dtype)

        def cond(s: _IPMState):
            return jnp.any(~s.done) & (jnp.max(s.iterations) < self.max_ipm_iterations)

        def body(s: _IPMState):
            sl = jnp.where(has_lo, s.delta - lo, 1.0)
            su = jnp.where(has_hi, hi - s.delta, 1.0)
            zl, zu = s.zl, s.zu
            mu = (jnp.sum(zl * sl, axis=0) + jnp.sum(zu * su, axis=0)) / n_bounds
            sigma_bar = jnp.where(has_lo, zl / sl, 0.0) + jnp.where(has_hi, zu / su, 0.0)
            g = normal_product(s.delta)

            def newton_rhs(rl, ru):
                rhs = -g + jnp.where(has_lo, rl / sl, 0.0) - jnp.where(has_hi, ru / su, 0.0)
                return jnp.where(fixed, 0.0, rhs)

            def duals(dx, rl, ru):
                dzl = jnp.where(has_lo, (rl - zl * sl - zl * dx) / sl, 0.0)
                dzu = jnp.where(has_hi, (ru - zu * su + zu * dx) / su, 0.0)
                return dx, dzl, dzu

            def step_length(dx, dzl, dzu):
                a_p = jnp.minimum(_max_step(sl, dx, has_lo), _max_step(su, -dx, has_hi))
                a_d = jnp.minimum(_max_step(zl, dzl, has_lo), _max_step(zu, dzu, has_hi))
                return a_p, a_d

            zero = jnp.zeros_like(sl)
            factor, z_a = penta_cholesky(jnp.where(fixed, 1.0, m0 + sigma_bar), m1, m2,
                                         newton_rhs(zero, zero))
            dx_a = penta_back_solve(factor, z_a)
            dx_a, dzl_a, dzu_a = duals(dx_a, zero, zero)
            a_p, a_d = step_length(dx_a, dzl_a, dzu_a)
            mu_aff = (
                jnp.sum(jnp.where(has_lo, (sl + a_p * dx_a) * (zl + a_d * dzl_a), 0.0), axis=0)
                + jnp.sum(jnp.where(has_hi, (su - a_p * dx_a) * (zu + a_d * dzu_a), 0.0),
                          axis=0)
            ) / n_bounds
            sig = jnp.clip(mu_aff / mu, 0.0, 1.0) ** 3
            target = (sig * mu)[None, :]
            rl, ru = target - dx_a * dzl_a, target + dx_a * dzu_a
            dx, dzl, dzu = duals(penta_solve(factor, newton_rhs(rl, ru)), rl, ru)
            a_p, a_d = step_length(dx, dzl, dzu)
            a = 0.99 * jnp.minimum(a_p, a_d)
            live = ~s.done
            upd = lambda x, dx_: jnp.where(live[None, :], x + a[None, :] * dx_, x)
            delta = upd(s.delta, dx)
            zl_new, zu_new = upd(zl, dzl), upd(zu, dzu)
            sl_n = jnp.where(has_lo, delta - lo, 0.0)
            su_n = jnp.where(has_hi, hi - delta, 0.0)
            mu_new = (jnp.sum(zl_new * sl_n, axis=0) + jnp.sum(zu_new * su_n, axis=0)) / n_bounds
            done = s.done | (mu_new <= self.ipm_tol * s.mu0)
            return _IPMState(delta, zl_new, zu_new, s.mu0,
                             s.iterations + live.astype(jnp.int32), done)

        return lax.while_loop(cond, body, state)

    def _active_set_finish(self, problem, fixed, has_lo, has_hi, at_lower, at_upper,
                           trivial, max_steps, exact=True) -> _FaceState:
        """Primal-dual active set from the given pins. ``exact=False`` solves each face by
        the (cheaper, less accurate) normal equations: only for a search whose final face
        is then solved and certified with ``exact=True``."""
        lo, hi, scale = problem.lower, problem.upper, problem.scale
        gtol = self.multiplier_tol * scale[None, :]

        def face_solve(at_lower, at_upper):
            pinned = fixed | at_lower | at_upper
            value = jnp.where(at_upper, hi, jnp.where(pinned, lo, 0.0))
            if exact:
                rhs = -(value[:-2] - 2.0 * value[1:-1] + value[2:])
                y = masked_second_difference_lstsq(~pinned, rhs)
            else:
                factor, z = penta_cholesky(*_penta_bands(pinned, lo.dtype),
                                           jnp.where(pinned, 0.0, -normal_product(value)))
                y = penta_back_solve(factor, z)
            return jnp.where(pinned, value, y)

        def update(delta, at_lower, at_upper):
            g = normal_product(delta)
            free = ~(fixed | at_lower | at_upper)
            # Keep pinned samples whose multiplier has the right sign; of the free samples
            # that violate a bound, pin the local peaks of the violation only. Pinning every
            # violator would over-shoot a missed contact point and then release one sample
            # per step from each side (the ~T/6 iterations of plain primal-dual active set).
            new_lower = (at_lower & (g >= -gtol)) | _violation_peaks(free & has_lo, lo - delta)
            new_upper = (at_upper & (g <= gtol)) | _violation_peaks(free & has_hi, delta - hi)
            return new_lower, new_upper

        delta = face_solve(at_lower, at_upper)
        new_lower, new_upper = update(delta, at_lower, at_upper)
        same = jnp.all((new_lower == at_lower) & (new_upper == at_upper), axis=0)
        state = _FaceState(delta, new_lower, new_upper, jnp.ones_like(scale, jnp.int32),
                           same | trivial)

        def cond(s: _FaceState):
            return jnp.any(~s.done) & (jnp.max(s.steps) < max_steps)

        def body(s: _FaceState):
            delta = face_solve(s.at_lower, s.at_upper)
            live = ~s.done
            delta = jnp.where(live[None, :], delta, s.delta)
            nl, nu = update(delta, s.at_lower, s.at_upper)
            same = jnp.all((nl == s.at_lower) & (nu == s.at_upper), axis=0)
            keep = lambda new, old: jnp.where(live[None, :], new, old)
            return _FaceState(delta, keep(nl, s.at_lower), keep(nu, s.at_upper),
                              s.steps + live.astype(jnp.int32), s.done | same)

        return lax.while_loop(cond, body, state)

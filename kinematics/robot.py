"""Robot models: ``load_robot`` and the numpy-in / numpy-out :class:`Robot`.

Arrays in and out are numpy float64; the work is done by jitted JAX functions (x64 is turned on
for each call). Joint positions are in rad (revolute) or m (prismatic), poses are ``(4, 4)``
homogeneous transforms of the end link in the base frame, lengths in m.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._chain import Chain, parse_urdf
from ._checks import check_poses
from ._fk import fk as _fk_single
from ._ik import (_LAMBDA_WARM, MASKS, IKConfig, IKResult, batch_solver, params_of, solve_single,
                  trajectory_solver)

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"

_CHUNK = 256  # targets per compiled IK call: one compiled program serves every batch size
_FIRST_STARTS = 16  # random starts for the first sample of a trajectory without q0
_POLISH = 10  # the last run for targets that still fail gets this many times max_iterations


def available_robots() -> tuple[str, ...]:
    """Names of the robot models shipped in ``kinematics/robots/`` (e.g. ``"katana"``)."""
    return tuple(sorted(p.stem for p in ROBOTS_DIR.glob("*.urdf")))


def load_robot(name_or_urdf_path: str | Path, end_link: str | None = None) -> "Robot":
    """Load a shipped robot by name (see :func:`available_robots`) or any serial URDF by path.

    Args:
        name_or_urdf_path: ``"katana"``, ``"ur5e"``, or a path to a ``.urdf`` file.
        end_link: the end-effector link; ``None`` takes the URDF's only leaf link.
    Raises:
        ValueError: the name is neither a shipped robot nor an existing file, or the URDF does
            not describe a supported serial chain.
    """
    arg = str(name_or_urdf_path)
    path = ROBOTS_DIR / f"{arg}.urdf"
    if not path.is_file():
        path = Path(arg).expanduser()
        if not path.is_file():
            raise ValueError(f"name_or_urdf_path={arg!r}: neither a shipped robot "
                             f"{available_robots()} nor an existing URDF file")
    path = path.resolve()
    chain = parse_urdf(path.read_text(), end_link=end_link, source=str(path))
    return Robot(chain, path)


class Robot:
    """A serial robot arm read from a URDF.

    Attributes:
        name: the URDF's robot name.
        urdf_path: absolute path of the URDF file.
        joint_names: the ``n`` movable joints from base to tip.
        lower, upper: ``(n,)`` joint limits (rad or m; +-inf for continuous joints).
        base_link, end_link: the chain's first and last link.
    """

    def __init__(self, chain: Chain, urdf_path: Path):
        self.chain = chain
        self.urdf_path = Path(urdf_path)
        self.name = self.urdf_path.stem
        self.joint_names = chain.joint_names
        self.lower = chain.lower.copy()
        self.upper = chain.upper.copy()
        self.lower.setflags(write=False)
        self.upper.setflags(write=False)
        self.base_link = chain.base_link
        self.end_link = chain.end_link
        self._fk = jax.jit(jnp.vectorize(lambda q: _fk_single(chain, q), signature="(n)->(4,4)"))
        self._solvers: dict = {}

    @property
    def dof(self) -> int:
        """Number of movable joints ``n``."""
        return len(self.joint_names)

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, {self.dof} joints {list(self.joint_names)}, "
                f"{self.base_link!r} -> {self.end_link!r})")

    # ------------------------------------------------------------------ forward kinematics
    def fk(self, q) -> np.ndarray:
        """Forward kinematics ``(..., n) -> (..., 4, 4)``: pose of the end link in the base frame.

        ``q`` is not required to be within the limits (FK is defined everywhere).
        """
        q = self._check_q(q, "q", within_limits=False)
        with jax.enable_x64(True):
            return np.array(self._fk(jnp.asarray(q)))

    # ------------------------------------------------------------------ inverse kinematics
    def ik(self, targets, q_init=None, mask: str = "pose", *, restarts: int = 32, seed: int = 0,
           **options) -> IKResult:
        """Inverse kinematics for a batch of independent target poses.

        Each target is solved from ``q_init`` (or from a random joint vector within the limits);
        targets that fail get up to ``restarts`` more random starts (in rounds; when few fail,
        each gets several starts in one round), and those still failing a last run of
        10 x ``max_iterations`` from their best start.

        Args:
            targets: ``(..., 4, 4)`` target poses of the end link in the base frame.
            q_init: ``None`` (random within the limits), ``(n,)`` or ``(..., n)``; within limits.
            mask: ``"pose"`` (6-D), ``"position+axis"`` (position and tool axis; roll free) or
                ``"position"``.
            restarts: random restarts allowed per failing target (0 = none).
            seed: seed of the random starts (results are deterministic for a given seed).
            **options: fields of :class:`~kinematics.IKConfig`: ``tool_axis``,
                ``position_tolerance`` (m, default 1e-4), ``rotation_tolerance`` (rad, default
                1e-3), ``max_iterations`` (per start, default 20), ``rotation_weight`` (m/rad,
                default 0.3).
        Returns:
            :class:`~kinematics.IKResult` of numpy arrays with leading shape ``targets.shape[:-2]``.
            ``success`` is False where no start reached the tolerances; ``q`` is then the best
            start's result (still within the limits).
        """
        targets = check_poses(targets, "targets")
        if not (isinstance(restarts, (int, np.integer)) and restarts >= 0):
            raise ValueError(f"restarts must be an integer >= 0, got {restarts!r}")
        cfg = self._config(mask, options)
        batch = targets.shape[:-2]
        flat = targets.reshape(-1, 4, 4)
        N = flat.shape[0]
        rng = np.random.default_rng(seed)
        if q_init is None:
            q0 = self.random_configurations(N, rng)
        else:
            q0 = self._check_q(q_init, "q_init", within_limits=True)
            q0 = np.broadcast_to(q0, batch + (self.dof,)).reshape(N, self.dof) if q0.ndim > 1 \
                else np.broadcast_to(q0, (N, self.dof))
        solve = self._solver(cfg)
        res = self._run(solve, flat, q0)
        used = np.zeros(N, dtype=np.int64)  # restarts spent per target
        while not res.success.all():
            idx = np.flatnonzero(~res.success & (used < restarts))
            if idx.size == 0:
                break
            # Fill a compiled chunk: few failures get several random starts at once.
            k = np.minimum(max(1, _CHUNK // idx.size), restarts - used[idx])
            owner = np.repeat(idx, k)
            out = self._run(solve, flat[owner], self.random_configurations(owner.size, rng))
            used[idx] += k
            # Per target, the best new start: a success if any, else the smallest error.
            score = np.where(out.success, -np.inf, _badness(out, cfg))
            order = np.lexsort((score, owner))
            first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
            better = out.success[first] | (
                _badness(out, cfg)[first] < _badness(res, cfg)[owner[first]])
            take = first[better]
            res = IKResult(*(_scatter(f, owner[take], g[take]) for f, g in zip(res, out)))
        left = np.flatnonzero(~res.success)
        if left.size:
            # Near singularities and bounds convergence is slow, not absent: give the best
            # start of each remaining target a longer run.
            long_solve = self._solver(cfg._replace(max_iterations=_POLISH * cfg.max_iterations))
            out = self._run(long_solve, flat[left], res.q[left])
            better = out.success | (_badness(out, cfg) < _badness(res, cfg)[left])
            res = IKResult(*(_scatter(f, left[better], g[better]) for f, g in zip(res, out)))
        return IKResult(*(f.reshape(batch + f.shape[1:]) for f in res))

    def ik_trajectory(self, targets, q0=None, mask: str = "pose", *, restarts: int = 32,
                      seed: int = 0, **options) -> IKResult:
        """Inverse kinematics along whole trajectories, continuous in time.

        Sample t of each trajectory starts from the solution at sample t - 1, so the joint
        path stays on one solution branch and moves no more than the task-space step needs.

        Args:
            targets: ``(B, T, 4, 4)`` (or one trajectory ``(T, 4, 4)``) target poses.
            q0: ``(n,)`` / ``(B, n)`` start configurations within limits, e.g. the robot's
                current joints (sample 0 is solved from ``q0``); or ``None``: the first sample
                is solved from 16 random starts and the solution farthest from the joint limits
                is kept (random restarts if none succeeds). Which solution branch a
                trajectory follows is decided here: pass ``q0`` to choose it.
            mask, restarts, seed, **options: as in :meth:`ik` (``restarts``/``seed`` only matter
                for the first sample when ``q0`` is None).
        Returns:
            :class:`~kinematics.IKResult` with fields of shape ``(B, T, ...)`` (``(T, ...)`` for
            one trajectory). A failed sample has ``success`` False; the next one still starts
            from its (best-effort, within-limits) ``q``.
        """
        targets = check_poses(targets, "targets")
        single = targets.ndim == 3
        if single:
            targets = targets[None]
        if targets.ndim != 4:
            raise ValueError(f"targets must have shape (B, T, 4, 4) or (T, 4, 4), got "
                             f"{targets.shape}")
        B = targets.shape[0]
        cfg = self._config(mask, options)
        if q0 is None:
            q0 = self._first_configurations(targets[:, 0], cfg, restarts, seed)
        else:
            q0 = self._check_q(q0, "q0", within_limits=True)
            if q0.shape not in ((self.dof,), (B, self.dof)):
                raise ValueError(f"q0 must have shape ({self.dof},) or ({B}, {self.dof}), got "
                                 f"{q0.shape}")
            q0 = np.broadcast_to(q0, (B, self.dof))
        key = ("trajectory", cfg.mask)
        if key not in self._solvers:
            self._solvers[key] = trajectory_solver(self.chain, cfg.mask)
        with jax.enable_x64(True):
            res = self._solvers[key](jnp.asarray(targets), jnp.asarray(q0),
                                     params_of(cfg, min_iterations=1,
                                               initial_damping=_LAMBDA_WARM))
            res = IKResult(*(np.array(f) for f in res))
        if single:
            res = IKResult(*(f[0] for f in res))
        return res

    def _first_configurations(self, targets: np.ndarray, cfg: IKConfig, restarts: int,
                              seed: int) -> np.ndarray:
        """Start configurations ``(B, n)`` for trajectories whose first targets are ``targets``:
        of ``_FIRST_STARTS`` random starts each, the solution farthest from the joint limits
        (relative to each range), so the joint path has room to follow the task; targets that
        none of them solves go through :meth:`ik` with its restarts."""
        B = targets.shape[0]
        rng = np.random.default_rng(seed)
        owner = np.repeat(np.arange(B), _FIRST_STARTS)
        out = self._run(self._solver(cfg), targets[owner],
                        self.random_configurations(owner.size, rng))
        span = self.upper - self.lower
        finite = np.isfinite(span)
        room = np.minimum(out.q - self.lower, self.upper - out.q) / np.where(finite, span, 1.0)
        margin = np.min(np.where(finite, room, 0.5), axis=1)  # unbounded joints: never binding
        margin = np.where(out.success, margin, -np.inf).reshape(B, _FIRST_STARTS)
        best = np.argmax(margin, axis=1)
        q0 = out.q.reshape(B, _FIRST_STARTS, -1)[np.arange(B), best]
        unsolved = np.flatnonzero(np.isneginf(margin[np.arange(B), best]))
        if unsolved.size:
            fallback = self.ik(targets[unsolved], mask=cfg.mask, restarts=restarts,
                               seed=seed, **{k: v for k, v in cfg._asdict().items()
                                             if k != "mask"})
            q0[unsolved] = fallback.q
        return q0

    def ik_function(self, mask: str = "pose", **options) -> Callable:
        """A pure JAX IK function for differentiating through IK.

        Returns ``solve(targets (..., 4, 4), q_init (..., n)) -> IKResult`` of JAX arrays: one
        Levenberg-Marquardt solve per target from ``q_init`` (no restarts), jit-able, vmap-able,
        and ``q`` is differentiable with respect to ``targets`` by the implicit function theorem
        (see ``kinematics._ik._implicit_q``). Call it with x64 enabled for float64 accuracy.
        """
        cfg = self._config(mask, options)
        one = solve_single(self.chain, cfg.mask)

        def solve(targets, q_init):
            prm = params_of(cfg)
            out = jnp.vectorize(lambda t, q: tuple(one(t, q, prm)),
                                signature="(4,4),(n)->(n),(),(),(),()")(targets, q_init)
            return IKResult(*out)

        return solve

    def random_configurations(self, count: int, rng: np.random.Generator | int | None = None
                              ) -> np.ndarray:
        """``(count, n)`` joint vectors uniform within the limits (within +-pi rad or +-1 m
        for unbounded joints)."""
        rng = np.random.default_rng(rng)
        span = np.where(self.chain.revolute, np.pi, 1.0)
        lo = np.where(np.isfinite(self.lower), self.lower, -span)
        hi = np.where(np.isfinite(self.upper), self.upper, span)
        return lo + (hi - lo) * rng.random((count, self.dof))

    # ------------------------------------------------------------------ helpers
    def _config(self, mask: str, options: dict) -> IKConfig:
        if mask not in MASKS:
            raise ValueError(f"mask must be one of {MASKS}, got {mask!r}")
        unknown = set(options) - set(IKConfig._fields)
        if unknown:
            raise ValueError(f"unknown IK options {sorted(unknown)}; allowed: "
                             f"{[f for f in IKConfig._fields if f != 'mask']}")
        cfg = IKConfig(mask=mask, **options)
        axis = np.asarray(cfg.tool_axis, dtype=np.float64)
        if axis.shape != (3,) or not abs(np.linalg.norm(axis) - 1.0) < 1e-9:
            raise ValueError(f"tool_axis must be a unit 3-vector, got {cfg.tool_axis!r}")
        for field in ("position_tolerance", "rotation_tolerance", "rotation_weight"):
            value = getattr(cfg, field)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{field} must be a positive number, got {value!r}")
        if not (isinstance(cfg.max_iterations, (int, np.integer)) and cfg.max_iterations >= 1):
            raise ValueError(f"max_iterations must be an integer >= 1, got "
                             f"{cfg.max_iterations!r}")
        return cfg._replace(tool_axis=tuple(float(a) for a in axis),
                            position_tolerance=float(cfg.position_tolerance),
                            rotation_tolerance=float(cfg.rotation_tolerance),
                            rotation_weight=float(cfg.rotation_weight),
                            max_iterations=int(cfg.max_iterations))

    def _solver(self, cfg: IKConfig):
        """``(targets (N, 4, 4), q0 (N, n)) -> IKResult`` for ``cfg`` (one compiled program per
        mask; run it through :meth:`_run`, which keeps the batch size fixed)."""
        if cfg.mask not in self._solvers:
            self._solvers[cfg.mask] = batch_solver(self.chain, cfg.mask)
        jitted = self._solvers[cfg.mask]
        return lambda targets, q0: jitted(targets, q0, params_of(cfg))

    @staticmethod
    def _run(solve, targets: np.ndarray, q0: np.ndarray) -> IKResult:
        """Solve ``(N, 4, 4)`` from ``(N, n)`` in chunks of a fixed size (the last chunk padded),
        so that calls of any size reuse one compiled program."""
        N = targets.shape[0]
        size = _CHUNK
        parts = []
        with jax.enable_x64(True):
            for start in range(0, N, size):
                t, q = targets[start:start + size], q0[start:start + size]
                m = t.shape[0]
                if m < size:
                    t = np.concatenate([t, np.repeat(t[:1], size - m, axis=0)])
                    q = np.concatenate([q, np.repeat(q[:1], size - m, axis=0)])
                out = solve(jnp.asarray(t), jnp.asarray(q))
                parts.append([np.asarray(f)[:m] for f in out])
        return IKResult(*(np.concatenate(fs) for fs in zip(*parts)))

    def _check_q(self, q, name: str, within_limits: bool) -> np.ndarray:
        arr = np.asarray(q, dtype=np.float64)
        if arr.ndim < 1 or arr.shape[-1] != self.dof:
            raise ValueError(f"{name} must have shape (..., {self.dof}) for the joints "
                             f"{list(self.joint_names)}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has non-finite entries at "
                             f"{np.argwhere(~np.isfinite(arr))[0].tolist()}")
        if within_limits:
            bad = (arr < self.lower) | (arr > self.upper)
            if bad.any():
                i = tuple(np.argwhere(bad)[0])
                j = i[-1]
                raise ValueError(f"{name}{list(i)} = {arr[i]:.6g} is outside the limits "
                                 f"[{self.lower[j]:.6g}, {self.upper[j]:.6g}] of joint "
                                 f"{self.joint_names[j]!r}")
        return arr


def _badness(res: IKResult, cfg: IKConfig) -> np.ndarray:
    rot = np.nan_to_num(np.asarray(res.rotation_error), nan=0.0)
    return np.asarray(res.position_error) + cfg.rotation_weight * rot


def _scatter(field: np.ndarray, idx: np.ndarray, values: np.ndarray) -> np.ndarray:
    out = np.array(field, copy=True)
    out[idx] = values
    return out

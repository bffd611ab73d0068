"""What can happen while the arm moves: the events of an execution, and how each was applied.

Times are seconds from the start of the motion and must lie in ``[0, duration]``.

- :class:`GoalMove` (the paper's spatial/temporal perturbation, Algorithm 4 lines 10-18): the
  goal pose changes; the rest of the task-space plan is re-planned from the current state
  (Algorithm 3, continuous in position, velocity and acceleration), the IK restarts from the
  current joints, and the time step is re-scaled.
- :class:`ObstacleAppears`: spheres appear; the rest of the plan is re-planned around them
  (Algorithm 2 on the remainder, the executed part pinned) and re-timed the same way.
- :class:`Hold`: from ``t0`` to ``t1`` the TCP is held where it was at ``t0`` by a stiff
  spring-damper (a hand, or an obstacle the arm ran into). Not part of the paper.
- :class:`Push`: from ``t0`` to ``t1`` a constant external force (N, world frame) acts on the
  TCP. Not part of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


@dataclass(frozen=True, eq=False)
class GoalMove:
    """At time ``t`` (s) the goal becomes ``goal`` (a ``(4, 4)`` pose in the base frame)."""

    t: float
    goal: np.ndarray


@dataclass(frozen=True, eq=False)
class ObstacleAppears:
    """At time ``t`` (s) the obstacles ``spheres`` (:class:`mtm_jax.Spheres`, centres in m in
    the task dimensions ``obstacle_dims`` of the execution, radii in m) become known."""

    t: float
    spheres: object


@dataclass(frozen=True, eq=False)
class Hold:
    """The TCP is held in place from ``t0`` to ``t1`` (s)."""

    t0: float
    t1: float


@dataclass(frozen=True, eq=False)
class Push:
    """A force ``force`` ``(3,)`` (N, world frame) acts on the TCP from ``t0`` to ``t1`` (s)."""

    t0: float
    t1: float
    force: np.ndarray


EVENT_TYPES = (GoalMove, ObstacleAppears, Hold, Push)


class AppliedEvent(NamedTuple):
    """How one event was applied (one entry per start and per end of a hold or push).

    Attributes:
        kind: ``"goal_move"``, ``"obstacle"``, ``"hold_start"``, ``"hold_end"``,
            ``"push_start"``, ``"push_end"``.
        t: s, the simulation time at which it was applied (the event's time rounded to the
            nearest step).
        step: the simulation step.
        phase: ``sigma`` at that time (samples of the plan, as the log's ``phase``: the
            phase ``s`` through the rest-to-rest warp); for an event after the end, at the
            end.
        sample: the switch sample ``k = floor(phase)`` of a re-plan (samples ``0 .. k + 1``
            kept), else -1.
        ratio: the time-step ratio applied (``dt <- dt * ratio``; 1 if none).
        ik_failures: samples of the re-planned remainder whose IK failed (a later re-plan
            may replace them before they are reached: the log's ``ik_failures`` metric
            counts those of the plan as executed).
        qd_ref_jump: rad/s, the largest jump of the reference's joint velocity at this
            instant (0 for a C1 reference; the paper's re-timing makes one).
        applied: False if the event could not be applied (``note`` says why).
        note: what happened, in words.
    """

    kind: str
    t: float
    step: int
    phase: float
    sample: int
    ratio: float
    ik_failures: int
    qd_ref_jump: float
    applied: bool
    note: str


def check_events(events, duration: float) -> tuple:
    """``events`` as a tuple sorted by (first) time; errors name the event and what is wrong."""
    if isinstance(events, EVENT_TYPES):
        events = (events,)
    try:
        items = tuple(events)
    except TypeError:
        raise TypeError(f"events: expected a sequence of {[c.__name__ for c in EVENT_TYPES]}, "
                        f"got {type(events).__name__}") from None
    for i, ev in enumerate(items):
        if not isinstance(ev, EVENT_TYPES):
            raise TypeError(f"events[{i}]: expected one of "
                            f"{[c.__name__ for c in EVENT_TYPES]}, got {type(ev).__name__}")
        times = (ev.t,) if isinstance(ev, (GoalMove, ObstacleAppears)) else (ev.t0, ev.t1)
        for name, value in zip(("t",) if len(times) == 1 else ("t0", "t1"), times):
            if not (isinstance(value, (int, float, np.floating, np.integer))
                    and np.isfinite(value) and 0.0 <= float(value) <= duration):
                raise ValueError(f"events[{i}] ({type(ev).__name__}): {name} = {value!r} is "
                                 f"outside [0, duration] = [0, {duration}] s")
        if len(times) == 2 and not times[0] < times[1]:
            raise ValueError(f"events[{i}] ({type(ev).__name__}): need t0 < t1, got "
                             f"t0 = {times[0]}, t1 = {times[1]}")
        if isinstance(ev, Push):
            f = np.asarray(ev.force, dtype=np.float64)
            if f.shape != (3,) or not np.all(np.isfinite(f)):
                raise ValueError(f"events[{i}] (Push): force must be a finite (3,) vector in N, "
                                 f"got {ev.force!r}")
    return tuple(sorted(items, key=lambda e: e.t if hasattr(e, "t") else e.t0))

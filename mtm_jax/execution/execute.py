"""Algorithm 4 online in simulation: :func:`execute` and :func:`execute_batch`.

The paper's loop (Algorithm 4), as run here:

- lines 1-6: the demo's TCP poses become 6 task signals (:func:`kinematics.poses_to_task`),
  each is morphed to the new start and goal (Algorithm 1), obstacles known at the start are
  avoided (Algorithm 2, in the task dimensions ``obstacle_dims``);
- line 7: IK along the plan (seedless for the first sample: the arm starts at rest there);
- line 8: ``dt = duration / (T - 1)`` per sample interval;
- lines 9-21: the PD controller tracks a C2 joint reference (:mod:`.reference`) driven by the
  phase (:mod:`.phase`); at a :class:`GoalMove` (or :class:`ObstacleAppears`) the rest is
  re-planned from the current state (Algorithm 3, continuous), the IK restarts from the current
  joints, the reference is spliced C2 and the time step re-scaled: ``retime="paper"`` is lines
  17-18 as printed (``dt <- dt * dist_new / dist_old``, the chord ratio, applied at once: the
  reference's velocity jumps there); ``retime="smooth"`` uses the ratio of remaining joint
  path lengths and blends the rate through the phase filter, so the reference stays C2.
- beyond the paper: during a :class:`Hold` or a :class:`Push` the phase slows with the TCP
  tracking error (phase stopping, :mod:`.phase`), so the reference waits for the arm.

Bad input (unreachable start or goal, an event time outside ``[0, duration]``, an obstacle
containing the start or a goal) raises before anything is simulated. What goes wrong while
the arm moves (IK failures, joint limits, an event that cannot be applied) is in the log's
``events``, ``metrics`` and ``status``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mtm_jax.execution import _engine, _planning
from mtm_jax.execution.events import GoalMove, ObstacleAppears, check_events
from mtm_jax.execution.log import ExecutionLog, compute_metrics, status_of
from mtm_jax.execution.model import SimRobot

RETIME = ("smooth", "paper")


class ExecuteOptions(NamedTuple):
    """Options of :func:`execute` (defaults in brackets).

    Attributes:
        settle: s simulated after the phase reached the goal sample [0.5].
        ease_time: s of nominal motion over which the reference eases in at the start and out
            at the goal (rest to rest, :func:`~mtm_jax.execution.phase.warp`) [0.1].
        monitor_period: s between supervisor ticks (phase stopping update), at least the
            simulation time step, rounded to whole steps [0.01].
        phase_stop: slow the phase when the TCP falls behind [True].
        stop_free, stop_scale: m, the phase-stopping law ``g(e)`` of :mod:`.phase`
            [1e-3, 1e-3].
        phase_time_constant: s, the phase filter's time constant [0.05].
        retreat_time: s, time constant with which a stopped phase retreats to the arm's own
            phase (the plan's point nearest the TCP) [0.05].
        reach_tolerance: m, for ``time_to_goal`` [1e-3].
        goal_tolerance: m, for ``status`` [1e-4].
        goal_rotation_tolerance: rad, for ``status`` with ``mask`` ``"pose"`` (the full
            rotation angle) or ``"position+axis"`` (the tool-axis angle) [1e-3]: about what
            ``goal_tolerance`` is at 0.1 m from the TCP.
        ik_position_tolerance, ik_rotation_tolerance: of every IK solve [1e-6 m, 1e-5 rad].
        reach_restarts: random IK restarts when checking that start and goals are reachable
            [64].
        seed: of those restarts [0].
        threads: ``mujoco.rollout`` threads (1: the calling thread) [1].
    """

    settle: float = 0.5
    ease_time: float = 0.1
    monitor_period: float = 0.01
    phase_stop: bool = True
    stop_free: float = 1e-3
    stop_scale: float = 1e-3
    phase_time_constant: float = 0.05
    retreat_time: float = 0.05
    reach_tolerance: float = 1e-3
    goal_tolerance: float = 1e-4
    goal_rotation_tolerance: float = 1e-3
    ik_position_tolerance: float = 1e-6
    ik_rotation_tolerance: float = 1e-5
    reach_restarts: int = 64
    seed: int = 0
    threads: int = 1


def execute(sim: SimRobot, demo, start, goal, duration: float, mask: str = "position+axis",
            events=(), obstacles=None, retime: str = "smooth", *, q_start=None,
            obstacle_dims=(0, 1, 2), options: ExecuteOptions | None = None) -> ExecutionLog:
    """Execute a demo morphed to a new start and goal on the simulated arm (Algorithm 4).

    Args:
        sim: from :func:`~mtm_jax.execution.build_model`.
        demo: ``(T, 4, 4)`` demonstrated TCP poses (``T >= 4``), base frame, m.
        start, goal: ``(4, 4)`` TCP poses; the arm starts at rest at the IK of ``start``.
        duration: s, the desired motion time (``t_desired``).
        mask: what the IK tracks: ``"pose"``, ``"position+axis"`` (a 5-joint arm: position
            and tool axis, roll free) or ``"position"``.
        events: a sequence of :class:`GoalMove`, :class:`ObstacleAppears`, :class:`Hold`,
            :class:`Push`, times in ``[0, duration]``.
        obstacles: :class:`mtm_jax.Spheres` known at the start (Algorithm 4 lines 4-5), or
            None; centres ``(K, len(obstacle_dims))`` in m.
        retime: ``"smooth"`` (default, C2) or ``"paper"`` (lines 17-18 as printed: the
            reference's velocity jumps at a re-plan).
        q_start: ``(J,)`` the joints the arm starts at (they must reach ``start`` within the IK
            tolerances; this chooses the IK branch), or None: the branch chosen for the whole
            initial plan by the search of :meth:`kinematics.Robot.ik_trajectory` (seed
            ``options.seed``), so that no branch that is roomy at the start but meets a joint
            limit later is taken.
        obstacle_dims: the task dimensions the spheres live in, a subset of ``(0, 1, 2)``
            (x, y, z of the TCP); ``(0, 1)`` avoids circles in the x-y plane (e.g. on a board).
        options: :class:`ExecuteOptions`.

    Returns:
        :class:`~mtm_jax.execution.ExecutionLog`.

    Raises:
        ValueError / TypeError naming the argument: shapes, a start or goal the arm cannot
        reach, event times outside ``[0, duration]``, an obstacle containing the start or a
        goal.
    """
    logs = execute_batch(sim, demo, np.asarray(start)[None], np.asarray(goal)[None], duration,
                         mask, events=[events], obstacles=[obstacles], retime=retime,
                         q_starts=None if q_start is None else np.asarray(q_start)[None],
                         obstacle_dims=obstacle_dims, options=options)
    return logs[0]


def execute_batch(sim: SimRobot, demo, starts, goals, duration, mask: str = "position+axis",
                  events=None, obstacles=None, retime: str = "smooth", *, q_starts=None,
                  obstacle_dims=(0, 1, 2), options: ExecuteOptions | None = None
                  ) -> list[ExecutionLog]:
    """Many executions at once: :func:`execute` for ``B`` starts and goals.

    Each execution gives what :func:`execute` gives it alone (its own clock, supervisor
    ticks and events; nothing depends on the rest of the batch). They are simulated together
    (``mujoco.rollout`` on ``options.threads`` threads, each execution in chunks up to its
    next event while it tracks well, tick by tick while it is held, pushed or behind; see
    :mod:`mtm_jax.execution._engine`); the initial plans and IK are solved in one batched
    call, and the re-plans of up to 16 executions together.

    Args:
        demo: ``(T, 4, 4)`` shared, or ``(B, T, 4, 4)``.
        starts, goals: ``(B, 4, 4)``.
        duration: s, scalar or ``(B,)``.
        events: None, or a sequence of ``B`` event sequences.
        obstacles: None, one :class:`mtm_jax.Spheres` for all, or a sequence of ``B``
            (Spheres or None).
        q_starts: None or ``(B, J)``, as ``q_start`` in :func:`execute`. Without it the start
            joints of every query come from one batched branch search with the same seed for
            each (the same as :func:`execute` gives, whatever else is in the batch).
        sim, mask, retime, obstacle_dims, options: as in :func:`execute`.

    Returns:
        ``B`` :class:`~mtm_jax.execution.ExecutionLog`.
    """
    from kinematics import MASKS, poses_to_task, task_to_poses
    from kinematics._checks import check_poses

    import mtm_jax

    opts = ExecuteOptions() if options is None else options
    if not isinstance(opts, ExecuteOptions):
        raise TypeError(f"options: expected ExecuteOptions, got {type(opts).__name__}")
    if not isinstance(sim, SimRobot):
        raise TypeError(f"sim: expected a SimRobot (build_model), got {type(sim).__name__}")
    _check_options(opts, sim.timestep)
    robot = sim.robot
    if mask not in MASKS:
        raise ValueError(f"mask: expected one of {MASKS}, got {mask!r}")
    if retime not in RETIME:
        raise ValueError(f"retime: expected one of {RETIME}, got {retime!r}")
    dims = tuple(int(d) for d in obstacle_dims)
    if not dims or len(set(dims)) != len(dims) or not set(dims) <= {0, 1, 2}:
        raise ValueError(f"obstacle_dims: expected distinct task dimensions among (0, 1, 2) "
                         f"(the TCP position), got {obstacle_dims!r}")
    starts = check_poses(starts, "starts")
    goals = check_poses(goals, "goals")
    if starts.ndim != 3 or goals.shape != starts.shape:
        raise ValueError(f"starts, goals: expected two (B, 4, 4) arrays of one shape, got "
                         f"{starts.shape} and {goals.shape}")
    b = starts.shape[0]
    demos = check_poses(demo, "demo")
    shared_demo = demos.ndim == 3
    if shared_demo:
        demos = np.broadcast_to(demos, (b,) + demos.shape)
    if demos.ndim != 4 or demos.shape[0] != b or demos.shape[1] < 4:
        raise ValueError(f"demo: expected (T, 4, 4) or ({b}, T, 4, 4) with T >= 4, got "
                         f"{np.shape(demo)}")
    t = demos.shape[1]
    try:
        durations = np.broadcast_to(np.asarray(duration, dtype=np.float64), (b,))
    except (TypeError, ValueError):
        raise ValueError(f"duration: expected a scalar or ({b},) values in s (one per "
                         f"execution), got {np.shape(duration)}") from None
    if not np.all(np.isfinite(durations) & (durations > 0)):
        raise ValueError(f"duration: expected finite values > 0 (s), got {duration!r}")
    per_events = [()] * b if events is None else list(events)
    if len(per_events) != b:
        raise ValueError(f"events: expected {b} event sequences (one per execution), got "
                         f"{len(per_events)}")
    per_events = [check_events(e, float(d)) for e, d in zip(per_events, durations)]
    if obstacles is None or isinstance(obstacles, mtm_jax.Spheres):
        per_obstacles = [obstacles] * b
    else:
        per_obstacles = list(obstacles)
        if len(per_obstacles) != b:
            raise ValueError(f"obstacles: expected None, one Spheres or {b} entries, got "
                             f"{len(per_obstacles)}")
    ease = opts.ease_time * (t - 1) / durations  # samples
    if not np.all((opts.ease_time > 0) & (ease <= (t - 1) / 4)):
        raise ValueError(f"options.ease_time: expected 0 < ease_time <= duration / 4, got "
                         f"{opts.ease_time} s for durations {durations.tolist()}")
    ik_options = dict(position_tolerance=opts.ik_position_tolerance,
                      rotation_tolerance=opts.ik_rotation_tolerance)

    # Every goal the arm is sent to must be reachable: check them all in one IK call.
    moved = [(i, j, np.asarray(ev.goal, dtype=np.float64)) for i, evs in enumerate(per_events)
             for j, ev in enumerate(evs) if isinstance(ev, GoalMove)]
    for i, j, g in moved:
        check_poses(g, f"events[{i}][{j}].goal")
    targets = np.concatenate([starts, goals] + ([np.stack([g for _, _, g in moved])]
                                                if moved else []))
    names = ([f"starts[{i}]" if b > 1 else "start" for i in range(b)]
             + [f"goals[{i}]" if b > 1 else "goal" for i in range(b)]
             + [f"events[{i}][{j}] (GoalMove).goal" for i, j, _ in moved])
    reach = robot.ik(targets, mask=mask, restarts=opts.reach_restarts, seed=opts.seed,
                     **ik_options)
    for n, name in enumerate(names):
        if not reach.success[n]:
            rot = reach.rotation_error[n]
            raise ValueError(f"{name}: the arm cannot reach this pose with mask {mask!r} (best "
                             f"IK of {1 + opts.reach_restarts} starts: position error "
                             f"{reach.position_error[n]:.3g} m"
                             + ("" if np.isnan(rot) else f", rotation error {rot:.3g} rad")
                             + ")")
    # Obstacles must not contain the start or any goal (there is no plan then).
    for i in range(b):
        points = [("start", starts[i]), ("goal", goals[i])] + [
            (f"GoalMove at t = {ev.t}", np.asarray(ev.goal)) for ev in per_events[i]
            if isinstance(ev, GoalMove)]
        sets = [("obstacles", per_obstacles[i])] + [
            (f"ObstacleAppears at t = {ev.t}", ev.spheres) for ev in per_events[i]
            if isinstance(ev, ObstacleAppears)]
        for label, spheres in sets:
            if spheres is None:
                continue
            _check_spheres(spheres, len(dims), label)
            for what, pose in points:
                hit = _engine._inside(pose[:3, 3], spheres, dims)
                if hit is not None:
                    where = f"[{i}]" if b > 1 else ""
                    raise ValueError(f"{label}{where}: sphere {hit} contains the {what} "
                                     f"position {pose[:3, 3].tolist()}")

    # Algorithm 4 lines 1-8, batched. Each query's start, goal and moved goals in task space,
    # in the frame of its demo, each rotation vector the one of its rotation nearest the
    # demo's (start: its first sample; goals: its last), so no whole tool turn is added.
    points = [[starts[i], goals[i]] + [np.asarray(ev.goal, dtype=np.float64)
                                       for ev in per_events[i] if isinstance(ev, GoalMove)]
              for i in range(b)]
    width = max(len(p) for p in points)
    points = np.stack([np.stack(p + [p[-1]] * (width - len(p))) for p in points])
    if shared_demo:
        xd, r = poses_to_task(demos[0])
        x_demo, rot_ref = [xd] * b, [r] * b
        x_points = poses_to_task(points, reference=r)[0]
    else:
        pairs = [poses_to_task(d) for d in demos]
        x_demo, rot_ref = [p[0] for p in pairs], [p[1] for p in pairs]
        x_points = np.stack([poses_to_task(points[i], reference=rot_ref[i])[0]
                             for i in range(b)])
    x_points = np.array(x_points)
    near = np.stack([np.concatenate([x[:1, 3:], np.repeat(x[-1:, 3:], width - 1, axis=0)])
                     for x in x_demo])
    x_points[..., 3:] = _nearest_turn(x_points[..., 3:], near)
    plans = _planning.plan_batch(np.stack(x_demo), x_points[:, 0], x_points[:, 1],
                                 per_obstacles, dims)
    queries, joints_targets = [], []
    for i, p in enumerate(plans):
        if not p.collision_free:
            raise ValueError(f"obstacles{f'[{i}]' if b > 1 else ''}: no collision-free plan "
                             f"({p.note})")
        joints_targets.append(task_to_poses(p.x, rot_ref[i]))
        queries.append(_engine.Query(
            demo=x_demo[i], rotation_ref=rot_ref[i], plan=p.x, joints=None, ik_ok=None,
            goal=goals[i].copy(), duration=float(durations[i]), ease=float(ease[i]),
            events=_engine.schedule(per_events[i], sim.timestep, x_points[i, 2:]),
            spheres=per_obstacles[i]))
    targets = np.stack(joints_targets)
    if q_starts is None:
        # The branch is chosen for the whole initial plan (the search of ik_trajectory), not
        # for its first sample alone: a start branch with the most room at sample 0 can meet
        # a joint limit later on. The same seed for each: a branch does not depend on the
        # batch.
        res = robot.ik_trajectory(targets, mask=mask, seed=np.full(b, opts.seed),
                                  **ik_options)
        joints, ok = np.array(res.q), np.array(res.success, dtype=bool)
        lost = np.flatnonzero(~ok[:, 0])
        if lost.size:  # a branch followed backwards that misses the start (the arm starts
            # at rest on the start pose): the branch of the start alone, followed forwards
            first = robot.ik_trajectory(targets[lost, :1], mask=mask,
                                        seed=np.full(lost.size, opts.seed), **ik_options)
            again = robot.ik_trajectory(targets[lost], q0=first.q[:, 0], mask=mask,
                                        **ik_options)
            joints[lost], ok[lost] = again.q, again.success
    else:
        q0 = np.asarray(q_starts, dtype=np.float64)
        if q0.shape != (b, robot.dof):
            raise ValueError(f"q_start(s): expected shape ({b}, {robot.dof}), got {q0.shape}")
        reached = robot.fk(q0)
        err = np.linalg.norm(reached[:, :3, 3] - starts[:, :3, 3], axis=1)
        bad = np.flatnonzero(err > opts.ik_position_tolerance)
        if bad.size:
            raise ValueError(f"q_start(s)[{bad[0]}]: its TCP is {err[bad[0]]:.3g} m from the "
                             f"start pose (tolerance {opts.ik_position_tolerance} m)")
        res = robot.ik_trajectory(targets, q0=q0, mask=mask, **ik_options)
        joints, ok = np.array(res.q), np.array(res.success, dtype=bool)
    for i, q in enumerate(queries):
        q.joints, q.ik_ok = joints[i], ok[i]

    cfg = _engine.Settings(
        retime=retime, mask=mask, ik_options=ik_options, obstacle_dims=dims,
        settle=opts.settle, monitor_period=opts.monitor_period, phase_stop=opts.phase_stop,
        stop_free=opts.stop_free, stop_scale=opts.stop_scale,
        phase_time_constant=opts.phase_time_constant, retreat_time=opts.retreat_time,
        threads=int(opts.threads))
    rows, _ = _engine.run(sim, queries, cfg)
    tool_axis = (0.0, 0.0, 1.0)
    return [_log_of(sim, q, r, mask, tool_axis, opts, t) for q, r in zip(queries, rows)]


_POSITIVE = ("ease_time", "monitor_period", "stop_scale", "phase_time_constant",
             "retreat_time", "reach_tolerance", "goal_tolerance", "goal_rotation_tolerance",
             "ik_position_tolerance", "ik_rotation_tolerance")
_NON_NEGATIVE = ("settle", "stop_free")


def _check_options(opts: ExecuteOptions, timestep: float) -> None:
    """Each field of ``opts`` as documented; errors name ``options.<field>``."""
    def real(value) -> bool:
        return (isinstance(value, (int, float, np.integer, np.floating))
                and not isinstance(value, (bool, np.bool_)) and bool(np.isfinite(value)))

    for name in _POSITIVE + _NON_NEGATIVE:
        value = getattr(opts, name)
        if not (real(value) and (value > 0 if name in _POSITIVE else value >= 0)):
            bound = "> 0" if name in _POSITIVE else ">= 0"
            raise ValueError(f"options.{name}: expected a finite number {bound}, got {value!r}")
    if opts.monitor_period < timestep:
        raise ValueError(f"options.monitor_period: expected at least the simulation time step "
                         f"{timestep} s, got {opts.monitor_period!r}")
    if not isinstance(opts.phase_stop, (bool, np.bool_)):
        raise TypeError(f"options.phase_stop: expected a bool, got {opts.phase_stop!r}")
    for name, low in (("reach_restarts", 0), ("seed", 0), ("threads", 1)):
        value = getattr(opts, name)
        if not (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
                and value >= low):
            raise ValueError(f"options.{name}: expected an integer >= {low}, got {value!r}")


def _nearest_turn(r: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Of the rotation vectors of the rotations ``r`` ``(..., 3)`` (rad), the ones nearest
    ``a`` ``(..., 3)``.

    Those of the rotation by ``theta = |r|`` about ``u`` are ``(theta + 2 pi k) u`` for whole
    ``k``; the distance to ``a`` is smallest at ``k = round((u . a - theta) / (2 pi))``. For
    the identity (``theta = 0``) every direction ``u`` is one: ``u`` is ``a``'s own.
    """
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    norm_a = np.linalg.norm(a, axis=-1, keepdims=True)
    tiny = theta < 1e-12
    u = np.where(tiny, a / np.where(norm_a > 0, norm_a, 1.0), r / np.where(tiny, 1.0, theta))
    theta = np.where(tiny, 0.0, theta)
    k = np.round((np.sum(u * a, axis=-1, keepdims=True) - theta) / (2.0 * np.pi))
    return np.where(k == 0, r, (theta + 2.0 * np.pi * k) * u)


def _check_spheres(spheres, d: int, label: str) -> None:
    import mtm_jax

    if not isinstance(spheres, mtm_jax.Spheres):
        raise TypeError(f"{label}: expected mtm_jax.Spheres, got {type(spheres).__name__}")
    c = np.asarray(spheres.centers, dtype=np.float64)
    r = np.asarray(spheres.radii, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != d or r.shape != (c.shape[0],):
        raise ValueError(f"{label}: expected centers (K, {d}) (one column per obstacle "
                         f"dimension) and radii (K,), got {c.shape} and {r.shape}")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r)) and np.all(r >= 0)):
        raise ValueError(f"{label}: centers and radii must be finite, radii >= 0")


def _log_of(sim: SimRobot, q: _engine.Query, rows: tuple, mask: str, tool_axis,
            opts: ExecuteOptions, t: int) -> ExecutionLog:
    sens, q_ref, qd_ref, qdd_ref, sample, tcp_ref = rows
    S = sim.sensors
    n = sens.shape[0]
    tcp = np.zeros((n, 4, 4))
    tcp[:, 3, 3] = 1.0
    tcp[:, :3, 3] = sens[:, S["tcp_pos"]]
    tcp[:, :3, :3] = _quat_to_matrix(sens[:, S["tcp_quat"]])
    log = ExecutionLog(
        t=np.arange(n) * sim.timestep, q=sens[:, S["q"]], qd=sens[:, S["qd"]], q_ref=q_ref,
        qd_ref=qd_ref, qdd_ref=qdd_ref, tcp=tcp, tcp_ref=tcp_ref,
        tcp_vel=sens[:, S["tcp_vel"]], phase=sample,
        joint_force=sens[:, S["joint_force"]], limit_force=sens[:, S["limit_force"]],
        demo=q.demo, plan_initial=q.plan_initial, plan=q.plan, joints_plan=q.joints,
        ik_success=q.ik_ok, goal=q.goal, events=tuple(q.applied), metrics={}, status=0)
    metrics = compute_metrics(log, robot=sim.robot, mask=mask, tool_axis=tool_axis,
                              duration=q.duration, reach_tolerance=opts.reach_tolerance,
                              velocity_limit=sim.velocity_limit, effort_limit=sim.effort_limit,
                              phase_end=t - 1)
    return log._replace(metrics=metrics, status=status_of(metrics, opts.goal_tolerance, mask,
                                                          opts.goal_rotation_tolerance))


def _quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """``(N, 4)`` unit quaternions (w, x, y, z) -> ``(N, 3, 3)``."""
    w, x, y, z = (quat[:, i] for i in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)

"""The online loop of Algorithm 4 (lines 9-21) for a batch of executions.

Every execution keeps its own clock, and its supervisor acts at its own *boundaries*: every
``monitor_period`` (a *tick*: the phase-stopping target is updated from the latest TCP
tracking error), at each of its events, and when it ends. Between two boundaries the phase
rate target is constant, so the phase over the stretch (closed form, :mod:`.phase`), the
reference and the PD set-points of every step (vectorized, :mod:`.reference`) are computed at
once and the physics runs in one ``mujoco.rollout`` call. What an execution does depends only
on its own inputs, never on what else is in the batch (``execute_batch`` gives each execution
what :func:`~mtm_jax.execution.execute` gives it alone).

An execution advances in one of two ways, with the same result:

- *ticking*, one tick at a time, while the target may change at the next tick: the tracking
  error was above the phase-stopping threshold ``stop_free`` at the last boundary, or the TCP
  is held or pushed;
- *free* otherwise: if the error stays below the threshold at every tick, the target there is
  the nominal rate, the one it runs with now, so the execution runs on to its next event (at
  most :data:`FREE_STEPS` steps) in one chunk. The errors at the ticks inside are checked
  afterwards; at the first tick whose error is above the threshold the chunk is cut (the
  steps after it are dropped and simulated again, ticking).

Per round, the ticking executions go in one ``mujoco.rollout`` call and the free ones in
another (each call runs its executions for the longest of their chunks; the shorter ones keep
only their own steps).

Re-plans (Algorithm 4 lines 10-18: a :class:`GoalMove` or :class:`ObstacleAppears`) are solved
together: an execution at a re-plan waits (the others keep going) until
:data:`REPLAN_BATCH` wait or none can advance; then one continuous re-plan
(:func:`mtm_jax.replan_batch`) and one IK call (:meth:`kinematics.Robot.ik_trajectory`) serve
all of them. Holds and pushes are switched at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout

from mtm_jax.execution import _planning, phase as ph, reference as rf
from mtm_jax.execution.events import AppliedEvent, GoalMove, Hold, ObstacleAppears
from mtm_jax.execution.model import CONTROL_SPEC, SimRobot

FREE_STEPS = 250
"""The longest chunk of a free execution (bounds the memory of a round and what a cut
re-simulates)."""

REPLAN_BATCH = 16
"""Re-plans solved together: kinematics rolls out up to 16 trajectories per compiled call at
about the cost of one."""

_FK_BLOCKS = (256, 2048, 8192)  # row counts of the reference's forward kinematics (one
# compiled program each)


@dataclass
class Query:
    """One execution's inputs and mutable state (host side)."""

    demo: np.ndarray  # (T, 6)
    rotation_ref: np.ndarray  # (3, 3) of poses_to_task
    plan: np.ndarray  # (T, 6)
    joints: np.ndarray  # (T, J)
    ik_ok: np.ndarray  # (T,)
    goal: np.ndarray  # (4, 4)
    duration: float
    ease: float  # samples eased at each end (phase.warp's delta)
    events: list  # [(step, order, kind, event, data)] sorted
    spheres: object = None  # mtm_jax.Spheres known so far (None: none)
    # filled by the loop
    plan_initial: np.ndarray = None
    applied: list = field(default_factory=list)
    done_step: int = -1
    max_steps: int = 0


@dataclass(frozen=True)
class Settings:
    retime: str
    mask: str
    ik_options: dict
    obstacle_dims: tuple
    settle: float
    monitor_period: float
    phase_stop: bool
    stop_free: float
    stop_scale: float
    phase_time_constant: float
    retreat_time: float
    threads: int


def _merge_spheres(a, b):
    import mtm_jax

    if a is None:
        return b
    return mtm_jax.Spheres(np.concatenate([np.asarray(a.centers), np.asarray(b.centers)]),
                           np.concatenate([np.asarray(a.radii), np.asarray(b.radii)]))


def schedule(events, timestep: float, goal_tasks) -> list:
    """``[(step, order, kind, event, data)]``: each event (and each end of a hold or push) at
    its nearest step, in time order (a start before an end at the same step). ``data`` is the
    new goal in task space for a :class:`GoalMove` (``goal_tasks``, in the order of the
    GoalMove events), else None."""
    out = []
    moves = iter(goal_tasks)
    for i, ev in enumerate(events):
        if isinstance(ev, GoalMove):
            out.append((int(round(ev.t / timestep)), 2 * i, "goal_move", ev, next(moves)))
        elif isinstance(ev, ObstacleAppears):
            out.append((int(round(ev.t / timestep)), 2 * i, "obstacle", ev, None))
        else:
            kind = "hold" if isinstance(ev, Hold) else "push"
            out.append((int(round(ev.t0 / timestep)), 2 * i, f"{kind}_start", ev, None))
            out.append((int(round(ev.t1 / timestep)), 2 * i + 1, f"{kind}_end", ev, None))
    return sorted(out, key=lambda e: (e[0], e[1]))


class _Batch:
    """Stacked per-execution arrays of the loop (row ``i``: execution ``i``)."""

    def __init__(self, sim: SimRobot, queries: list[Query], cfg: Settings):
        self.sim, self.queries, self.cfg = sim, queries, cfg
        b, j = len(queries), sim.dof
        t = queries[0].plan.shape[0]
        self.T = t
        self.h = h = sim.timestep
        self.tick = max(1, int(round(cfg.monitor_period / h)))
        self.settle = int(round(cfg.settle / h))
        self.omega = 1.0 / cfg.phase_time_constant
        self.refs = [rf.interpolate(q.joints) for q in queries]
        n_replans = max((sum(e[2] in ("goal_move", "obstacle") for e in q.events)
                         for q in queries), default=0)
        self.breaks, self.coef, self.segments = rf.stack(self.refs, t - 1 + n_replans)
        self.ease = np.array([q.ease for q in queries])
        self.length = t - 1 + 2.0 * self.ease  # phase range [0, L]
        self.rate_nominal = np.array([L / q.duration for L, q in zip(self.length, queries)])
        # The phase s, its rate and acceleration at each execution's own step.
        self.s, self.rate, self.accel = np.zeros(b), self.rate_nominal.copy(), np.zeros(b)
        self.target = self.rate_nominal.copy()  # the phase rate target since the last boundary
        self.retarget = np.ones(b, dtype=bool)  # at a boundary: the target is due
        self.state = np.stack([sim.state_at_rest(q.joints[0]) for q in queries])
        self.step = np.zeros(b, dtype=np.int64)
        self.holds = np.zeros(b, dtype=np.int64)  # active holds (counts: they may overlap)
        self.anchor = np.zeros((b, 3))
        self.force = np.zeros((b, 3))
        self.error = np.zeros(b)  # TCP tracking error (m) at the last boundary
        self.arm_phase = np.zeros(b)  # phase of the plan's point nearest the actual TCP
        self.sample = np.zeros(b)  # sigma: the phase in plan samples (phase.warp)
        self.last_qd_ref = np.zeros((b, j))  # reference velocity at the current time
        self.next_event = np.zeros(b, dtype=np.int64)  # index into the query's events
        self.next_step = np.array([q.events[0][0] if q.events else _NEVER for q in queries],
                                  dtype=np.int64)
        self.pending_jump: list[list[int]] = [[] for _ in range(b)]
        self.waiting: dict[int, tuple] = {}  # execution -> its re-plan due now
        self.done = np.full(b, -1, dtype=np.int64)  # step at which the phase reached its end
        for q in queries:
            q.plan_initial = q.plan.copy()
            q.max_steps = int(np.ceil(_max_time(q, cfg.settle) / h))
        self.limit = np.array([q.max_steps for q in queries], dtype=np.int64)  # last step
        self.active = np.ones(b, dtype=bool)
        self.pieces: list[list[tuple]] = [[] for _ in range(b)]  # the log, chunk by chunk
        self.scratch = mujoco.MjData(sim.model)
        self.simulated = 0  # env-steps simulated (dropped ones included)

    # ----------------------------------------------------------------- helpers
    def joints_now(self, i: int) -> np.ndarray:
        nq = self.sim.model.nq
        return self.state[i, 1:1 + nq][: self.sim.dof]

    def tcp_of(self, q) -> np.ndarray:
        self.scratch.qpos[: self.sim.dof] = q
        mujoco.mj_kinematics(self.sim.model, self.scratch)
        return self.scratch.site_xpos[self.sim.tcp_site].copy()

    def fk(self, q: np.ndarray) -> np.ndarray:
        """``robot.fk`` of ``(N, J)`` rows in blocks of fixed sizes (one compilation each)."""
        n = len(q)
        out = np.empty((n, 4, 4))
        start = 0
        while start < n:  # the largest block that fits, the last one padded
            size = max([b for b in _FK_BLOCKS if b <= n - start], default=_FK_BLOCKS[0])
            rows = q[start:start + size]
            m = len(rows)
            if m < size:
                rows = np.concatenate([rows, np.repeat(rows[-1:], size - m, axis=0)])
            out[start:start + m] = self.sim.robot.fk(rows)[:m]
            start += m
        return out

    # ----------------------------------------------------------------- events
    def apply_events(self, i: int) -> None:
        """The events due at execution ``i``'s step, in order, up to the first re-plan (which
        waits in :attr:`waiting`; the rest follow once it is solved)."""
        q, step = self.queries[i], int(self.step[i])
        while self.next_event[i] < len(q.events) and q.events[self.next_event[i]][0] == step:
            _, _, kind, ev, data = q.events[self.next_event[i]]
            self.next_event[i] += 1
            base = dict(kind=kind, t=step * self.h, step=step, phase=float(self.sample[i]),
                        sample=-1, ratio=1.0, ik_failures=0, qd_ref_jump=0.0, applied=True,
                        note="")
            if kind in ("goal_move", "obstacle"):
                self.waiting[i] = (kind, ev, data, base)
                break
            if kind == "hold_start":
                self.holds[i] += 1
                self.anchor[i] = self.tcp_of(self.joints_now(i))
                base["note"] = "TCP held at " + np.array2string(self.anchor[i], precision=4)
            elif kind == "hold_end":
                self.holds[i] -= 1
                base["note"] = "released"
            elif kind == "push_start":
                self.force[i] += np.asarray(ev.force, dtype=np.float64)
                base["note"] = f"force {np.asarray(ev.force).tolist()} N"
            else:  # push_end
                self.force[i] -= np.asarray(ev.force, dtype=np.float64)
                base["note"] = "push ends"
            q.applied.append(AppliedEvent(**base))
        nxt = self.next_event[i]
        self.next_step[i] = q.events[nxt][0] if nxt < len(q.events) else _NEVER
        self.retarget[i] = True

    def replan_waiting(self) -> None:
        """Algorithm 4 lines 10-18 for the waiting executions (up to :data:`REPLAN_BATCH`)
        at once."""
        items = sorted(self.waiting.items())[:REPLAN_BATCH]
        for i, _ in items:
            del self.waiting[i]
        for (i, (_, _, _, base)), out in zip(items, self._replan(items)):
            base.update(out)
            q = self.queries[i]
            if base["applied"]:
                self.pending_jump[i].append(len(q.applied))
            q.applied.append(AppliedEvent(**base))

    def _replan(self, items: list) -> list[dict]:
        from kinematics import task_to_poses

        cfg, t = self.cfg, self.T
        out: list = [None] * len(items)
        work = []  # (position in items, execution, k, goal (4, 4), x_goal (6,), spheres)
        for n, (i, (kind, ev, x_goal, base)) in enumerate(items):
            q, s = self.queries[i], base["phase"]
            k = int(np.floor(s))
            if k > t - 4:
                out[n] = dict(applied=False, note=f"too late to re-plan: the phase is at sample "
                              f"{s:.2f} > T - 4 = {t - 4}")
                continue
            spheres = q.spheres
            if kind == "goal_move":
                goal = np.asarray(ev.goal, dtype=np.float64)
            else:
                goal, x_goal = q.goal, q.plan[-1]
                spheres = _merge_spheres(spheres, ev.spheres)
                inside = _inside(self.tcp_of(self.joints_now(i)), ev.spheres,
                                 cfg.obstacle_dims)
                if inside is not None:
                    q.spheres = spheres  # known from now on, even though not avoided here
                    out[n] = dict(applied=False, note=f"the TCP is inside obstacle {inside} "
                                  "when it appears: nothing to re-plan around")
                    continue
            work.append((n, i, k, goal, x_goal, spheres))
        if not work:
            return out
        rows = [w[1] for w in work]
        ks = np.array([w[2] for w in work])
        try:
            plans = _planning.replan_batch(
                np.stack([self.queries[i].demo for i in rows]),
                np.stack([self.queries[i].plan for i in rows]), ks,
                np.stack([w[4] for w in work]), [w[5] for w in work], cfg.obstacle_dims)
        except ValueError as exc:
            if len(work) == 1:
                n, i, _, _, _, spheres = work[0]
                if items[n][1][0] == "obstacle":
                    self.queries[i].spheres = spheres
                out[n] = dict(sample=work[0][2], applied=False, note=f"re-plan failed: {exc}")
                return out
            # One bad re-plan must not take the others with it: solve them one by one.
            for w in work:
                out[w[0]] = self._replan([items[w[0]]])[0]
            return out
        # A re-plan that still crosses an obstacle is not used (as the initial plan would
        # not be): the arm keeps its plan and the event is reported as not applied.
        solved = []
        for w, p in zip(work, plans):
            n, i, k, _, _, spheres = w
            if p.collision_free:
                solved.append((w, p))
                continue
            if items[n][1][0] == "obstacle":
                self.queries[i].spheres = spheres  # known from now on, though not avoided
            out[n] = dict(sample=k, applied=False,
                          note=f"no collision-free re-plan ({p.note}): the plan is kept")
        if not solved:
            return out
        work, plans = [w for w, _ in solved], [p for _, p in solved]
        rows = [w[1] for w in work]
        ks = np.array([w[2] for w in work])
        poses = [task_to_poses(p.x, self.queries[i].rotation_ref)[k + 1:]
                 for p, i, k in zip(plans, rows, ks)]
        seeds = np.stack([np.clip(self.joints_now(i), self.sim.robot.lower,
                                  self.sim.robot.upper) for i in rows])
        tails = _planning.joints(self.sim.robot, poses, seeds, cfg.mask, cfg.ik_options,
                                 length=t)
        for (n, i, k, goal, _, spheres), new, (tail, ok) in zip(work, plans, tails):
            out[n] = self._splice(i, k, goal, spheres, new, tail, ok, items[n][1][0],
                                  items[n][1][3]["phase"])
        return out

    def _splice(self, i, k, goal, spheres, new, tail, ok, kind, s) -> dict:
        """Lines 16-18 for execution ``i``: the re-planned joints from sample ``k + 2`` on,
        the reference spliced at phase sample ``s``, the time step re-scaled."""
        q, cfg = self.queries[i], self.cfg
        joints = q.joints.copy()
        joints[k + 2:] = tail[1:]
        failures = int(np.sum(~ok[1:]))
        dt = 1.0 / self.rate_nominal[i]
        if cfg.retime == "paper":
            ratio, note = _planning.paper_ratio(dt, q.joints, joints, k)
        else:
            ratio, note = _planning.smooth_ratio(q.joints, joints, k), ""
        if not (np.isfinite(ratio) and ratio > 0):
            note = f"time-step ratio {ratio} is not > 0: time step kept"
            ratio = 1.0
        self.refs[i] = rf.splice(self.refs[i], s, joints, k + 2)
        rf.put(self.breaks, self.coef, self.segments, i, self.refs[i])
        self.rate_nominal[i] /= ratio
        if cfg.retime == "paper":  # line 18 as printed: the new time step applies at once
            self.rate[i] = self.rate_nominal[i] * self.stop_factor(np.array([i]))[0]
            self.accel[i] = 0.0
        q.plan, q.joints, q.goal, q.spheres = new.x, joints, goal, spheres
        q.ik_ok = q.ik_ok.copy()
        q.ik_ok[k + 2:] = ok[1:]
        notes = [note] if note else []
        if kind == "obstacle":
            notes.append("avoided")
        return dict(sample=k, ratio=ratio, ik_failures=failures, note="; ".join(notes))

    # ----------------------------------------------------------------- phase stopping
    def stop_factor(self, idx: np.ndarray) -> np.ndarray:
        if not self.cfg.phase_stop:
            return np.ones(len(idx))
        return ph.stop_factor(self.error[idx], self.cfg.stop_free, self.cfg.stop_scale)

    def rate_target(self, idx: np.ndarray) -> np.ndarray:
        """The phase rate target of the executions ``idx`` (see :mod:`.phase`)."""
        g = self.stop_factor(idx)
        target = self.rate_nominal[idx] * g
        if self.cfg.phase_stop:
            pull = (self.arm_phase[idx] - self.s[idx]) / self.cfg.retreat_time
            target = target + (1.0 - g) * pull
        return target

    def free(self, idx: np.ndarray) -> np.ndarray:
        """Which of ``idx`` may run free: the target is the nominal rate (``g = 1`` at the
        last boundary) and nothing holds or pushes the TCP."""
        if not self.cfg.phase_stop:
            return np.ones(len(idx), dtype=bool)
        return ((self.target[idx] == self.rate_nominal[idx]) & (self.holds[idx] == 0)
                & ~np.any(self.force[idx] != 0.0, axis=1))

    # ----------------------------------------------------------------- the loop
    def run(self) -> None:
        cfg = self.cfg
        self.datas = [mujoco.MjData(self.sim.model) for _ in range(max(1, cfg.threads))]
        with rollout.Rollout(nthread=cfg.threads if cfg.threads > 1 else 0) as pool:
            self.pool = pool
            while self.active.any():
                for i in np.flatnonzero(self.active & (self.next_step == self.step)):
                    if i not in self.waiting:
                        self.apply_events(int(i))
                movable = self.active.copy()
                movable[list(self.waiting)] = False
                if self.waiting and (len(self.waiting) >= REPLAN_BATCH or not movable.any()):
                    self.replan_waiting()
                    continue  # then the rest of their events at this step
                idx = np.flatnonzero(movable)
                due = idx[self.retarget[idx]]
                self.target[due] = self.rate_target(due)
                self.retarget[due] = False
                free = self.free(idx)
                step = self.step[idx]
                end = np.minimum(self.next_step[idx], self.limit[idx])
                cap = np.where(free, step + FREE_STEPS, (step // self.tick + 1) * self.tick)
                end = np.minimum(end, cap)
                for rows, ends, is_free in ((idx[~free], end[~free], False),
                                            (idx[free], end[free], True)):
                    if rows.size:
                        self.advance(rows, ends, is_free)
        for i, (q, d) in enumerate(zip(self.queries, self.done)):
            q.done_step = int(d)
            self.log_unreached(i)

    def log_unreached(self, i: int) -> None:
        """Log the events of execution ``i`` scheduled at or after its last step (the run
        stopped ``settle`` after the phase reached its end) as not applied."""
        q, end = self.queries[i], int(self.step[i])
        for step, _, kind, _, _ in q.events[self.next_event[i]:]:
            q.applied.append(AppliedEvent(
                kind=kind, t=step * self.h, step=step, phase=float(self.sample[i]), sample=-1,
                ratio=1.0, ik_failures=0, qd_ref_jump=0.0, applied=False,
                note=f"execution ended before the event (last step {end})"))
        self.next_event[i] = len(q.events)

    def advance(self, rows: np.ndarray, ends: np.ndarray, free: bool) -> None:
        """Simulate the executions ``rows`` from their steps to ``ends`` (one rollout), keep
        their steps (free: up to the first tick whose error is above the threshold)."""
        sim, cfg, tick = self.sim, self.cfg, self.tick
        h = self.h
        start = self.step[rows]
        n = ends - start
        # A chunk end is a boundary when it is a tick, an event or the limit (a free chunk
        # may also end at FREE_STEPS, which is none).
        boundary_end = ((ends % tick == 0) | (ends == self.next_step[rows])
                        | (ends == self.limit[rows]))
        width = int(n.max())
        offset = np.arange(width + 1)
        s, rate, accel = ph.advance(ph.PhaseState(self.s[rows], self.rate[rows],
                                                  self.accel[rows]),
                                    self.target[rows], self.omega, h * offset)
        # The phase reaches its end: at the first boundary where s >= L (then `settle` more).
        at = start[:, None] + offset[None, :]
        inside = (offset[None, :] >= 1) & (offset[None, :] <= n[:, None])
        bound = inside & ((at % tick == 0) | ((offset[None, :] == n[:, None])
                                              & boundary_end[:, None]))
        reached = (bound & (s >= self.length[rows, None] - _PHASE_EPS)
                   & (self.done[rows] < 0)[:, None])
        has_end = reached.any(axis=1)
        k_end = np.argmax(reached, axis=1)
        new_limit = np.where(has_end, np.minimum(start + k_end + self.settle, self.limit[rows]),
                             self.limit[rows])
        n = np.minimum(n, new_limit - start)
        boundary_end |= start + n == new_limit
        width = int(n.max())
        s, rate, accel = s[:, :width + 1], rate[:, :width + 1], accel[:, :width + 1]
        at = at[:, :width + 1]
        sig, dsig, ddsig = ph.warp(s, self.T - 1, self.ease[rows, None])
        qr, dq, ddq = rf.evaluate_batch(self.breaks[rows], self.coef[rows],
                                        self.segments[rows], sig)
        ddq = ddq * (dsig * dsig)[..., None] + dq * ddsig[..., None]  # d/ds of S(sigma)
        dq = dq * dsig[..., None]
        qd_ref = dq * rate[..., None]
        qdd_ref = ddq * (rate * rate)[..., None] + dq * accel[..., None]
        for r, i in enumerate(rows):
            if self.pending_jump[i]:  # the velocity jump at the re-plans applied just now
                jump = float(np.max(np.abs(qd_ref[r, 0] - self.last_qd_ref[i])))
                q = self.queries[i]
                for e in self.pending_jump[i]:
                    q.applied[e] = q.applied[e]._replace(qd_ref_jump=jump)
                self.pending_jump[i] = []

        ctl = sim.control
        xfrc = ctl["xfrc"].start + 6 * sim.tcp_body
        eq = ctl["eq_active"].start + sim.hold_equality
        mocap = ctl["mocap_pos"].start + 3 * sim.hold_mocap
        control = np.zeros((len(rows), width, sim.control_size))
        # Step m: the position set-point is the reference at t_m (the position the PD term
        # compares it with), the velocity set-point the reference's velocity at t_{m+1}
        # (implicitfast integrates the damping at the step's end). A position set-point at
        # t_{m+1} would put the arm one step ahead of its reference (speed x timestep).
        control[:, :, ctl["ctrl"]] = qr[:, :-1] + (sim.kv / sim.kp) * qd_ref[:, 1:]
        control[:, :, xfrc:xfrc + 3] = self.force[rows, None, :]
        control[:, :, eq] = (self.holds[rows] > 0)[:, None]
        control[:, :, mocap:mocap + 3] = self.anchor[rows, None, :]
        states = np.empty((len(rows), width, sim.state_size))
        sensors = np.empty((len(rows), width, sim.model.nsensordata))
        self.pool.rollout([sim.model] * len(rows), self.datas, self.state[rows], control,
                          control_spec=CONTROL_SPEC, skip_checks=True, nstep=width,
                          state=states, sensordata=sensors)
        self.simulated += len(rows) * width
        # Sensor row m is the state before step m (time t_m, like the reference's row m).
        tcp_ref = self.fk(qr[:, :width].reshape(-1, sim.dof)).reshape(len(rows), width, 4, 4)
        err = np.linalg.norm(sensors[..., sim.sensors["tcp_pos"]] - tcp_ref[..., :3, 3], axis=-1)
        if free and cfg.phase_stop:
            # err[:, m] is the error seen at the boundary m + 1 (measured at t_m).
            ticks = (at[:, 1:] % tick == 0) & (offset[None, 1:width + 1] < n[:, None])
            over = ticks & (err > cfg.stop_free)
            cut = over.any(axis=1)
            n = np.where(cut, np.argmax(over, axis=1) + 1, n)
            boundary_end |= cut
        ended = has_end & (k_end <= n)
        self.done[rows[ended]] = start[ended] + k_end[ended]
        self.limit[rows[ended]] = new_limit[ended]
        r_ = np.arange(len(rows))
        last = n - 1
        self.state[rows] = states[r_, last]
        self.s[rows], self.rate[rows], self.accel[rows] = s[r_, n], rate[r_, n], accel[r_, n]
        self.sample[rows] = sig[r_, n]
        self.last_qd_ref[rows] = qd_ref[r_, n]
        self.error[rows] = err[r_, last]
        for r, i in enumerate(rows):
            m = n[r]
            self.pieces[i].append((sensors[r, :m], qr[r, :m], qd_ref[r, :m], qdd_ref[r, :m],
                                   sig[r, :m], tcp_ref[r, :m]))
        self.step[rows] = start + n
        self.retarget[rows] |= boundary_end
        if cfg.phase_stop:  # the arm's own phase, where g < 1 needs it
            far = boundary_end & (self.error[rows] > cfg.stop_free)
            if far.any():
                r = np.flatnonzero(far)
                tcp = sensors[r, last[r]][:, sim.sensors["tcp_pos"]]
                paths = np.stack([self.queries[i].plan[:, :3] for i in rows[r]])
                arm = ph.nearest_samples(paths, tcp, sig[r, last[r]], _RETREAT_WINDOW)
                self.arm_phase[rows[r]] = ph.unwarp(arm, self.T - 1, self.ease[rows[r]])
        self.active[rows] = self.step[rows] < self.limit[rows]

    def rows(self, i: int) -> tuple[np.ndarray, ...]:
        """Execution ``i``'s log rows: sensors, q_ref, qd_ref, qdd_ref, sigma, tcp_ref."""
        return tuple(np.concatenate(parts) for parts in zip(*self.pieces[i]))


_NEVER = np.iinfo(np.int64).max
_PHASE_EPS = 1e-9  # samples: the phase is at its end within rounding (nominally it gets there
# exactly at the duration, a tick)
_RETREAT_WINDOW = 25  # samples behind the phase searched for the arm's own phase


def _max_time(q: Query, settle: float) -> float:
    held = sum(ev.t1 - ev.t0 for _, _, kind, ev, _ in q.events if kind == "hold_start")
    return 2.0 * q.duration + held + settle + 1.0


def _inside(point: np.ndarray, spheres, dims) -> int | None:
    """Index of the first sphere containing ``point`` (in the dimensions ``dims``), or None."""
    c = np.asarray(spheres.centers, dtype=np.float64).reshape(-1, len(dims))
    r = np.asarray(spheres.radii, dtype=np.float64).reshape(-1)
    d = np.linalg.norm(point[list(dims)] - c, axis=1)
    hit = np.flatnonzero(d < r)
    return int(hit[0]) if hit.size else None


def run(sim: SimRobot, queries: list[Query], cfg: Settings) -> tuple[list[tuple], int]:
    """Simulate every query to its end (fills ``applied`` and ``done_step``); returns each
    query's log rows (see ``_Batch.rows``) and the env-steps simulated."""
    batch = _Batch(sim, queries, cfg)
    batch.run()
    return [batch.rows(i) for i in range(len(queries))], batch.simulated

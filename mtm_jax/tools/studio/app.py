"""The viser layer of ``mtm studio``: GUI, scene nodes and callbacks over :mod:`.scene`,
:mod:`.robot` and :mod:`.export` (which compute everything; this module only draws).

:class:`Studio` is also the server API that scripts and the browser tests drive:
``studio.update(goal=(x, y))`` changes the setup, re-solves and redraws (as a drag of the
goal handle does) and returns the :class:`~.scene.Scene`; ``studio.execute()`` runs the robot
view's execution; ``studio.snapshot()`` exports configs and a PNG.

Drags arrive faster than they are solved at large T: changes are merged and the latest one
is solved ("latest wins"), so the view never lags behind a queue of stale positions. The
latency shown in the page ("goal -> redrawn") is server-side: from the arrival of the
change to the last morph node sent to the browsers.
"""

from __future__ import annotations

import dataclasses
import threading
import time
import traceback
from collections import deque
from pathlib import Path

import numpy as np

from mtm_jax.tools.studio.robot import Board
from mtm_jax.tools.studio.scene import (BOUNDS_KINDS, Obstacle, Scene, Setup, compare,
                                        dmp_rollout, load_demo)

# Colours (RGB): the browser tests look for the demo's and the morph's.
DEMO_RGB = (0, 90, 255)
MORPH_RGB = (230, 20, 20)
NOMINAL_RGB = (240, 150, 150)
DMP_RGB = (0, 160, 60)
BOUNDS_RGB = (150, 150, 150)
PIN_RGB = (255, 140, 0)
OBSTACLE_RGB = (130, 50, 180)
ARM_RGB = (110, 110, 120)
TCP_RGB = (20, 20, 20)

_SAMPLES = (100, 200, 500, 1000)
_EVENTS = ("hold the TCP 0.3 s", "push the TCP 5 N along x for 0.2 s",
           "goal move (the morph view's moved goal)", "obstacles appear")


def _polyline(p: np.ndarray) -> np.ndarray:
    """``(N, 3)`` points as ``(N - 1, 2, 3)`` segments."""
    return np.stack([p[:-1], p[1:]], axis=1)


def _circle(center, radius, n: int = 48) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return np.asarray(center)[None, :2] + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


class Studio:
    """The interactive web view (``mtm studio``).

    Args:
        host: address to serve on (default ``127.0.0.1``: this machine only).
        port: TCP port (``0``: a free one, see :attr:`port`).
        robot: ``katana``, ``ur5e`` or a URDF path (the robot view's arm).
        setup: the initial :class:`~.scene.Setup` (default: GShape, demo 0, T = 200, a band).
        board: the robot view's :class:`~.robot.Board`.
        snapshot_dir: where snapshots are written.
    """

    def __init__(self, *, host: str = "127.0.0.1", port: int = 8080, robot: str = "katana",
                 setup: Setup | None = None, board: Board | None = None,
                 snapshot_dir: str | Path = "studio_snapshots"):
        import viser

        self.setup = setup or Setup()
        self.board = board or Board()
        self.robot_name = str(robot)
        self.snapshot_dir = Path(snapshot_dir)
        self.server = viser.ViserServer(host=host, port=port, label="mtm studio",
                                        verbose=False)
        self.scene: Scene | None = None
        self.dmp: np.ndarray | None = None
        self.metrics: dict = {}
        self.latency_ms = float("nan")
        self.latencies: deque = deque(maxlen=100)
        self.playback = None
        self.last_snapshot: dict = {}
        self._sim = None
        self._busy = threading.Lock()
        self._pending_lock = threading.Lock()
        self._pending: dict = {}
        self._t_first: float | None = None
        self._obstacle_handles: list = []
        self._sent: dict = {}  # node name -> what was last sent (unchanged nodes are skipped)
        self._executing = False
        self._frame = 0
        self._view = "Morph"
        self._build_gui()
        self.update()  # the first solve compiles (seconds); not a latency to report
        self.latencies.clear()
        self.update()
        self.server.initial_camera.position = (0.0, 0.0, 2.4)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.server.initial_camera.up = (0.0, 1.0, 0.0)
        self.server.on_client_connect(self._camera_for)  # a new page sees the current view
        self._player = threading.Thread(target=self._play_loop, daemon=True)
        self._stop = threading.Event()
        self._player.start()

    # ------------------------------------------------------------------ server API

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}/"

    def update(self, **changes) -> Scene:
        """Apply ``changes`` (fields of :class:`~.scene.Setup`) to the setup, re-solve and
        redraw; returns the new :class:`~.scene.Scene` (``message`` set for bad input)."""
        t0 = time.perf_counter()
        with self._busy:
            self._apply(changes, t0, source="api")
        self._drain()
        return self.scene

    def execute(self):
        """Run the robot view's execution (MuJoCo) and load its playback; returns the
        :class:`~.robot.Playback`, or None with the reason in the page."""
        from mtm_jax.tools.studio.robot import playback, run_execution

        self._executing = True
        self.gui_execute.disabled = True
        self._robot_status("Executing in MuJoCo (the first run compiles the IK: up to a "
                           "minute)...")
        try:
            if self._sim is None:
                import kinematics
                from mtm_jax.execution import build_model

                self._sim = build_model(kinematics.load_robot(self.robot_name))
            t0 = time.perf_counter()
            log, req = run_execution(self._sim, self.setup, self._board_from_gui())
            pb = playback(self._sim, log)
            self.playback, self._request_info = pb, req
            self._frame = 0
            self._draw_robot_static(req)
            self.gui_time.max = float(pb.t[-1])
            self.gui_time.value = 0.0
            self._draw_frame(0)
            m = pb.metrics
            self._robot_status(
                f"**{pb.status.split(':')[0]}** ({time.perf_counter() - t0:.1f} s): goal error "
                f"{1e3 * m['goal_error']:.3f} mm, max tracking error "
                f"{1e3 * m['max_tracking_error']:.2f} mm, "
                f"{len(log.events)} event(s) applied" + (f"; the exported config leaves out "
                                                         f"{req.note}" if req.note else ""))
            self._show_view("Robot")
            return pb
        except (ValueError, TypeError, ImportError) as exc:
            self._robot_status(f"**Not executed:** {exc}")
            return None
        except Exception as exc:  # noqa: BLE001 - the page says what happened
            traceback.print_exc()
            self._robot_status(f"**Execution failed:** {type(exc).__name__}: {exc}")
            return None
        finally:
            self._executing = False
            self.gui_execute.disabled = False

    def snapshot(self, name: str | None = None) -> dict:
        """Write the snapshot's configs and PNG (:func:`.export.write_snapshot`)."""
        from mtm_jax.tools.studio.export import write_snapshot

        name = name or self.gui_name.value.strip() or "studio"
        try:
            paths = write_snapshot(self.setup, self.scene, self._board_from_gui(),
                                   self.robot_name, self.snapshot_dir, name, self.dmp)
        except (ValueError, OSError) as exc:
            self.gui_snapshot_md.content = f"**Not exported:** {exc}"
            return {}
        self.last_snapshot = paths
        self.gui_snapshot_md.content = "Written:\n\n" + "\n".join(
            f"- `{p}`" + (f" (`mtm {k} {p}`)" if k != "png" else "") for k, p in paths.items())
        return paths

    def close(self) -> None:
        self._stop.set()
        self.server.stop()

    # ------------------------------------------------------------------ GUI

    def _build_gui(self) -> None:
        from mtm_jax.data import lasa_shapes

        gui, s = self.server.gui, self.setup
        gui.configure_theme(control_width="large")
        self.gui_view = gui.add_button_group("View", ("Morph", "Robot"))
        self.gui_view.on_click(lambda e: self._show_view(e.target.value))
        gui.add_markdown("<span style='color:#005aff'>&#9473; demo</span> "
                         "<span style='color:#e61414'>&#9473; morph</span> "
                         "<span style='color:#f09696'>&#9473; before the goal move</span> "
                         "<span style='color:#00a03c'>&#9473; DMP</span> "
                         "<span style='color:#969696'>&#9633; bounds</span> "
                         "<span style='color:#ff8c00'>&#9679; pins</span> "
                         "<span style='color:#8232b4'>&#9679; obstacles</span>")
        self.gui_status = gui.add_markdown("")
        tabs = gui.add_tab_group()

        with tabs.add_tab("Morph"):
            self.gui_shape = gui.add_dropdown("LASA shape", tuple(lasa_shapes()),
                                              initial_value=s.shape)
            self.gui_demo = gui.add_slider("Demo", 0, 6, 1, s.demo_index)
            self.gui_samples = gui.add_dropdown("Samples T", tuple(str(t) for t in _SAMPLES),
                                                initial_value=str(s.samples))
            self.gui_upload = gui.add_upload_button("Load a demo file (.npy/.csv)")
            self.gui_bounds = gui.add_dropdown("Bounds", BOUNDS_KINDS, initial_value=s.bounds)
            self.gui_band = gui.add_slider("Band width (x chord deviation)", 0.0, 1.5, 0.01,
                                           s.band_width)
            self.gui_box_lo = gui.add_vector2("Box lower", s.box_lower, step=0.5)
            self.gui_box_hi = gui.add_vector2("Box upper", s.box_upper, step=0.5)
            self.gui_add_obstacle = gui.add_button("Add obstacle")
            self.gui_obstacle = gui.add_dropdown("Obstacle", ("none",))
            self.gui_radius = gui.add_slider("Obstacle radius", 0.2, 20.0, 0.1, 3.0)
            self.gui_remove_obstacle = gui.add_button("Remove obstacle")
            self.gui_move = gui.add_checkbox("Goal moves mid-motion", s.goal_move)
            self.gui_move_at = gui.add_slider("Goal moves at (fraction of T)", 0.05, 0.9, 0.01,
                                              s.move_at)
            self.gui_reset = gui.add_button("Reset start and goal")
        with tabs.add_tab("Dilemma"):
            self.gui_dmp_show = gui.add_checkbox("Show the DMP", s.dmp.show)
            self.gui_tau = gui.add_slider("tau (x the demo's duration)", 0.25, 3.0, 0.05,
                                          s.dmp.tau_factor)
            self.gui_alpha = gui.add_slider("alpha_s", 0.5, 20.0, 0.05, round(s.dmp.alpha_s, 2))
            self.gui_scaling = gui.add_checkbox("Goal scaling (g - y0)", s.dmp.scaling == "goal")
            self.gui_metrics = gui.add_markdown("")
        with tabs.add_tab("Robot"):
            b = self.board
            gui.add_markdown(f"Arm: **{self.robot_name}**; the morph view's scene on a board "
                             "(Algorithm 4, MuJoCo).")
            self.gui_size = gui.add_number("Letter size (m)", b.size, min=0.01, max=1.0,
                                           step=0.005)
            self.gui_center = gui.add_vector2("Letter centre (m)", b.center, step=0.01)
            self.gui_z = gui.add_number("Board height (m)", b.board_z, step=0.01)
            self.gui_duration = gui.add_number("Duration (s)", b.duration, min=0.5, max=30.0,
                                               step=0.5)
            self.gui_holds = gui.add_text("Holds (t0-t1, ... s)", "")
            self.gui_pushes = gui.add_text("Pushes (t0-t1:fx,fy,fz; ...)", "")
            self.gui_appear = gui.add_number("Obstacles appear at (s; 0: known at start)", 0.0,
                                             min=0.0, max=30.0, step=0.1)
            self.gui_execute = gui.add_button("Execute")
            self.gui_robot_md = gui.add_markdown("Press Execute to run the plan in MuJoCo.")
            self.gui_play = gui.add_checkbox("Play", False)
            self.gui_time = gui.add_slider("Time (s)", 0.0, b.duration, 0.01, 0.0)
            self.gui_event = gui.add_dropdown("Event at the playback time", _EVENTS,
                                              initial_value=_EVENTS[0])
            self.gui_event_here = gui.add_button("Add it and re-execute")
            self.gui_frame_md = gui.add_markdown("")
        with tabs.add_tab("Snapshot"):
            self.gui_name = gui.add_text("Name", "studio")
            self.gui_export = gui.add_button("Export configs and PNG")
            self.gui_snapshot_md = gui.add_markdown("")

        def on(handle, **make):
            handle.on_update(lambda e: self._request(time.perf_counter(), **{
                k: f(e.target.value) for k, f in make.items()}))

        on(self.gui_shape, shape=str, demo_file=lambda v: None, start=lambda v: None,
           goal=lambda v: None, moved_goal=lambda v: None, obstacles=lambda v: ())
        on(self.gui_demo, demo_index=int, start=lambda v: None, goal=lambda v: None,
           moved_goal=lambda v: None)
        on(self.gui_samples, samples=int)
        on(self.gui_bounds, bounds=str)
        on(self.gui_band, band_width=float)
        on(self.gui_box_lo, box_lower=lambda v: tuple(float(a) for a in v))
        on(self.gui_box_hi, box_upper=lambda v: tuple(float(a) for a in v))
        on(self.gui_move, goal_move=bool)
        on(self.gui_move_at, move_at=float)
        self.gui_upload.on_upload(self._on_upload)
        self.gui_reset.on_click(lambda e: self._request(time.perf_counter(), start=None,
                                                        goal=None, moved_goal=None))
        self.gui_add_obstacle.on_click(lambda e: self._add_obstacle())
        self.gui_remove_obstacle.on_click(lambda e: self._remove_obstacle())
        self.gui_radius.on_update(lambda e: self._resize_obstacle(float(e.target.value)))
        self.gui_obstacle.on_update(lambda e: self._select_obstacle())

        def on_dmp(handle, key, f):
            handle.on_update(lambda e: self._request(time.perf_counter(), dmp=dataclasses.replace(
                self.setup.dmp, **{key: f(e.target.value)})))

        on_dmp(self.gui_dmp_show, "show", bool)
        on_dmp(self.gui_tau, "tau_factor", float)
        on_dmp(self.gui_alpha, "alpha_s", float)
        on_dmp(self.gui_scaling, "scaling", lambda v: "goal" if v else "none")
        self.gui_execute.on_click(lambda e: threading.Thread(target=self.execute,
                                                             daemon=True).start())
        self.gui_time.on_update(lambda e: self._seek(float(e.target.value)))
        self.gui_event_here.on_click(lambda e: self._event_here(self.gui_event.value))
        self.gui_export.on_click(lambda e: self._export(e.client))

        scene = self.server.scene
        self._morph_root = scene.add_frame("/morph", show_axes=False)
        self._robot_root = scene.add_frame("/robot", show_axes=False, visible=False)
        self.h_start = scene.add_transform_controls("/morph/start", scale=0.12,
                                                    disable_rotations=True,
                                                    active_axes=(True, True, False))
        self.h_goal = scene.add_transform_controls("/morph/goal", scale=0.12,
                                                   disable_rotations=True,
                                                   active_axes=(True, True, False))
        self.h_moved = scene.add_transform_controls("/morph/moved_goal", scale=0.12,
                                                    disable_rotations=True,
                                                    active_axes=(True, True, False),
                                                    visible=False)
        for key, h in (("start", self.h_start), ("goal", self.h_goal),
                       ("moved_goal", self.h_moved)):
            h.on_update(lambda e, key=key: self._request(time.perf_counter(), source=key, **{
                key: self._from_world(e.target.position)}))

    # ------------------------------------------------------------------ updates

    def _request(self, t_event: float, source: str = "gui", **changes) -> None:
        """A change from the GUI: merged into the pending ones; solved now unless a solve
        is running (which then picks it up: the latest position wins)."""
        with self._pending_lock:
            self._pending.update(changes)
            self._pending_source = source
            if self._t_first is None:
                self._t_first = t_event
        self._drain()

    def _drain(self) -> None:
        while True:
            if not self._busy.acquire(blocking=False):
                return
            try:
                with self._pending_lock:
                    changes, t0 = self._pending, self._t_first
                    source = getattr(self, "_pending_source", "gui")
                    self._pending, self._t_first = {}, None
                if changes:
                    self._apply(changes, t0, source)
            finally:
                self._busy.release()
            with self._pending_lock:
                if not self._pending:
                    return

    def _apply(self, changes: dict, t0: float, source: str) -> None:
        from mtm_jax.tools.studio.scene import solve

        new = self.setup.replace(**changes)
        demo_changed = (new.shape, new.demo_index, new.samples, new.demo_file) != (
            self.setup.shape, self.setup.demo_index, self.setup.samples, self.setup.demo_file)
        self.setup = new
        try:
            demo = load_demo(new)
        except (ValueError, OSError) as exc:
            self._status(f"**Input refused:** {exc}")
            return
        self._set_frame(demo.x, reset=demo_changed or self.scene is None)
        try:
            scene = solve(new)
        except Exception as exc:  # noqa: BLE001 - a bug, not bad input: say so in the page
            traceback.print_exc()
            self._status(f"**Solve failed** (a bug: please report it): {type(exc).__name__}: "
                         f"{exc}")
            return
        self.scene = scene
        self._draw_morph(scene, source)
        self.latency_ms = 1e3 * (time.perf_counter() - t0)
        self.latencies.append(self.latency_ms)
        t1 = time.perf_counter()
        self._draw_dmp(new, demo, scene)
        self._status_of(scene, 1e3 * (time.perf_counter() - t1))

    def _status(self, text: str) -> None:
        self.gui_status.content = text

    def _status_of(self, scene: Scene, dmp_ms: float) -> None:
        if scene.message is not None:
            self._status(f"**Input refused:** {scene.message}")
            return
        cert = ("**certified** optimum" if scene.certified else
                f"**NOT certified**: {scene.status}")
        med = float(np.median(self.latencies)) if self.latencies else float("nan")
        move = f"; goal moved at sample {scene.switch}" if scene.switch >= 0 else ""
        self._status(
            f"{load_demo(self.setup).label}: {cert}, J = {scene.cost:.4g}, "
            f"{len(scene.pins)} pins, {scene.iterations} face solves{move}  \n"
            f"change -> redrawn: **{self.latency_ms:.1f} ms** server-side (solve "
            f"{scene.solve_ms:.1f} ms; median of the last {len(self.latencies)}: {med:.1f} ms)"
            f"; DMP and metrics {dmp_ms:.0f} ms after")

    # ------------------------------------------------------------------ morph view drawing

    def _set_frame(self, demo: np.ndarray, reset: bool) -> None:
        """World coordinates of the morph view: ``(p - centre) / extent`` (the demo spans
        about 1 unit whatever its units)."""
        if reset or not hasattr(self, "_center"):
            self._center = 0.5 * (demo.min(0) + demo.max(0))
            self._extent = float(np.ptp(demo, 0).max()) or 1.0

    def _to_world(self, p, z: float = 0.0) -> np.ndarray:
        p = (np.asarray(p, np.float64) - self._center) / self._extent
        return np.concatenate([p, np.full(p.shape[:-1] + (1,), z)], axis=-1)

    def _from_world(self, w) -> tuple[float, float]:
        p = np.asarray(w, np.float64)[:2] * self._extent + self._center
        return (float(p[0]), float(p[1]))

    def _line(self, name: str, p: np.ndarray | None, rgb, px: float, z: float = 0.0) -> None:
        """A polyline ``p`` ``(N, 2)`` (demo units) as the node ``name``; hidden when None."""
        if p is None or len(p) < 2:
            if self._sent.get(name) is not None:
                self.server.scene.add_line_segments(name, np.zeros((1, 2, 3)), rgb,
                                                    visible=False)
            self._sent[name] = None
            return
        key = (np.asarray(p).tobytes(), self._extent, tuple(self._center))
        if self._sent.get(name) == key:  # unchanged (the demo, mostly): nothing to send
            return
        self._sent[name] = key
        self.server.scene.add_line_segments(name, _polyline(self._to_world(p, z)), rgb,
                                            thickness=px, thickness_units="screen")

    def _draw_morph(self, sc: Scene, source: str) -> None:
        scene = self.server.scene
        self._line("/morph/demo", sc.demo, DEMO_RGB, 7.0, z=-0.002)
        self._line("/morph/nominal", sc.nominal, NOMINAL_RGB, 2.0, z=-0.001)
        self._line("/morph/morph", sc.morph, MORPH_RGB, 4.0, z=0.0)
        self._draw_bounds(sc)
        pins = self._to_world(sc.pins, 0.001) if len(sc.pins) else np.zeros((1, 3))
        scene.add_point_cloud("/morph/pins", pins, PIN_RGB, point_size=0.012,
                              point_shape="circle", visible=bool(len(sc.pins)))
        for i, (cx, cy, r) in enumerate(sc.obstacles):
            ring = self._to_world(_circle((cx, cy), r), 0.0005)
            centre = self._to_world(np.array([cx, cy]), 0.0005)
            verts = np.vstack([centre, ring[:-1]])
            n = ring.shape[0] - 1
            faces = np.array([[0, 1 + k, 1 + (k + 1) % n] for k in range(n)])
            scene.add_mesh_simple(f"/morph/obstacles/{i}", verts, faces, color=OBSTACLE_RGB,
                                  opacity=0.35, side="double")
        for i in range(len(sc.obstacles), getattr(self, "_n_drawn_obstacles", 0)):
            scene.add_mesh_simple(f"/morph/obstacles/{i}", np.zeros((3, 3)),
                                  np.array([[0, 1, 2]]), visible=False)
        self._n_drawn_obstacles = len(sc.obstacles)
        # Handles follow the setup unless the change came from dragging that handle.
        for key, h, p in (("start", self.h_start, sc.start), ("goal", self.h_goal, sc.goal)):
            if source != key:
                h.position = self._to_world(p, 0.0)
        self.h_moved.visible = self.setup.goal_move
        if self.setup.goal_move and source != "moved_goal" and sc.moved_goal is not None:
            self.h_moved.position = self._to_world(sc.moved_goal, 0.0)
        self._sync_obstacle_handles(source)

    def _draw_bounds(self, sc: Scene) -> None:
        scene = self.server.scene
        if sc.lower is None:
            if self._sent.get("/morph/bounds") is not None:
                scene.add_line_segments("/morph/bounds", np.zeros((1, 2, 3)), BOUNDS_RGB,
                                        visible=False)
            self._sent["/morph/bounds"] = None
            return
        key = (sc.lower.tobytes(), sc.upper.tobytes(), self._extent, tuple(self._center))
        if self._sent.get("/morph/bounds") == key:
            return
        self._sent["/morph/bounds"] = key
        t = sc.lower.shape[0]
        span = np.ptp(sc.demo, 0).max()
        lo = np.maximum(sc.lower, sc.demo.min(0) - 2 * span)
        hi = np.minimum(sc.upper, sc.demo.max(0) + 2 * span)
        rows = np.unique(np.r_[np.arange(0, t, max(t // 12, 1)), t - 1])
        segs = []
        for k in rows:
            (x0, y0), (x1, y1) = lo[k], hi[k]
            c = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
            segs.append(_polyline(self._to_world(c, -0.003)))
        scene.add_line_segments("/morph/bounds", np.concatenate(segs), BOUNDS_RGB,
                                thickness=1.0, thickness_units="screen")

    def _draw_dmp(self, setup: Setup, demo, sc: Scene) -> None:
        curves = {} if sc.morph is None else {"MTM": sc.morph}
        self.dmp = None
        note = ""
        if setup.dmp.show and sc.message is None:
            try:
                self.dmp = dmp_rollout(setup, demo, sc.start, sc.goal)
                curves["DMP"] = self.dmp
            except ValueError as exc:
                note = f"\n\nDMP not drawn: {exc}"
        self._line("/morph/dmp", self.dmp, DMP_RGB, 2.5, z=-0.0015)
        if not curves:
            self.gui_metrics.content = "Nothing to compare." + note
            return
        self.metrics = compare(demo, sc.start, sc.goal, curves)
        head = "| | " + " | ".join(curves) + " |\n|---|" + "---|" * len(curves) + "\n"
        rows = [("goal error", "goal_error", "{:.3g}"), ("final speed /s", "final_speed",
                                                         "{:.3g}"),
                ("J vs demo", "pattern_cost", "{:.3g}"), ("shape error area", "sea", "{:.3g}")]
        body = "".join(f"| {label} | " + " | ".join(fmt.format(self.metrics[c][k])
                                                      for c in curves) + " |\n"
                       for label, k, fmt in rows)
        self.gui_metrics.content = (head + body + "\nGoal error to the goal asked for (the "
                                    "goal before any mid-motion move); shape error area of "
                                    "the shapes scaled to a unit start-goal segment." + note)

    # ------------------------------------------------------------------ obstacles

    def _add_obstacle(self) -> None:
        sc = self.scene
        demo = load_demo(self.setup).x
        path = sc.morph if sc is not None and sc.morph is not None else demo
        r = 0.08 * float(np.ptp(demo, 0).max())
        c = path[len(path) // 2]
        obstacles = self.setup.obstacles + (Obstacle((float(c[0]), float(c[1])), r),)
        self._request(time.perf_counter(), obstacles=obstacles)
        self.gui_obstacle.options = tuple(str(i) for i in range(len(obstacles)))
        self.gui_obstacle.value = str(len(obstacles) - 1)

    def _selected(self) -> int | None:
        v = self.gui_obstacle.value
        return int(v) if v.isdigit() and int(v) < len(self.setup.obstacles) else None

    def _select_obstacle(self) -> None:
        i = self._selected()
        if i is not None:
            self.gui_radius.value = float(np.clip(self.setup.obstacles[i].radius, 0.2, 20.0))

    def _resize_obstacle(self, r: float) -> None:
        i = self._selected()
        if i is None or self.setup.obstacles[i].radius == r:
            return
        obs = list(self.setup.obstacles)
        obs[i] = Obstacle(obs[i].center, r)
        self._request(time.perf_counter(), obstacles=tuple(obs))

    def _remove_obstacle(self) -> None:
        i = self._selected()
        if i is None:
            return
        obs = self.setup.obstacles[:i] + self.setup.obstacles[i + 1:]
        self.gui_obstacle.options = tuple(str(k) for k in range(len(obs))) or ("none",)
        self._request(time.perf_counter(), obstacles=obs)

    def _sync_obstacle_handles(self, source: str) -> None:
        scene = self.server.scene
        obs = self.setup.obstacles
        options = tuple(str(i) for i in range(len(obs))) or ("none",)
        if tuple(self.gui_obstacle.options) != options:  # obstacles set through the API
            self.gui_obstacle.options = options
        while len(self._obstacle_handles) < len(obs):
            i = len(self._obstacle_handles)
            h = scene.add_transform_controls(f"/morph/obstacle_handles/{i}", scale=0.08,
                                             disable_rotations=True,
                                             active_axes=(True, True, False))
            h.on_update(lambda e, i=i: self._move_obstacle(i, e.target.position))
            self._obstacle_handles.append(h)
        for i, h in enumerate(self._obstacle_handles):
            h.visible = i < len(obs)
            if i < len(obs) and source != f"obstacle{i}":
                h.position = self._to_world(np.array(obs[i].center), 0.0)

    def _move_obstacle(self, i: int, world) -> None:
        obs = list(self.setup.obstacles)
        if i >= len(obs):
            return
        obs[i] = Obstacle(self._from_world(world), obs[i].radius)
        self._request(time.perf_counter(), source=f"obstacle{i}", obstacles=tuple(obs))

    def _on_upload(self, event) -> None:
        import tempfile

        f = event.target.value
        suffix = Path(f.name).suffix.lower()
        if suffix not in (".npy", ".npz", ".csv"):
            self._status(f"**Input refused:** {f.name}: expected a .npy, .npz or .csv demo")
            return
        folder = Path(tempfile.mkdtemp(prefix="mtm-studio-"))
        path = folder / Path(f.name).name
        path.write_bytes(f.content)
        self._request(time.perf_counter(), demo_file=str(path), start=None, goal=None,
                      moved_goal=None, obstacles=())

    # ------------------------------------------------------------------ views

    def _show_view(self, view: str) -> None:
        self._view = view
        self._morph_root.visible = view == "Morph"
        self._robot_root.visible = view == "Robot"
        for client in self.server.get_clients().values():
            self._camera_for(client)

    def _camera_for(self, client) -> None:
        if self._view == "Morph":
            client.camera.up_direction = (0.0, 1.0, 0.0)
            client.camera.position = (0.0, 0.0, 2.4)
            client.camera.look_at = (0.0, 0.0, 0.0)
        else:
            b = self._board_from_gui()
            target = np.array([b.center[0], b.center[1], b.board_z])
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = tuple(target + np.array([0.25, -0.55, 0.45]))
            client.camera.look_at = tuple(target + np.array([-0.05, 0.0, 0.08]))

    # ------------------------------------------------------------------ robot view

    def _robot_status(self, text: str) -> None:
        self.gui_robot_md.content = text

    def _board_from_gui(self) -> Board:
        def spans(text, n):
            out = []
            for item in filter(None, (p.strip() for p in text.replace(";", ",").split(","))
                               if n == 2 else filter(None, (p.strip() for p in text.split(";")))):
                if n == 2:
                    a, b = item.split("-")
                    out.append((float(a), float(b)))
                else:
                    times, force = item.split(":")
                    a, b = times.split("-")
                    out.append((float(a), float(b), *(float(v) for v in force.split(","))))
            return tuple(out)

        try:
            holds = spans(self.gui_holds.value, 2)
            pushes = spans(self.gui_pushes.value, 5)
        except ValueError as exc:
            raise ValueError("holds / pushes: expected 't0-t1, ...' and 't0-t1:fx,fy,fz; ...' "
                             f"(seconds, newtons), got {self.gui_holds.value!r} / "
                             f"{self.gui_pushes.value!r}") from exc
        return Board(size=float(self.gui_size.value),
                     center=tuple(float(v) for v in self.gui_center.value),
                     board_z=float(self.gui_z.value), duration=float(self.gui_duration.value),
                     holds=holds, pushes=pushes,
                     obstacles_appear=float(self.gui_appear.value) or None)

    def _draw_robot_static(self, req) -> None:
        from mtm_jax.tools.studio.robot import board_map

        scene, b, pb = self.server.scene, self._board_from_gui(), self.playback
        _, to_board = board_map(self.setup, b)
        letter = to_board(load_demo(self.setup).x)
        z = b.board_z
        lo, hi = letter.min(0) - 0.04, letter.max(0) + 0.04
        scene.add_box("/robot/board", (235, 225, 200), (*(hi - lo), 0.004),
                      position=(*(0.5 * (lo + hi)), z - 0.003))
        scene.add_line_segments("/robot/demo", _polyline(np.c_[letter, np.full(len(letter),
                                                                               z + 0.001)]),
                                DEMO_RGB, thickness=3.0, thickness_units="screen")
        scene.add_line_segments("/robot/plan", _polyline(pb.plan), MORPH_RGB, thickness=3.0,
                                thickness_units="screen")
        for i, (c, r) in enumerate(zip(req.centers, req.radii)):
            ring = _circle(c, r)
            scene.add_line_segments(f"/robot/obstacles/{i}", _polyline(
                np.c_[ring, np.full(len(ring), z + 0.002)]), OBSTACLE_RGB, thickness=3.0,
                thickness_units="screen")
        scene.add_frame("/robot/base", axes_length=0.05, axes_radius=0.003)

    def _draw_frame(self, i: int) -> None:
        pb = self.playback
        if pb is None:
            return
        i = int(np.clip(i, 0, len(pb.t) - 1))
        self._frame = i
        scene = self.server.scene
        scene.add_line_segments("/robot/arm", pb.links[i], ARM_RGB, thickness=0.025,
                                thickness_units="world")
        scene.add_point_cloud("/robot/joints", pb.joints[i], (40, 40, 50), point_size=0.03,
                              point_shape="circle")
        if i >= 1:
            trace = pb.tcp[: i + 1] + np.array([0.0, 0.0, 0.002])  # above the plan
            scene.add_line_segments("/robot/tcp_trace", _polyline(trace), TCP_RGB,
                                    thickness=3.0, thickness_units="screen")
        self.gui_frame_md.content = (f"t = {pb.t[i]:.2f} s: tracking error "
                                     f"{1e3 * pb.tracking_error[i]:.2f} mm (max "
                                     f"{1e3 * pb.tracking_error.max():.2f} mm)")

    def _seek(self, t: float) -> None:
        if self.playback is not None and not self.gui_play.value:
            self._draw_frame(int(np.searchsorted(self.playback.t, t)))

    def _play_loop(self) -> None:
        while not self._stop.wait(1.0 / 30.0):
            pb = self.playback
            if pb is None or not self.gui_play.value or self._executing:
                continue
            i = self._frame + 1
            if i >= len(pb.t):
                i = 0
            self._draw_frame(i)
            self.gui_time.value = float(pb.t[i])

    def _event_here(self, kind: str) -> None:
        """Add the event ``kind`` (one of ``_EVENTS``) at the playback time, re-execute."""
        if self.playback is None:
            self._robot_status("Execute first: the event is placed at the playback time.")
            return
        t = float(self.playback.t[self._frame])
        end = min(t + (0.3 if kind.startswith("hold") else 0.2), float(self.gui_duration.value))
        if kind.startswith("hold"):
            self.gui_holds.value = ", ".join(filter(None, [self.gui_holds.value.strip(),
                                                           f"{t:.2f}-{end:.2f}"]))
        elif kind.startswith("push"):
            self.gui_pushes.value = "; ".join(filter(None, [self.gui_pushes.value.strip(),
                                                            f"{t:.2f}-{end:.2f}:5,0,0"]))
        elif kind.startswith("goal"):
            sc = self.scene
            moved = self.setup.moved_goal
            if moved is None or not self.setup.goal_move:
                moved = tuple(float(v) for v in sc.goal + 0.1 * self._extent)
            self.gui_move.value = True
            self.gui_move_at.value = float(np.clip(t / float(self.gui_duration.value), 0.05,
                                                   0.9))
            self.update(goal_move=True, move_at=self.gui_move_at.value, moved_goal=moved)
        else:
            self.gui_appear.value = round(t, 2)
        threading.Thread(target=self.execute, daemon=True).start()

    # ------------------------------------------------------------------ snapshots

    def _export(self, client) -> None:
        paths = self.snapshot()
        if client is not None and "png" in paths:
            client.send_file_download(Path(paths["png"]).name, Path(paths["png"]).read_bytes())


def serve(*, host: str = "127.0.0.1", port: int = 8080, robot: str = "katana",
          config: str | None = None) -> None:
    """Start the studio and serve until Ctrl-C (``mtm studio``)."""
    from mtm_jax.tools.studio.config import setup_from_config

    setup, board = setup_from_config(config) if config else (None, None)
    print("mtm studio: compiling the solver for the first scene...", flush=True)
    studio = Studio(host=host, port=port, robot=robot, setup=setup, board=board)
    print(f"mtm studio: open {studio.url} (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        studio.close()


__all__ = ["Studio", "serve"]

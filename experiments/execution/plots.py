"""The execution experiments' figures, from a run's arrays (:func:`.compute.log_arrays`):
``<run>_path.png`` (3-D TCP path against plan and demo), ``<run>_joints.png`` (joint
tracking), ``<run>_speed.png`` (TCP speed with the events marked), and ``<run>_render.png``
(MuJoCo's offscreen renderer, where it works)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from mtm_jax.tools.report import pyplot, save_figure
from mtm_jax.tools.store import write_bytes


def figures(folder: Path, name: str, r: dict, rec: dict, demo_x: np.ndarray) -> list[str]:
    """The three plots of run ``name`` into ``folder``; returns their file names.

    Args:
        r: the run's arrays; rec: its record (metrics, events); demo_x: ``(T, 6)`` the demo
            in task space.
    """
    plt = pyplot()
    m = rec["metrics"]
    files = []
    fig = plt.figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*demo_x[:, :3].T, color="0.6", lw=1, label="demo")
    ax.plot(*r["plan_initial"][:, :3].T, "b--", lw=1, label="plan (initial)")
    if np.any(r["plan"] != r["plan_initial"]):
        ax.plot(*r["plan"][:, :3].T, "g--", lw=1, label="plan (as executed)")
    ax.plot(*r["tcp"].T, "r", lw=1.5, label="TCP (simulated)")
    if "centers" in r:
        th = np.linspace(0, 2 * np.pi, 60)
        for c, rad in zip(r["centers"], r["radii"]):
            ax.plot(c[0] + rad * np.cos(th), c[1] + rad * np.sin(th),
                    np.full_like(th, r["plan"][0, 2]), "k", lw=1)
    pts = np.concatenate([r["tcp"], r["plan"][:, :3], demo_x[:, :3]])
    mid, half = (pts.max(0) + pts.min(0)) / 2, np.max(np.ptp(pts, axis=0)) / 2 + 0.005
    ax.set_xlim(mid[0] - half, mid[0] + half)  # equal scales: a flat letter looks flat
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{name}: goal error {1e3 * m['goal_error']:.4f} mm")
    ax.legend(fontsize=7)
    files.append(save_figure(fig, folder / f"{name}_path.png", dpi=120, tight=True).name)

    q, q_ref, t = r["q"], r["q_ref"], r["t"]
    fig, axes = plt.subplots(q.shape[1], 1, figsize=(7, 1.4 * q.shape[1]), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, q_ref[:, j], "b", lw=1, label="reference")
        ax.plot(t, q[:, j], "r--", lw=1, label="simulated")
        ax.set_ylabel(f"q{j + 1} [rad]", fontsize=8)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{name}: joint tracking (max TCP error "
                      f"{1e3 * m['max_tracking_error']:.3f} mm)")
    files.append(save_figure(fig, folder / f"{name}_joints.png", dpi=120, tight=True).name)

    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t, np.linalg.norm(r["tcp_vel"], axis=1), "r", lw=1, label="TCP speed")
    ref_v = np.gradient(r["tcp_ref"], t, axis=0)
    ax.plot(t, np.linalg.norm(ref_v, axis=1), "b--", lw=1, label="reference")
    for e in rec["events"]:
        ax.axvline(e["t"], color="k", lw=0.8, ls=":")
        ax.text(e["t"], ax.get_ylim()[1] * 0.95, e["kind"], rotation=90, fontsize=7, va="top")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("m/s")
    ax.legend(fontsize=7)
    files.append(save_figure(fig, folder / f"{name}_speed.png", dpi=120, tight=True).name)
    return files


def render(path: Path, sim, r: dict) -> str | None:
    """A frame at the end of the motion with the TCP trace drawn in, written to ``path``;
    None if written, else why not (offscreen rendering does not work here)."""
    import mujoco

    try:
        renderer = mujoco.Renderer(sim.model, 480, 640)
    except Exception as exc:  # noqa: BLE001 - any GL failure means: no offscreen rendering
        return (f"offscreen rendering does not work here ({type(exc).__name__}: {exc}); set "
                "MUJOCO_GL=egl or MUJOCO_GL=osmesa where available")
    data = mujoco.MjData(sim.model)
    data.qpos[:] = r["q"][-1]
    mujoco.mj_forward(sim.model, data)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = [0.15, 0.0, 0.0]
    camera.distance, camera.azimuth, camera.elevation = 0.85, 225.0, -30.0
    renderer.update_scene(data, camera)
    for p in r["tcp"][::40]:
        scene = renderer.scene
        if scene.ngeom >= scene.maxgeom:
            break
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                            [0.003, 0, 0], p, np.eye(3).ravel(), [1, 0, 0, 1])
        scene.ngeom += 1
    image = renderer.render()
    renderer.close()
    buf = io.BytesIO()
    pyplot().imsave(buf, image, format="png")
    write_bytes(path, buf.getvalue())
    return None


__all__ = ["figures", "render"]

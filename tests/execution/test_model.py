"""The MuJoCo model against the kinematic model, the URDF and the published inertials."""

import mujoco
import numpy as np
import pytest

from mtm_jax.execution import build_model
from mtm_jax.execution._inertials import KATANA, UR5E


def _site_poses(sim, q):
    data = mujoco.MjData(sim.model)
    out = np.zeros((len(q), 4, 4))
    out[:, 3, 3] = 1.0
    for i, qi in enumerate(q):
        data.qpos[:] = qi
        mujoco.mj_kinematics(sim.model, data)
        out[i, :3, 3] = data.site_xpos[sim.tcp_site]
        out[i, :3, :3] = data.site_xmat[sim.tcp_site].reshape(3, 3)
    return out


@pytest.mark.parametrize("name", ["katana", "ur5e"])
def test_tcp_site_equals_robot_fk(name, katana_sim, ur5e_sim):
    sim = katana_sim if name == "katana" else ur5e_sim
    q = sim.robot.random_configurations(200, 7)
    site = _site_poses(sim, q)
    fk = sim.robot.fk(q)
    assert np.max(np.linalg.norm(site[:, :3, 3] - fk[:, :3, 3], axis=1)) <= 1e-12
    assert np.max(np.abs(site[:, :3, :3] - fk[:, :3, :3])) <= 1e-12


def test_limits_and_efforts_come_from_the_urdf(katana_sim, ur5e_sim):
    for sim in (katana_sim, ur5e_sim):
        m, r = sim.model, sim.robot
        np.testing.assert_array_equal(m.jnt_range[:, 0], r.lower)
        np.testing.assert_array_equal(m.jnt_range[:, 1], r.upper)
        assert np.all(m.jnt_limited == 1)
    # UR5e: 150 N m (size-3 joints), 28 N m (wrist), from ur5e.urdf's <limit effort>.
    np.testing.assert_array_equal(ur5e_sim.effort_limit, [150, 150, 150, 28, 28, 28])
    np.testing.assert_array_equal(ur5e_sim.model.jnt_actfrcrange[:, 1], [150, 150, 150, 28, 28, 28])
    assert np.all(ur5e_sim.model.jnt_actfrclimited == 1)
    np.testing.assert_array_equal(ur5e_sim.velocity_limit, np.full(6, np.pi))
    # katana.urdf writes effort="0" (not given): no force limit, reported as inf.
    assert np.all(np.isinf(katana_sim.effort_limit))
    assert np.all(katana_sim.model.jnt_actfrclimited == 0)


def _dh(a, d, alpha, theta):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


def test_ur5e_centres_of_mass_are_the_published_ones_in_dh_frames(ur5e_sim):
    """Universal Robots gives each link's centre of mass in its (distal) DH frame; placed with
    the published DH table at random joints they must be where MuJoCo puts the bodies'
    centres of mass."""
    a = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
    d = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
    alpha = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]
    com = [(0, -0.02561, 0.00193), (0.2125, 0, 0.11336), (0.15, 0, 0.0265),
           (0, -0.0018, 0.01634), (0, 0.0018, 0.01634), (0, 0, -0.001159)]
    mass = [3.761, 8.058, 2.846, 1.37, 1.3, 0.365]
    data = mujoco.MjData(ur5e_sim.model)
    for q in ur5e_sim.robot.random_configurations(5, 3):
        data.qpos[:] = q
        mujoco.mj_kinematics(ur5e_sim.model, data)
        T = np.eye(4)
        for i in range(6):
            T = T @ _dh(a[i], d[i], alpha[i], q[i])
            body = ur5e_sim.model.body(UR5E[i].link).id
            np.testing.assert_allclose(data.xipos[body], (T @ [*com[i], 1.0])[:3], atol=1e-12)
            assert ur5e_sim.model.body_mass[body] == mass[i]


def test_katana_masses_and_inertias_are_the_documented_estimates(katana_sim):
    m = katana_sim.model
    for li in KATANA:
        body = m.body(li.link).id
        assert m.body_mass[body] == pytest.approx(li.mass, rel=1e-12)
        # MuJoCo diagonalizes the tensor: same eigenvalues.
        np.testing.assert_allclose(np.sort(m.body_inertia[body]),
                                   np.sort(np.linalg.eigvalsh(li.inertia)), rtol=1e-9)
    assert sum(li.mass for li in KATANA) == pytest.approx(3.3958, abs=1e-3)


def test_gravity_compensation_holds_the_arm_and_its_absence_sags_by_g_over_kp(katana_sim):
    """With ctrl = q0 and gravcomp = 1 the arm stays at q0; with gravcomp = 0 it settles where
    kp (q0 - q) balances gravity (checked against MuJoCo's gravity torque at the end)."""
    q0 = np.array([0.3, 0.9, -1.2, -1.5, 0.5])
    for gravcomp in (1.0, 0.0):
        sim = katana_sim if gravcomp == 1.0 else build_model("katana", gravcomp=0.0)
        data = mujoco.MjData(sim.model)
        data.qpos[:] = q0
        data.ctrl[:] = q0
        for _ in range(3000):
            mujoco.mj_step(sim.model, data)
        if gravcomp == 1.0:
            np.testing.assert_allclose(data.qpos, q0, atol=1e-9)
        else:
            mujoco.mj_forward(sim.model, data)
            gravity = data.qfrc_bias  # at rest: gravity only
            np.testing.assert_allclose(sim.kp * (q0 - data.qpos), gravity, rtol=1e-3, atol=1e-6)
            assert np.max(np.abs(q0 - data.qpos)) > 1e-3


def test_default_gains_are_critically_damped(katana_sim):
    # kp = w^2 M, kv = 2 w M for one w = 2 pi 20 Hz: kv^2 = 4 kp M and kp / M = w^2.
    m_diag = katana_sim.kv / (2 * 2 * np.pi * 20.0)
    np.testing.assert_allclose(katana_sim.kp, (2 * np.pi * 20.0) ** 2 * m_diag, rtol=1e-12)
    assert np.all(m_diag >= 0.01)  # at least the armature
    sim = build_model("katana", kp=200.0, kv=[1, 2, 3, 4, 5])
    np.testing.assert_array_equal(sim.kp, np.full(5, 200.0))
    np.testing.assert_array_equal(sim.model.actuator_biasprm[:, 2], -np.arange(1.0, 6.0))


def test_one_gain_given_the_other_damps_it_critically(katana_sim):
    m_diag = katana_sim.kv / (2 * 2 * np.pi * 20.0)  # the default gains' M_jj (test above)
    stiff = build_model("katana", kp=[300.0, 250.0, 200.0, 50.0, 20.0])
    np.testing.assert_allclose(stiff.kv, 2 * np.sqrt(stiff.kp * m_diag), rtol=1e-12)
    damped = build_model("katana", kv=3.0)
    np.testing.assert_allclose(damped.kp, 9.0 / (4 * m_diag), rtol=1e-12)
    with pytest.raises(ValueError, match="kv: expected finite values > 0"):
        build_model("katana", kv=0.0)


def test_masses_argument_scales_the_links(katana_sim):
    masses = [1.0, 1.0, 1.0, 1.0, 0.5]
    sim = build_model("katana", masses=masses, kp=100.0, kv=1.0)
    for li, mi in zip(KATANA, masses):
        body = sim.model.body(li.link).id
        assert sim.model.body_mass[body] == mi
        np.testing.assert_allclose(sim.model.body_inertia[body],
                                   katana_sim.model.body_inertia[body] * mi / li.mass, rtol=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    (dict(timestep=0.0), "timestep"),
    (dict(gravcomp=1.5), "gravcomp"),
    (dict(masses=[1.0, 2.0]), r"masses: expected a scalar or shape \(5,\)"),
    (dict(kp=-1.0), "kp"),
    (dict(armature=[0.1] * 4), "armature"),
    (dict(hold_time_constant=1e-4), "hold_time_constant"),
])
def test_bad_arguments_name_themselves(kwargs, match):
    with pytest.raises(ValueError, match=match):
        build_model("katana", **kwargs)


def test_a_urdf_with_inertials_is_simulated_with_them(tmp_path):
    """``build_model(path)`` of a robot outside the shipped table uses its URDF's
    ``<inertial>`` elements; a link rigidly attached to a moving one (the flange) is lumped
    into it. Checked against the file's numbers placed by MuJoCo's own kinematics."""
    import re

    from kinematics import ROBOTS_DIR

    text = (ROBOTS_DIR / "katana.urdf").read_text()
    text = text.replace('<robot name="katana"', '<robot name="katana_inertial"')
    parts = {f"katana_link{i}": (0.5 + 0.1 * i, (0.01 * i, -0.005, 0.02)) for i in range(1, 6)}
    parts["katana_flange"] = (0.2, (0.0, 0.01, 0.03))

    def inertial(m, c):
        xyz = " ".join(str(v) for v in c)
        return (f'<link name="{{}}"><inertial><origin xyz="{xyz}" rpy="0 0 0"/>'
                f'<mass value="{m}"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" '
                f'izz="0.0015"/></inertial></link>')

    for name, (m, c) in parts.items():
        text, count = re.subn(f'<link name="{name}"\\s*/>', inertial(m, c).format(name), text)
        assert count == 1
    path = tmp_path / "katana_inertial.urdf"
    path.write_text(text)
    sim = build_model(str(path))
    m = sim.model
    moving = sum(mass for mass, _ in parts.values())
    assert np.sum(m.body_mass) == pytest.approx(moving, rel=1e-12)
    data = mujoco.MjData(m)
    for q in sim.robot.random_configurations(3, 5):
        data.qpos[:] = q
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)

        def world(link):
            b = m.body(link).id
            return data.xpos[b] + data.xmat[b].reshape(3, 3) @ np.array(parts[link][1])

        for i in range(1, 5):
            np.testing.assert_allclose(data.xipos[m.body(f"katana_link{i}").id],
                                       world(f"katana_link{i}"), atol=1e-12)
        m5, mf = parts["katana_link5"][0], parts["katana_flange"][0]
        lumped = (m5 * world("katana_link5") + mf * world("katana_flange")) / (m5 + mf)
        np.testing.assert_allclose(data.xipos[m.body("katana_link5").id], lumped, atol=1e-12)
    bare = tmp_path / "bare.urdf"
    bare.write_text((ROBOTS_DIR / "katana.urdf").read_text().replace('<robot name="katana"',
                                                                       '<robot name="bare"'))
    with pytest.raises(ValueError, match="has no <inertial> elements"):
        build_model(str(bare))

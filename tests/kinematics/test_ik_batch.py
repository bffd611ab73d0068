"""Batched IK on reachable targets, checked with pytorch-kinematics' FK; joint limits against
scipy's bounded least squares; input errors."""

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

pk = pytest.importorskip("pytorch_kinematics")
torch = pytest.importorskip("torch")

import kinematics  # noqa: E402


def _reference_fk(robot, q):
    chain = pk.build_serial_chain_from_urdf(robot.urdf_path.read_text(), robot.end_link)
    return chain.to(dtype=torch.float64).forward_kinematics(
        torch.tensor(q)).get_matrix().numpy()


def _within_limits(robot, q):
    return np.all((q >= robot.lower) & (q <= robot.upper), axis=-1)


def test_ur5e_full_pose_on_random_reachable_targets(ur5e):
    q_true = ur5e.random_configurations(256, 10)
    targets = ur5e.fk(q_true)
    res = ur5e.ik(targets, mask="pose", seed=0)
    assert res.q.shape == (256, 6) and res.success.shape == (256,)
    assert res.success.mean() >= 0.995
    assert np.all(_within_limits(ur5e, res.q))
    reached = _reference_fk(ur5e, res.q)
    pos_err = np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)
    rot_err = Rotation.from_matrix(np.einsum("nji,njk->nik", reached[:, :3, :3],
                                             targets[:, :3, :3])).magnitude()
    ok = res.success
    # pytorch-kinematics' float32 origins add ~1e-7 to the independent check.
    assert np.all(pos_err[ok] <= 1e-4 + 1e-6) and np.all(rot_err[ok] <= 1e-3 + 1e-6)
    np.testing.assert_allclose(res.position_error, pos_err, atol=1e-6)
    np.testing.assert_allclose(res.rotation_error, rot_err, atol=1e-6)


def test_katana_position_and_tool_axis_with_free_roll(katana):
    q_true = katana.random_configurations(256, 11)
    targets = katana.fk(q_true)
    # Roll the targets about their tool axis: the same position+axis task.
    roll = Rotation.from_rotvec(np.outer(np.linspace(-3, 3, 256), [0, 0, 1])).as_matrix()
    targets[:, :3, :3] = targets[:, :3, :3] @ roll
    res = katana.ik(targets, mask="position+axis", seed=0)
    assert res.success.mean() >= 0.99
    assert np.all(_within_limits(katana, res.q))
    reached = _reference_fk(katana, res.q)
    axis_err = np.arccos(np.clip(np.sum(reached[:, :3, 2] * targets[:, :3, 2], 1), -1, 1))
    pos_err = np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)
    ok = res.success
    assert np.all(pos_err[ok] <= 1e-4 + 1e-6) and np.all(axis_err[ok] <= 1e-3 + 1e-5)


def test_position_only_leaves_orientation_free(ur5e):
    targets = ur5e.fk(ur5e.random_configurations(64, 12))
    targets[:, :3, :3] = np.eye(3)  # ignored by mask="position"
    res = ur5e.ik(targets, mask="position", seed=1)
    assert res.success.all()
    assert np.all(np.isnan(res.rotation_error))
    reached = _reference_fk(ur5e, res.q)
    assert np.all(np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1) <= 1e-4 + 1e-6)


_PLANAR = """<robot name="planar">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="1 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="tip" type="fixed"><parent link="l2"/><child link="tip"/>
    <origin xyz="1 0 0"/></joint>
</robot>"""


def _planar_position(q):
    return np.array([np.cos(q[0]) + np.cos(q[0] + q[1]), np.sin(q[0]) + np.sin(q[0] + q[1])])


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "planar.urdf"
    path.write_text(_PLANAR)
    return kinematics.load_robot(path)


@pytest.mark.parametrize("target_angles", [(1.5, 0.0), (-0.2, 1.4), (0.3, -2.0)])
def test_targets_reachable_only_outside_limits_fail_with_the_bounded_optimum(
        planar, target_angles):
    robot = planar
    target = np.eye(4)
    target[:2, 3] = _planar_position(np.array(target_angles))
    res = robot.ik(target, mask="position", seed=0)
    assert not res.success  # reachable, but only with a joint outside its limits
    assert np.all(_within_limits(robot, res.q))
    best = min((least_squares(lambda q: _planar_position(q) - target[:2, 3], x0, bounds=(
        robot.lower, robot.upper), xtol=1e-14, ftol=1e-14, gtol=1e-14) for x0 in
        robot.random_configurations(16, 0)), key=lambda s: s.cost)
    np.testing.assert_allclose(res.position_error, np.linalg.norm(best.fun), atol=1e-6)


def test_single_target_restarts_from_a_bad_start(ur5e):
    q_true = np.array([0.3, -1.2, 1.9, -0.4, 1.1, 0.2])
    target = ur5e.fk(q_true)
    res = ur5e.ik(target, q_init=-q_true, seed=3)
    assert res.q.shape == (6,) and bool(res.success)
    again = ur5e.ik(target, q_init=-q_true, seed=3)
    np.testing.assert_array_equal(res.q, again.q)  # deterministic for a seed


def test_bad_inputs_are_named(ur5e):
    good = ur5e.fk(np.zeros(6))
    with pytest.raises(ValueError, match=r"targets must have shape \(\.\.\., 4, 4\)"):
        ur5e.ik(np.zeros((3, 4)))
    bad = good.copy()
    bad[:3, :3] *= 1.1
    with pytest.raises(ValueError, match=r"targets: pose \(1,\) has a rotation block"):
        ur5e.ik(np.stack([good, bad]))
    with pytest.raises(ValueError, match="outside the limits .* of joint 'elbow_joint'"):
        ur5e.ik(good, q_init=[0, 0, 4.0, 0, 0, 0])
    with pytest.raises(ValueError, match="mask must be one of"):
        ur5e.ik(good, mask="orientation")
    with pytest.raises(ValueError, match="unknown IK options"):
        ur5e.ik(good, tolerance=1e-3)
    with pytest.raises(ValueError, match="tool_axis must be a unit 3-vector"):
        ur5e.ik(good, mask="position+axis", tool_axis=(0, 0, 2))

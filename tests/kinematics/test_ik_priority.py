"""Position-first IK (``priority="position"``): the position is met wherever it is reachable
and the orientation is the nearest the position allows, checked against scipy's SLSQP on the
same problem (minimise the orientation error subject to the position, within the limits)."""

import numpy as np
import pytest
from scipy.optimize import minimize

import kinematics
from mtm_jax.results import Status

TOL = dict(position_tolerance=1e-6, rotation_tolerance=1e-5)


def _tilted(robot, q, angle, rng):
    """FK of ``q`` with the tool axis turned by ``angle`` about a random horizontal axis of
    the tool frame: the position is reachable, that axis (for a 5-joint arm) generally not."""
    poses = robot.fk(q)
    out = poses.copy()
    for i in range(len(q)):
        a = rng.normal(size=2)
        u = np.array([a[0], a[1], 0.0]) / np.linalg.norm(a)
        K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        out[i, :3, :3] = poses[i, :3, :3] @ R
    return out


def _axis_angle(robot, q, target):
    a = robot.fk(q)[:3, 2]
    b = target[:3, 2]
    return np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)


def _slsqp(robot, target, starts):
    """The smallest tool-axis angle over the joints that put the TCP at the target position
    (SLSQP from several starts)."""
    best = np.inf
    cons = {"type": "eq", "fun": lambda q: robot.fk(q)[:3, 3] - target[:3, 3]}
    bounds = list(zip(robot.lower, robot.upper))
    for q0 in starts:
        res = minimize(lambda q: _axis_angle(robot, q, target) ** 2, q0, method="SLSQP",
                       constraints=[cons], bounds=bounds,
                       options=dict(ftol=1e-14, maxiter=300))
        if res.success and np.linalg.norm(robot.fk(res.x)[:3, 3] - target[:3, 3]) < 1e-7:
            best = min(best, _axis_angle(robot, res.x, target))
    return best


@pytest.fixture(scope="module")
def katana():
    return kinematics.load_robot("katana")


def test_position_first_meets_the_position_and_the_nearest_axis(katana):
    rng = np.random.default_rng(4)
    q = katana.random_configurations(6, rng)
    targets = _tilted(katana, q, 0.3, rng)
    plain = katana.ik(targets, q_init=q, mask="position+axis", restarts=0, **TOL)
    first = katana.ik(targets, q_init=q, mask="position+axis", restarts=0, priority="position",
                      **TOL)
    assert not plain.solved.any()  # the least squares trades position for the axis
    assert np.all(plain.position_error > 1e-4)
    assert np.all(first.solved) and np.all(first.position_error <= 1e-6)
    assert np.all(first.status == Status.ORIENTATION_NOT_MET) and not first.success.any()
    for i in range(len(q)):
        # The nearest axis from the same start (a local optimum: other branches may hold
        # other ones, which restarts are for).
        local = _slsqp(katana, targets[i], [q[i]])
        assert first.rotation_error[i] == pytest.approx(local, abs=1e-6)
        assert first.rotation_error[i] == pytest.approx(
            _axis_angle(katana, first.q[i], targets[i]), abs=1e-9)
    assert np.all((first.q >= katana.lower) & (first.q <= katana.upper))


def test_position_first_on_reachable_poses_is_a_plain_success():
    ur5e = kinematics.load_robot("ur5e")
    q = ur5e.random_configurations(16, 9)
    res = ur5e.ik(ur5e.fk(q), mask="pose", priority="position", **TOL)
    assert np.all(res.success) and np.all(res.status == Status.SUCCESS)
    np.testing.assert_allclose(ur5e.fk(res.q), ur5e.fk(q), atol=1e-5)


def test_position_first_along_a_trajectory_and_its_errors(katana):
    """A path whose tool axis leaves the arm's reach in the middle: position first, every
    sample's position is met and the orientation error is reported per sample; the plain
    least squares loses the position there."""
    s = np.linspace(0.0, 1.0, 30)[:, None]
    q = np.array([0.3, 1.2, -1.0, -1.2, 0.4]) + s * np.array([0.4, 0.2, -0.3, 0.2, 0.3])
    rng = np.random.default_rng(1)
    path = katana.fk(q)
    tilt = _tilted(katana, q, 0.25, rng)
    bump = np.sin(np.pi * s[:, 0]) > 0.5
    path[bump] = tilt[bump]
    first = katana.ik_trajectory(path, q0=q[0], mask="position+axis", priority="position",
                                 **TOL)
    plain = katana.ik_trajectory(path, q0=q[0], mask="position+axis", **TOL)
    assert np.all(first.solved) and np.all(first.position_error <= 1e-6)
    assert np.all(first.success[~bump])
    assert np.all(first.status[bump] == Status.ORIENTATION_NOT_MET)
    assert np.all(first.rotation_error[bump] > 1e-3)
    assert (~plain.success[bump]).all() and np.max(plain.position_error[bump]) > 1e-4
    with pytest.raises(ValueError, match="priority must be one of"):
        katana.ik(path[:2], priority="orientation")

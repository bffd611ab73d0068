"""Task-space conversion: round trips, the mean orientation against scipy, unwrapping through
pi, and Algorithm 4's chain demo poses -> MTM per dimension -> poses -> IK."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinematics import mean_rotation, poses_to_task, task_to_poses


def _poses(rotations, positions):
    T = np.zeros(rotations.shape[:-2] + (4, 4))
    T[..., :3, :3] = rotations
    T[..., :3, 3] = positions
    T[..., 3, 3] = 1.0
    return T


def test_round_trip_and_shapes():
    rng = np.random.default_rng(0)
    rot = Rotation.from_rotvec(rng.normal(0, 0.8, (2 * 200, 3))).as_matrix().reshape(2, 200, 3, 3)
    poses = _poses(rot, rng.normal(size=(2, 200, 3)))
    x, ref = poses_to_task(poses)
    assert x.shape == (2, 200, 6) and ref.shape == (3, 3)
    np.testing.assert_allclose(task_to_poses(x, ref), poses, atol=1e-12)
    np.testing.assert_allclose(x[..., :3], poses[..., :3, 3])


def test_mean_rotation_is_scipys_chordal_mean():
    rng = np.random.default_rng(1)
    centre = Rotation.from_rotvec([0.3, -1.0, 2.0])
    rots = centre * Rotation.from_rotvec(rng.normal(0, 0.4, (500, 3)))
    np.testing.assert_allclose(mean_rotation(rots.as_matrix()), rots.mean().as_matrix(),
                               atol=1e-12)


def test_unwrapping_keeps_a_spin_through_pi_continuous():
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    angles = np.linspace(-0.5, 3 * np.pi, 400)  # passes pi and 2 pi
    ref = Rotation.from_rotvec([0.2, 0.1, -0.4]).as_matrix()
    rot = ref @ Rotation.from_rotvec(np.outer(angles, axis)).as_matrix()
    x, _ = poses_to_task(_poses(rot, np.zeros((400, 3))), reference=ref)
    np.testing.assert_allclose(x[:, 3:], np.outer(angles, axis), atol=1e-9)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match=r"poses must have shape \(\.\.\., T, 4, 4\)"):
        poses_to_task(np.eye(4))
    with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., 6\)"):
        task_to_poses(np.zeros((10, 5)), np.eye(3))
    with pytest.raises(ValueError, match="reference"):
        task_to_poses(np.zeros((10, 6)), 2 * np.eye(3))
    spread = Rotation.from_rotvec(np.pi * np.eye(3)).as_matrix()  # 180 deg about x, y, z
    with pytest.raises(ValueError, match="no well-defined mean"):
        mean_rotation(np.concatenate([spread, np.eye(3)[None]]))


def test_algorithm_4_chain_morphs_a_katana_demo_and_tracks_it(katana):
    """Demo: the Katana draws an arc while tilting its marker (a reachable pose path from FK).
    MTM morphs each of the 6 task dimensions to a new start and goal; the poses rebuilt from
    its output start and end exactly at the new poses, and the IK tracks them."""
    import mtm_jax

    robot = katana
    T = 200
    s = np.linspace(0.0, 1.0, T)[:, None]
    q_demo = np.array([-0.4, 1.1, -1.3, -1.6, 0.3]) + s * np.array([0.8, 0.2, -0.3, 0.2, 0.0])
    demo = robot.fk(q_demo + 0.05 * np.sin(6 * np.pi * s) * np.array([0, 1, 0, -1, 0]))
    x_demo, ref = poses_to_task(demo)
    q_start = q_demo[0] + [0.05, 0.0, 0.05, 0.0, 0.0]  # the robot's joints at the new start
    new_start = robot.fk(q_start)
    new_goal = robot.fk(q_demo[-1] + [0.0, -0.05, 0.0, 0.05, 0.0])
    x_ends, _ = poses_to_task(np.stack([new_start, new_goal]), reference=ref)
    res = mtm_jax.morph(x_demo, x_ends[0], x_ends[1])
    poses = task_to_poses(np.asarray(res.x), ref)
    np.testing.assert_allclose(poses[0], new_start, atol=1e-9)
    np.testing.assert_allclose(poses[-1], new_goal, atol=1e-9)
    traj = robot.ik_trajectory(poses, q0=q_start, mask="position+axis")
    # Morphing each dimension on its own moves the tool axis a little out of the arm's
    # vertical plane, where the 5-joint arm cannot follow exactly (the paper's section 6
    # "orientation distortion"): the least-squares solution stays within 0.5 mm and 0.3 deg.
    assert np.all(traj.position_error < 5e-4) and np.all(traj.rotation_error < 5e-3)
    assert traj.success[0] and traj.success[-1]
    assert np.abs(np.diff(traj.q, axis=0)).max() < 0.02  # no jumps


def test_near_chooses_each_rotation_vector_nearest_its_reference():
    """With ``near``, a pose's rotation vector is the one of its rotation nearest the given
    vector (the rotation by theta about u has the vectors (theta + 2 pi k) u): checked against
    all k in -2..2."""
    from kinematics import poses_to_task
    from kinematics._so3 import exp

    rng = np.random.default_rng(0)
    r = rng.normal(size=(6, 3))
    r *= (rng.uniform(0.2, 3.0, size=6) / np.linalg.norm(r, axis=1))[:, None]
    poses = np.tile(np.eye(4), (6, 1, 1))
    poses[:, :3, :3] = np.asarray(exp(r))
    near = r / np.linalg.norm(r, axis=1, keepdims=True) * rng.uniform(-9, 9, size=(6, 1))
    x, _ = poses_to_task(poses, reference=np.eye(3), near=near)
    for i in range(6):
        u, theta = r[i] / np.linalg.norm(r[i]), np.linalg.norm(r[i])
        options = [(theta + 2 * np.pi * k) * u for k in range(-2, 3)]
        best = min(options, key=lambda v: np.linalg.norm(v - near[i]))
        np.testing.assert_allclose(x[i, 3:], best, atol=1e-9)

"""Robot kinematics for MTM's Algorithm 4: URDF robot models, batched forward kinematics and
batched, joint-limit-respecting, differentiable inverse kinematics over whole trajectories.

Needs only jax and numpy: URDFs are read with ``xml.etree`` (:mod:`kinematics._urdf`), forward
and inverse kinematics run in JAX. (pytorch-kinematics, in the ``dev`` extra, is the tests'
independent reference.)

Usage (numpy in, numpy out)::

    import kinematics
    robot = kinematics.load_robot("ur5e")         # or "katana", or a path to a URDF
    pose = robot.fk(q)                             # (..., 6) -> (..., 4, 4)
    res = robot.ik(targets, mask="pose")           # IKResult: q, status, position_error, ...
    res.success                                    # bool, from res.status (mtm_jax.Status)
    traj = robot.ik_trajectory(poses)              # (B, T, 4, 4) -> fields (B, T, ...), and
    traj.branch, traj.start                        # the branch chosen for each trajectory
    x, ref = kinematics.poses_to_task(poses)       # (..., T, 4, 4) -> (..., T, 6) for MTM
"""

from ._chain import BodyInertia
from ._checks import check_poses
from ._ik import MASKS, IKConfig, IKResult, TrajectoryIKResult
from .robot import ROBOTS_DIR, Robot, available_robots, load_robot
from .task_space import mean_rotation, poses_to_task, task_to_poses

__all__ = [
    "MASKS",
    "BodyInertia",
    "IKConfig",
    "IKResult",
    "TrajectoryIKResult",
    "check_poses",
    "ROBOTS_DIR",
    "Robot",
    "available_robots",
    "load_robot",
    "mean_rotation",
    "poses_to_task",
    "task_to_poses",
]

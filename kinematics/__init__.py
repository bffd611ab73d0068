"""Robot kinematics for MTM's Algorithm 4: URDF robot models, batched forward kinematics and
batched, joint-limit-respecting, differentiable inverse kinematics over whole trajectories.

Needs the ``robot`` extra (``pip install -e ".[robot]"``): pytorch-kinematics reads the URDF;
forward and inverse kinematics run in JAX.

Usage (numpy in, numpy out)::

    import kinematics
    robot = kinematics.load_robot("ur5e")         # or "katana", or a path to a URDF
    pose = robot.fk(q)                             # (..., 6) -> (..., 4, 4)
    res = robot.ik(targets, mask="pose")           # IKResult: q, success, position_error, ...
    traj = robot.ik_trajectory(poses)              # (B, T, 4, 4) -> fields (B, T, ...)
    x, ref = kinematics.poses_to_task(poses)       # (..., T, 4, 4) -> (..., T, 6) for MTM
"""

from ._ik import MASKS, IKConfig, IKResult
from .robot import ROBOTS_DIR, Robot, available_robots, load_robot
from .task_space import mean_rotation, poses_to_task, task_to_poses

__all__ = [
    "MASKS",
    "IKConfig",
    "IKResult",
    "ROBOTS_DIR",
    "Robot",
    "available_robots",
    "load_robot",
    "mean_rotation",
    "poses_to_task",
    "task_to_poses",
]

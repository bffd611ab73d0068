"""A serial kinematic chain read from a URDF, as plain float64 arrays.

The URDF is parsed by pytorch-kinematics' URDF reader (``pytorch_kinematics.urdf_parser_py``);
the origins are then rebuilt here in float64 from the file's numbers (pytorch-kinematics itself
converts ``rpy`` in float32), so the JAX forward kinematics is exact to float64.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Chain(NamedTuple):
    """A serial chain from ``base_link`` to ``end_link`` with ``n`` movable joints.

    The pose of the end link in the base frame is
    ``origins[0] @ M_0(q_0) @ origins[1] @ ... @ M_{n-1}(q_{n-1}) @ tip``, where ``M_i`` is a
    rotation by ``q_i`` rad about ``axes[i]`` (revolute) or a translation by ``q_i`` m along it
    (prismatic). Fixed joints are folded into the neighbouring ``origins`` / ``tip``.
    """

    joint_names: tuple[str, ...]
    origins: np.ndarray  # (n, 4, 4) parent frame -> joint frame
    axes: np.ndarray  # (n, 3) unit axes in the joint frame
    revolute: np.ndarray  # (n,) bool; False means prismatic
    lower: np.ndarray  # (n,) rad or m; -inf for continuous joints
    upper: np.ndarray  # (n,)
    tip: np.ndarray  # (4, 4) last joint frame -> end link
    base_link: str
    end_link: str


def _origin_matrix(origin) -> np.ndarray:
    """URDF ``<origin xyz rpy>``: ``Trans(xyz) @ Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    T = np.eye(4)
    if origin is None:
        return T
    xyz = np.zeros(3) if origin.xyz is None else np.asarray(origin.xyz, dtype=np.float64)
    roll, pitch, yaw = (0.0, 0.0, 0.0) if origin.rpy is None else map(float, origin.rpy)
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    T[:3, :3] = np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])
    T[:3, 3] = xyz
    return T


def parse_urdf(text: str, end_link: str | None = None, source: str = "URDF") -> Chain:
    """Read the serial chain from the root link to ``end_link`` out of URDF text.

    Args:
        text: the URDF document.
        end_link: name of the end-effector link; ``None`` takes the only leaf link (an error
            lists the leaves when there are several).
        source: how to name the file in error messages.
    Raises:
        ValueError: unknown ``end_link``, several leaves, a floating/planar or mimic joint on
            the chain, a revolute/prismatic joint without ``<limit>``, or no movable joint.
    """
    from pytorch_kinematics.urdf_parser_py.urdf import URDF

    robot = URDF.from_xml_string(text)
    by_child = {j.child: j for j in robot.joints}
    parents = {j.parent for j in robot.joints}
    links = [link.name for link in robot.links]
    if end_link is None:
        leaves = [name for name in links if name not in parents]
        if len(leaves) != 1:
            raise ValueError(f"{source}: end_link must be given, the robot has the leaf links "
                             f"{leaves}")
        end_link = leaves[0]
    if end_link not in links:
        raise ValueError(f"{source}: end_link {end_link!r} is not a link; links are {links}")

    path = []
    link = end_link
    while link in by_child:
        joint = by_child[link]
        path.append(joint)
        link = joint.parent
        if len(path) > len(robot.joints):
            raise ValueError(f"{source}: the joints form a loop through link {link!r}")
    base_link = link
    path.reverse()

    names, origins, axes, revolute, lower, upper = [], [], [], [], [], []
    pending = np.eye(4)
    for joint in path:
        T = _origin_matrix(joint.origin)
        if joint.type == "fixed":
            pending = pending @ T
            continue
        if joint.type not in ("revolute", "continuous", "prismatic"):
            raise ValueError(f"{source}: joint {joint.name!r} has type {joint.type!r}; only "
                             "revolute, continuous, prismatic and fixed joints are supported")
        if joint.mimic is not None:
            raise ValueError(f"{source}: joint {joint.name!r} mimics another joint; mimic joints "
                             "are not supported")
        # URDF's default axis is x (pytorch-kinematics assumes z): give <axis> explicitly.
        axis = np.array([1.0, 0.0, 0.0]) if joint.axis is None else np.asarray(joint.axis, float)
        norm = np.linalg.norm(axis)
        if not norm > 0:
            raise ValueError(f"{source}: joint {joint.name!r} has a zero <axis>")
        if joint.type == "continuous":
            lo, hi = -np.inf, np.inf
        else:
            if joint.limit is None:
                raise ValueError(f"{source}: {joint.type} joint {joint.name!r} has no <limit>")
            lo, hi = float(joint.limit.lower), float(joint.limit.upper)
            if not lo <= hi:
                raise ValueError(f"{source}: joint {joint.name!r} has lower limit {lo} > upper "
                                 f"limit {hi}")
        names.append(joint.name)
        origins.append(pending @ T)
        axes.append(axis / norm)
        revolute.append(joint.type != "prismatic")
        lower.append(lo)
        upper.append(hi)
        pending = np.eye(4)
    if not names:
        raise ValueError(f"{source}: no movable joint between {base_link!r} and {end_link!r}")
    return Chain(
        joint_names=tuple(names),
        origins=np.stack(origins),
        axes=np.stack(axes),
        revolute=np.array(revolute, dtype=bool),
        lower=np.array(lower, dtype=np.float64),
        upper=np.array(upper, dtype=np.float64),
        tip=pending,
        base_link=base_link,
        end_link=end_link,
    )

"""Shared robots for the kinematics tests (one instance each, so compiled solvers are reused).

Loading a URDF needs pytorch-kinematics (the ``robot`` extra); without it these fixtures skip.
"""

import pytest

import kinematics


@pytest.fixture(scope="session")
def ur5e():
    pytest.importorskip("pytorch_kinematics")
    return kinematics.load_robot("ur5e")


@pytest.fixture(scope="session")
def katana():
    pytest.importorskip("pytorch_kinematics")
    return kinematics.load_robot("katana")

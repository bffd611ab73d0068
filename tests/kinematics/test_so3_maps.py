"""SO(3) maps against scipy.spatial.transform.Rotation, including near 0 and near pi."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from kinematics import _so3


def _rotvecs(rng):
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 200), rng.uniform(0, 1e-7, 50),
                             np.pi - rng.uniform(0, 1e-7, 50)])
    return axes * angles[:, None]


def test_exp_log_quaternion_match_scipy():
    r = _rotvecs(np.random.default_rng(0))
    R_ref = Rotation.from_rotvec(r).as_matrix()
    np.testing.assert_allclose(_so3.exp(jnp.asarray(r)), R_ref, atol=1e-14)
    np.testing.assert_allclose(_so3.log(jnp.asarray(R_ref)), r, atol=1e-7)  # sign at pi: 1e-7
    q_ref = Rotation.from_matrix(R_ref).as_quat(scalar_first=True)
    q_ref *= np.where(q_ref[:, :1] < 0, -1.0, 1.0)
    np.testing.assert_allclose(_so3.quaternion(jnp.asarray(R_ref)), q_ref, atol=1e-7)
    np.testing.assert_allclose(_so3.angle(jnp.asarray(R_ref)), np.linalg.norm(r, axis=1),
                               atol=1e-7)


def test_right_jacobian_inverse_against_finite_differences():
    rng = np.random.default_rng(1)
    for r in _rotvecs(rng)[::25]:
        if np.linalg.norm(r) > np.pi - 1e-3:
            continue  # log jumps at pi
        h = 1e-6
        fd = np.stack([(Rotation.from_matrix(Rotation.from_rotvec(r).as_matrix()
                                             @ Rotation.from_rotvec(h * e).as_matrix()).as_rotvec()
                        - Rotation.from_matrix(Rotation.from_rotvec(r).as_matrix()
                                               @ Rotation.from_rotvec(-h * e).as_matrix()
                                               ).as_rotvec()) / (2 * h) for e in np.eye(3)], 1)
        np.testing.assert_allclose(_so3.right_jacobian_inverse(jnp.asarray(r)), fd, atol=1e-6)


def test_between_rotates_a_onto_b():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(100, 3))
    b = rng.normal(size=(100, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    r = np.array(_so3.between(jnp.asarray(a), jnp.asarray(b)))
    rotated = Rotation.from_rotvec(r).apply(a)
    np.testing.assert_allclose(rotated, b, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1),
                               np.arccos(np.clip(np.sum(a * b, 1), -1, 1)), atol=1e-7)


def test_gradients_are_finite_at_the_identity():
    g_log = jax.jit(jax.jacfwd(_so3.log))(jnp.eye(3))
    g_exp = jax.jit(jax.jacfwd(_so3.exp))(jnp.zeros(3))
    g_jr = jax.jit(jax.jacfwd(_so3.right_jacobian_inverse))(jnp.zeros(3))
    g_between = jax.jit(jax.jacfwd(lambda a: _so3.between(a, jnp.array([0.0, 0.0, 1.0]))))(
        jnp.array([0.0, 0.0, 1.0]))
    for g in (g_log, g_exp, g_jr, g_between):
        assert np.all(np.isfinite(g))
    # d exp / d r at 0 is the generator matrix: d/dr_x exp = skew(e_x).
    np.testing.assert_allclose(g_exp[..., 0], _so3.skew(jnp.array([1.0, 0.0, 0.0])), atol=1e-15)

"""Derivatives of the IK solution with respect to the target (implicit function theorem),
against central finite differences of the solver and against the Jacobian identity."""

import jax
import jax.numpy as jnp
import numpy as np

from kinematics import _so3
from kinematics._fk import pose_and_jacobian

TIGHT = dict(position_tolerance=1e-13, rotation_tolerance=1e-13, max_iterations=60)


def _perturbed(T0, xi):
    """``T0`` moved by ``xi = (dp, omega)``: translation dp, then rotation exp(omega) in the
    base frame."""
    T = jnp.asarray(T0)
    R = _so3.exp(xi[3:]) @ T[:3, :3]
    top = jnp.concatenate([R, (T[:3, 3] + xi[:3])[:, None]], axis=1)
    return jnp.concatenate([top, T[3:]], axis=0)


def _finite_differences(robot, T0, q_star, mask, params, h=1e-6):
    """Central differences of the solver (warm-started at ``q_star``), all in one batch."""
    steps = np.zeros((2 * len(params), 6))
    for i, k in enumerate(params):
        steps[2 * i, k], steps[2 * i + 1, k] = h, -h
    targets = np.stack([np.asarray(_perturbed(T0, jnp.asarray(e))) for e in steps])
    res = robot.ik(targets, q_init=q_star, mask=mask, restarts=0, **TIGHT)
    assert res.success.all()
    return ((res.q[0::2] - res.q[1::2]) / (2 * h)).T


def test_full_pose_gradient_matches_finite_differences(ur5e):
    q_true = np.array([0.4, -1.1, 1.5, -0.9, 1.2, -0.3])
    T0 = ur5e.fk(q_true)
    solve = ur5e.ik_function(mask="pose", **TIGHT)
    with jax.enable_x64(True):
        f = jax.jit(lambda xi: solve(_perturbed(T0, xi), jnp.asarray(q_true)).q)
        dq_dxi = np.asarray(jax.jacrev(f)(jnp.zeros(6)))
        _, J = pose_and_jacobian(ur5e.chain, jnp.asarray(q_true))
    fd = _finite_differences(ur5e, T0, q_true, "pose", range(6))
    np.testing.assert_allclose(dq_dxi, fd, atol=2e-5 * np.abs(fd).max())
    # A twist xi of the target is reached by the joint velocity dq: J dq = xi.
    np.testing.assert_allclose(np.asarray(J) @ dq_dxi, np.eye(6), atol=1e-9)


def test_position_axis_gradient_matches_finite_differences(katana):
    # Joint 1 at 0: the arm moves in the x-z plane, and its tool axis can only tilt in it, so
    # the reachable target motions are dx, dz and a rotation about y (and the free roll).
    q_true = np.array([0.0, 1.0, -1.2, -1.5, 0.7])
    T0 = katana.fk(q_true)
    solve = katana.ik_function(mask="position+axis", **TIGHT)
    with jax.enable_x64(True):
        f = jax.jit(lambda xi: solve(_perturbed(T0, xi), jnp.asarray(q_true)).q)
        dq_dxi = np.asarray(jax.jacrev(f)(jnp.zeros(6)))
    reachable = [0, 2, 4]
    fd = _finite_differences(katana, T0, q_true, "position+axis", reachable)
    np.testing.assert_allclose(dq_dxi[:, reachable], fd, atol=2e-5 * np.abs(fd).max())
    # Joint 5 turns the tool about its own axis: no target motion asks it to move.
    np.testing.assert_allclose(dq_dxi[4], 0.0, atol=1e-12)
    # Rotating the target about the tool axis changes nothing.
    np.testing.assert_allclose(dq_dxi[:, 3:] @ T0[:3, 2], 0.0, atol=1e-9)


def test_jax_function_vmaps_and_agrees_with_the_numpy_api(ur5e):
    rng = np.random.default_rng(7)
    q_true = ur5e.random_configurations(8, rng)
    q_init = np.clip(q_true + rng.normal(0, 0.05, q_true.shape), ur5e.lower, ur5e.upper)
    targets = ur5e.fk(q_true)
    solve = ur5e.ik_function(mask="pose")

    def loss(T):
        out = solve(T, jnp.asarray(q_init))
        return jnp.sum(out.q ** 2), out

    with jax.enable_x64(True):
        (_, out), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(jnp.asarray(targets))
    ref = ur5e.ik(targets, q_init=q_init, restarts=0)
    np.testing.assert_allclose(np.asarray(out.q), ref.q, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(out.success), ref.success)
    # The gradient of a scalar loss of the whole batch exists and is finite.
    assert np.all(np.isfinite(np.asarray(g))) and np.abs(np.asarray(g)).max() > 0

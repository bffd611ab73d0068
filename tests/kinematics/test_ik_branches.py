"""Whole-trajectory IK without a start configuration: the branch search on exactly reachable
paths (FK of random joint-space lines) checked with the published DH tables, its pieces against
brute-force references, and the result's record of the branch it took."""

import itertools

import numpy as np
import pytest
from _robot_reference import dh_fk

from kinematics._branches import TURN, best_branch, distinct_solutions, turns_into_limits
from kinematics._fk import pose_and_jacobian


def _joint_lines(robot, count, T, rng):
    """``count`` straight joint-space lines between uniform random configurations."""
    a = robot.random_configurations(count, rng)
    b = robot.random_configurations(count, rng)
    s = np.linspace(0.0, 1.0, T)[None, :, None]
    return a[:, None] + s * (b - a)[:, None]


def _dh_errors(name, poses, q, mask):
    """Position error (m) and orientation error (rad; the tool-axis angle for
    ``position+axis``) of ``q`` for ``poses``, by the DH-table FK."""
    reached = dh_fk(name, q)
    pos = np.linalg.norm(reached[..., :3, 3] - poses[..., :3, 3], axis=-1)
    if mask == "pose":
        rel = np.einsum("...ji,...jk->...ik", reached[..., :3, :3], poses[..., :3, :3])
        cos = (np.trace(rel, axis1=-2, axis2=-1) - 1) / 2
    else:
        cos = np.sum(reached[..., :3, 2] * poses[..., :3, 2], axis=-1)
    return pos, np.arccos(np.clip(cos, -1.0, 1.0))


def _largest_step_allowed(robot, q, poses, mask, rank):
    """Per step, 1.2 x the task step over the smallest task singular value (see
    test_ik_trajectory.py): a continuous joint path moves no more than that."""
    import jax
    import jax.numpy as jnp

    with jax.enable_x64(True):
        ends, J = jax.vmap(lambda qq: pose_and_jacobian(robot.chain, qq))(jnp.asarray(q[:-1]))
    ends, J = np.asarray(ends), np.asarray(J)
    if mask == "position+axis":
        a = ends[:, :3, 2]
        J = np.concatenate([J[:, :3], (np.eye(3) - a[:, :, None] * a[:, None, :]) @ J[:, 3:]], 1)
    sigma = np.linalg.svd(J, compute_uv=False)[:, rank - 1]
    dp = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    rel = np.einsum("tji,tjk->tik", poses[:-1, :3, :3], poses[1:, :3, :3])
    dth = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    step = np.hypot(dp, dth) if mask == "pose" else dp + dth
    return 1.2 * step / sigma + 1e-6


@pytest.mark.parametrize("name, mask, rank", [("ur5e", "pose", 6), ("katana", "position+axis", 4)])
def test_seedless_trajectories_on_reachable_joint_lines(name, mask, rank, request):
    robot = request.getfixturevalue(name)
    q_true = _joint_lines(robot, 24, 100, np.random.default_rng(3))
    poses = dh_fk(name, q_true)
    res = robot.ik_trajectory(poses, mask=mask, seed=0)
    assert res.q.shape == q_true.shape and res.status.shape == (24, 100)
    assert res.success.mean() >= 0.99
    assert np.all((res.q >= robot.lower) & (res.q <= robot.upper))
    pos, rot = _dh_errors(name, poses, res.q, mask)
    ok = res.success
    assert np.all(pos[ok] <= 1e-4 + 1e-9) and np.all(rot[ok] <= 1e-3 + 1e-9)
    # One branch per trajectory: no joint jumps.
    for b in range(24):
        if ok[b].all():
            dq = np.linalg.norm(np.diff(res.q[b], axis=0), axis=1)
            assert np.all(dq <= _largest_step_allowed(robot, res.q[b], poses[b], mask, rank))
    # The record: which branch, from where; a rerun from that start follows the same path.
    assert np.all((0 <= res.branch) & (res.branch < res.branches))
    assert np.all((res.start >= robot.lower) & (res.start <= robot.upper))
    forward = np.flatnonzero(~res.backward)
    again = robot.ik_trajectory(poses[forward], q0=res.start[forward], mask=mask)
    np.testing.assert_allclose(again.q, res.q[forward], atol=1e-9)
    assert np.all(again.branch == -1) and np.all(again.branches == 0)
    np.testing.assert_array_equal(again.start, res.start[forward])


def test_a_path_from_a_singularity(katana):
    # Starts with the arm nearly stretched (joint 3 near 0, where elbow up and elbow down
    # meet): from sample 0, continuation may take either branch, and on this line the true
    # branch's mirror runs into joint 4's limit (from the true start, 56 of the 1000 samples
    # fail); the search keeps a branch found at the last sample, followed backwards.
    a = np.array([-0.8707, 1.3625, 0.0045, -0.8576, 0.5668])
    b = np.array([-0.5656, 1.2495, -0.3076, -3.4363, 1.8164])
    q_true = a + np.linspace(0, 1, 1000)[:, None] * (b - a)
    poses = dh_fk("katana", q_true)
    res = katana.ik_trajectory(poses, mask="position+axis", seed=0)
    assert res.success.all()
    pos, rot = _dh_errors("katana", poses, res.q, "position+axis")
    assert np.all(pos <= 1e-4 + 1e-9) and np.all(rot <= 1e-3 + 1e-9)
    dq = np.linalg.norm(np.diff(res.q, axis=0), axis=1)
    assert np.all(dq <= _largest_step_allowed(katana, res.q, poses, "position+axis", 4))


def test_per_trajectory_seeds_give_each_trajectory_its_own_answer(katana):
    """With one seed per trajectory, a batch gives every trajectory what solving it alone with
    that seed gives (its random starts do not depend on its place in the batch); one shared
    seed draws in batch order, so there the answer of a row depends on the rows before it."""
    q_true = _joint_lines(katana, 5, 30, np.random.default_rng(7))
    poses = dh_fk("katana", q_true)
    seeds = np.array([4, 4, 9, 0, 4])
    batch = katana.ik_trajectory(poses, mask="position+axis", seed=seeds)
    for b in range(5):
        alone = katana.ik_trajectory(poses[b], mask="position+axis", seed=int(seeds[b]))
        np.testing.assert_allclose(batch.q[b], alone.q, atol=1e-12)
        np.testing.assert_array_equal(batch.start[b], alone.start)
        assert (batch.branch[b], batch.branches[b]) == (alone.branch, alone.branches)
    with pytest.raises(ValueError, match="seed must be an int or 5 ints"):
        katana.ik_trajectory(poses, mask="position+axis", seed=[1, 2])


def test_single_trajectory_and_given_start_records(ur5e):
    q_true = _joint_lines(ur5e, 1, 40, np.random.default_rng(5))[0]
    poses = ur5e.fk(q_true)
    res = ur5e.ik_trajectory(poses, q0=q_true[0])
    assert res.q.shape == (40, 6) and res.start.shape == (6,)
    assert res.branch == -1 and res.branches == 0 and not res.backward
    np.testing.assert_array_equal(res.start, q_true[0])
    np.testing.assert_allclose(res.q, q_true, atol=1e-3)  # the same branch as the line


def test_turns_into_limits_against_brute_force():
    rng = np.random.default_rng(0)
    lower = np.array([-2 * np.pi, -np.pi, -3 * np.pi, -1.0])
    upper = np.array([2 * np.pi, np.pi, 2 * np.pi, 1.0])
    multi = np.array([True, False, True, False])
    K, T, n = 40, 30, 4
    start = rng.uniform(lower, upper, (K, n))
    paths = start[:, None] + np.cumsum(rng.normal(0, 0.4, (K, T, n)), axis=1)
    paths[:, 0] = start
    ok = rng.random((K, T)) < 0.9
    got = turns_into_limits(paths, ok, lower, upper, multi)
    centre = (lower + upper) / 2
    for k, j in itertools.product(range(K), range(n)):
        if not multi[j]:
            assert got[k, j] == 0
            continue
        best = None
        for turns in range(-4, 5):
            v = paths[k, :, j] + TURN * turns
            if not lower[j] <= v[0] <= upper[j]:
                continue
            count = int(np.sum((v >= lower[j]) & (v <= upper[j]) & ok[k]))
            offset = abs((v.max() + v.min()) / 2 - centre[j])
            if best is None or (count, -offset) > (best[0], -best[1]):
                best = (count, offset, turns)
        assert got[k, j] == best[2]


def test_distinct_solutions_against_brute_force():
    rng = np.random.default_rng(1)
    multi = np.array([True, True, False])
    groups = rng.uniform(-3, 3, (5, 3))
    B, S = 6, 20
    which = rng.integers(0, 5, (B, S))
    q = groups[which] + rng.normal(0, 1e-4, (B, S, 3))
    q[..., :2] += TURN * rng.integers(-1, 2, (B, S, 2))  # whole turns of the multi-turn joints
    ok = rng.random((B, S)) < 0.7
    cand, found = distinct_solutions(q, ok, multi, count=4)
    for b in range(B):
        firsts = []
        for s in range(S):
            if ok[b, s] and which[b, s] not in [which[b, f] for f in firsts]:
                firsts.append(s)
        firsts = firsts[:4]
        assert found[b] == len(firsts)
        np.testing.assert_array_equal(cand[b, :found[b]], q[b, firsts])


def test_best_branch_prefers_solved_then_room():
    lower, upper = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    T = 5
    paths = np.zeros((1, 3, T, 2))
    paths[0, 0] = 0.9  # solved everywhere, little room
    paths[0, 1] = 0.1  # solved everywhere, much room
    paths[0, 2] = 0.0  # the most room, but one sample unsolved
    ok = np.ones((1, 3, T), dtype=bool)
    ok[0, 2, 3] = False
    index, solved = best_branch(paths, ok, lower, upper)
    assert index.tolist() == [1] and solved.tolist() == [T]
    paths[0, 1, 2, 0] = 1.5  # outside the limits: no longer solved everywhere
    index, solved = best_branch(paths, ok, lower, upper)
    assert index.tolist() == [0] and solved.tolist() == [T]

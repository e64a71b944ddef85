"""UR5 kinematics against an independent float64 DH product; IK round trips, limits, aliases, singularity."""

import numpy as np
import pytest

from selgrasp.robot import ur5

DH = [(0.0, 0.089159, np.pi / 2), (-0.425, 0.0, 0.0), (-0.39225, 0.0, 0.0), (0.0, 0.10915, np.pi / 2),
      (0.0, 0.09465, -np.pi / 2), (0.0, 0.0823, 0.0)]  # FACTS.md section 3, (a, d, alpha)


def dh_reference(q):
    T = np.eye(4)
    for theta, (a, d, alpha) in zip(q, DH, strict=True):
        c, s, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        T = T @ np.array([[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s], [0, sa, ca, d], [0, 0, 0, 1]])
    return T


@pytest.fixture(scope="module")
def joints():
    return np.random.default_rng(0).uniform(-np.pi, np.pi, (300, 6))


def test_fk_matches_the_dh_table(joints):
    T = np.asarray(ur5.fk(joints[:20]))
    for q, T_q in zip(joints[:20], T, strict=True):
        np.testing.assert_allclose(T_q, dh_reference(q), atol=2e-6)


def test_ik_recovers_the_joints_and_every_solution_reaches_the_pose(joints):
    T = np.asarray(ur5.fk(joints))
    q, valid = map(np.asarray, ur5.ik(T, q_near=joints))
    assert q.shape == (300, 8, 6) and valid.shape == (300, 8)
    assert valid.any(axis=1).all() and not np.isnan(q[valid]).any()
    distance = np.where(valid, np.abs(q - joints[:, None]).max(axis=-1), np.inf).min(axis=1)
    assert distance.max() < 2e-3  # the generating joints are one of the branches
    T_back = np.stack([dh_reference(s) for s in q[valid]])
    T_want = np.repeat(T, valid.sum(axis=1), axis=0)
    assert np.abs(T_back[:, :3, 3] - T_want[:, :3, 3]).max() < 1e-4
    assert np.abs(T_back[:, :3, :3] - T_want[:, :3, :3]).max() < 1e-3


def test_branch_names_which_solution_the_joints_are(joints):
    q, valid = map(np.asarray, ur5.ik(np.asarray(ur5.fk(joints[:40])), q_near=joints[:40]))
    rows, branches = np.nonzero(valid)
    found = ur5.branch(q[rows, branches])
    assert found.shape == rows.shape and len(set(branches)) == 8
    assert np.mean(found == branches) > 0.97  # elsewhere two branches meet (near a singularity): either is it
    np.testing.assert_allclose(q[rows, found], q[rows, branches], atol=2e-2)


def test_out_of_reach_pose_has_no_solution():
    T = np.eye(4)
    T[:3, 3] = (1.5, 0.0, 0.3)
    _, valid = ur5.ik(T)
    assert not np.asarray(valid).any()


def test_joint_limits_and_aliases():
    q = np.array([-0.3, -1.2, 1.4, -0.8, 1.1, 0.4])
    T = np.asarray(ur5.fk(q))
    near = q + np.array([2 * np.pi, 0, 0, 0, 0, -2 * np.pi])  # both still inside +/- 2 pi
    sol, valid = map(np.asarray, ur5.ik(T, q_near=near))
    best, found, _ = map(np.asarray, ur5.closest(sol, valid, near))
    assert found and np.allclose(best, near, atol=2e-3)  # the 2 pi aliases nearest q_near, inside +/- 2 pi
    limits = ur5.JOINT_LIMITS.copy()
    limits[2] = (-0.5, 0.5)  # elbow: q3 = 1.4 and its aliases are now outside
    sol, valid = map(np.asarray, ur5.ik(T, q_near=q, joint_limits=limits))
    assert np.all(np.abs(sol[valid][:, 2]) <= 0.5)
    assert not np.any(np.all(np.isclose(sol[valid], q, atol=2e-3), axis=1))


def test_wrist_singularity_takes_q6_from_q_near():
    q = np.array([0.2, -1.0, 1.2, -0.5, 0.0, 0.7])  # sin q5 = 0: q4 and q6 act about one axis
    T = np.asarray(ur5.fk(q))
    sol, valid = map(np.asarray, ur5.ik(T, q_near=q))
    singular = valid & (np.abs(np.sin(sol[..., 4])) < 1e-4)
    assert singular.any()
    assert np.allclose(sol[singular][:, 5], q[5], atol=1e-5)
    for s in sol[valid]:
        np.testing.assert_allclose(dh_reference(s), T, atol=2e-4)


def test_closest_reports_no_solution_as_not_found():
    q = np.zeros((2, 8, 6))
    best, found, cost = map(np.asarray, ur5.closest(q, np.zeros((2, 8), bool), np.zeros(6)))
    assert not found.any() and np.isinf(cost).all()


def test_ik_rejects_bad_shapes():
    with pytest.raises(ValueError, match="T_base_flange"):
        ur5.ik(np.eye(3))
    with pytest.raises(ValueError, match="q_near"):
        ur5.ik(np.eye(4), q_near=np.zeros(5))


def test_joint_origins_end_at_the_flange_and_follow_the_dh_table():
    q = np.array([0.3, -1.2, 1.4, -0.8, 1.1, 0.4])
    origins = np.asarray(ur5.joint_origins(q), np.float64)
    assert origins.shape == (7, 3)
    np.testing.assert_allclose(origins[0], 0.0)
    np.testing.assert_allclose(origins[1], [0.0, 0.0, ur5.DH_D[0]], atol=1e-7)
    np.testing.assert_allclose(origins[-1], np.asarray(ur5.fk(q))[:3, 3], atol=1e-6)
    assert np.asarray(ur5.joint_origins(np.stack([q, q]))).shape == (2, 7, 3)


def test_numpy_batches_are_padded_so_new_sizes_reuse_a_compiled_kernel(joints):
    assert isinstance(ur5.fk(joints[:9]), np.ndarray)  # compiles the bucket of 16, the fewest rows
    before = ur5._fk._cache_size()
    for n in range(1, 17):
        T = np.asarray(ur5.fk(joints[:n]))
        assert T.shape == (n, 4, 4)
        np.testing.assert_allclose(T[-1], dh_reference(joints[n - 1]), atol=2e-6)  # the padding is cut off
    assert ur5._fk._cache_size() == before
    assert np.asarray(ur5.fk(joints[:0])).shape == (0, 4, 4)
    assert np.asarray(ur5.joint_origins(joints[:6].reshape(2, 3, 6))).shape == (2, 3, 7, 3)


def test_jax_and_traced_calls_match_numpy_ones(joints):
    import jax

    T = ur5.fk(joints[:5])
    assert isinstance(ur5.fk(jax.numpy.asarray(joints[:5])), jax.Array)  # JAX in, JAX out (unpadded)
    q_all, valid = ur5.ik(T, q_near=joints[:5])
    q, found, _ = ur5.closest(q_all, valid, joints[:5])

    @jax.jit
    def plan(T, q_near):
        q_all, valid = ur5.ik(T, q_near=q_near)
        return ur5.closest(q_all, valid, q_near)[:2] + (ur5.fk(q_near), ur5.joint_origins(q_near))

    q_jit, found_jit, T_jit, origins_jit = plan(T, joints[:5].astype(np.float32))
    np.testing.assert_allclose(np.asarray(q_jit), np.asarray(q), atol=1e-5)
    assert np.array_equal(np.asarray(found_jit), np.asarray(found)) and np.asarray(found).all()
    np.testing.assert_allclose(np.asarray(T_jit), T, atol=1e-6)
    np.testing.assert_allclose(np.asarray(origins_jit), np.asarray(ur5.joint_origins(joints[:5])), atol=1e-6)

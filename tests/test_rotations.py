"""Property tests for every rotation conversion pair, and for the skeleton's FK and heading."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from humanx_jax import rotations as R
from humanx_jax import skeleton as S

N = 512


@pytest.fixture(scope="module")
def quats():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(N, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    # include the hard cases: identity, 180-degree turns about each axis, tiny angles
    special = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1],
                        [np.cos(1e-7), np.sin(1e-7), 0, 0]], float)
    return np.concatenate([q, special]).astype(np.float32)


def _same_rotation(a, b, atol=1e-5):
    """Quaternions equal up to sign."""
    d = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    np.testing.assert_allclose(d, 1.0, atol=atol)


def test_quat_matrix_roundtrip_and_against_scipy(quats):
    m = np.asarray(R.quat_to_matrix(quats))
    ref = Rotation.from_quat(quats[:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(m, ref, atol=2e-6)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape),
                               atol=2e-6)
    _same_rotation(R.matrix_to_quat(m), quats)
    assert np.all(np.asarray(R.matrix_to_quat(m))[:, 0] >= 0)


def test_axis_angle_roundtrip(quats):
    aa = np.asarray(R.quat_to_axis_angle(quats))
    assert np.all(np.linalg.norm(aa, axis=-1) <= np.pi + 1e-5)
    _same_rotation(R.axis_angle_to_quat(aa), quats)
    ref = Rotation.from_rotvec(aa.astype(np.float64)).as_matrix()
    np.testing.assert_allclose(R.axis_angle_to_matrix(aa), ref, atol=2e-6)
    np.testing.assert_allclose(R.matrix_to_axis_angle(ref.astype(np.float32)),
                               Rotation.from_matrix(ref).as_rotvec(), atol=5e-4)
    # zero rotation is exact and finite
    np.testing.assert_array_equal(R.axis_angle_to_quat(jnp.zeros(3)), [1, 0, 0, 0])


def test_sixd_roundtrip_and_projection(quats):
    m = np.asarray(R.quat_to_matrix(quats))
    d6 = np.asarray(R.matrix_to_6d(m))
    assert d6.shape == (len(quats), 6)
    np.testing.assert_allclose(R.sixd_to_matrix(d6), m, atol=2e-6)
    _same_rotation(R.sixd_to_quat(R.quat_to_6d(quats)), quats)
    # any 6-vector maps to a proper rotation (det +1, orthonormal)
    rnd = np.random.default_rng(1).normal(size=(64, 6)).astype(np.float32)
    mm = np.asarray(R.sixd_to_matrix(rnd))
    np.testing.assert_allclose(np.linalg.det(mm), 1.0, atol=1e-5)


@pytest.mark.parametrize("order", ["ZYX", "XYZ", "YXZ", "ZXY", "XZY", "YZX"])
def test_euler_matches_intrinsic_scipy(order):
    ang = np.random.default_rng(2).uniform(-np.pi, np.pi, (100, 3)).astype(np.float32)
    ref = Rotation.from_euler(order.upper(), ang).as_matrix()  # upper case = intrinsic
    np.testing.assert_allclose(R.euler_to_matrix(ang, order), ref, atol=3e-6)
    with pytest.raises(ValueError):
        R.euler_to_matrix(ang, "XXW")


def test_mul_rotate_conj_consistent(quats):
    a, b = quats[:-1], quats[1:]
    v = np.random.default_rng(3).normal(size=(len(a), 3)).astype(np.float32)
    ab = R.quat_mul(a, b)
    np.testing.assert_allclose(R.quat_rotate(ab, v), R.quat_rotate(a, R.quat_rotate(b, v)),
                               atol=1e-5)
    np.testing.assert_allclose(R.quat_to_matrix(ab), R.quat_to_matrix(a) @ R.quat_to_matrix(b),
                               atol=1e-5)
    np.testing.assert_allclose(R.quat_rotate(R.quat_conj(a), R.quat_rotate(a, v)), v, atol=1e-5)
    np.testing.assert_allclose(R.quat_rotate(a, v), np.einsum("nij,nj->ni", R.quat_to_matrix(a), v),
                               atol=1e-5)


def test_yaw_helpers():
    yaw = np.linspace(-3, 3, 13).astype(np.float32)
    v = np.tile(np.array([[1.0, 2.0, 3.0]], np.float32), (13, 1))
    np.testing.assert_allclose(R.rotate_z(v, yaw), R.quat_rotate(R.yaw_to_quat(yaw), v), atol=1e-5)
    np.testing.assert_allclose(R.yaw_to_matrix(yaw), R.quat_to_matrix(R.yaw_to_quat(yaw)),
                               atol=1e-6)


def test_quat_between_slerp_angle():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(200, 3)).astype(np.float32)
    b = rng.normal(size=(200, 3)).astype(np.float32)
    q = R.quat_between(a, b)
    an = a / np.linalg.norm(a, axis=-1, keepdims=True)
    bn = b / np.linalg.norm(b, axis=-1, keepdims=True)
    np.testing.assert_allclose(R.quat_rotate(q, an), bn, atol=1e-5)
    # shortest arc: the angle equals the angle between the vectors
    np.testing.assert_allclose(R.quat_angle(q, R.quat_identity((200,))),
                               np.arccos(np.clip(np.sum(an * bn, -1), -1, 1)), atol=2e-3)
    opp = R.quat_between(jnp.array([1.0, 0, 0]), jnp.array([-1.0, 0, 0]))
    np.testing.assert_allclose(R.quat_rotate(opp, jnp.array([1.0, 0, 0])), [-1, 0, 0], atol=1e-6)
    qa, qb = (R.axis_angle_to_quat(jnp.array([0, 0, 0.2])),
              R.axis_angle_to_quat(jnp.array([0, 0, 1.0])))
    np.testing.assert_allclose(R.quat_to_axis_angle(R.quat_slerp(qa, qb, 0.5)), [0, 0, 0.6],
                               atol=1e-5)
    np.testing.assert_allclose(R.quat_slerp(qa, qb, 0.0), qa, atol=1e-6)


def test_fk_rest_pose_and_rigid_bones():
    off = S.rest_offsets(1.1)
    q = np.tile([1.0, 0, 0, 0], (22, 1)).astype(np.float32)
    pos, glob = S.forward_kinematics(q, S.REST_POSITIONS[0] * 1.1, off)
    np.testing.assert_allclose(pos, S.REST_POSITIONS * 1.1, atol=1e-6)
    rng = np.random.default_rng(5)
    qr = R.axis_angle_to_quat(jnp.asarray(rng.normal(scale=0.5, size=(30, 22, 3)), jnp.float32))
    p, _ = S.forward_kinematics(qr, np.zeros((30, 3), np.float32), off)
    p = np.asarray(p)
    for j in range(1, 22):
        lengths = np.linalg.norm(p[:, j] - p[:, S.PARENTS[j]], axis=-1)
        np.testing.assert_allclose(lengths, np.linalg.norm(off[j]), atol=1e-5)
    # a 90-degree turn of the root about +Z turns the left hip from +Y to -X
    qz = q.copy()
    qz[0] = np.asarray(R.yaw_to_quat(jnp.float32(np.pi / 2)))
    pz, _ = S.forward_kinematics(qz, np.zeros(3, np.float32), off)
    assert pz[1, 0] < -0.05 and abs(pz[1, 1]) < 0.02


def test_heading_and_height():
    assert abs(float(S.heading_yaw(S.REST_POSITIONS))) < 1e-6  # rest pose faces +X
    turned = np.asarray(R.rotate_z(jnp.asarray(S.REST_POSITIONS), 1.0))
    assert abs(float(S.heading_yaw(turned)) - 1.0) < 1e-5
    assert 1.6 < S.standing_height(S.REST_POSITIONS[None]) < 1.8
    assert abs(S.standing_height(S.REST_POSITIONS[None] * 1.1)
               - 1.1 * S.standing_height(S.REST_POSITIONS[None])) < 1e-3
    stand = S.standing_pose((1.0, 2.0), np.pi / 2)
    assert stand[20, 2] < 1.0 and stand[21, 2] < 1.0  # arms down
    assert abs(float(S.heading_yaw(stand)) - np.pi / 2) < 1e-4
    assert abs(stand[[10, 11], 2].min() - S.REST_POSITIONS[10, 2]) < 1e-5

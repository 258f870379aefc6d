"""Positions -> rotations IK: FK of the derived rotations reproduces the positions."""

from __future__ import annotations

import importlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.data import ik

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"
_ik = jax.jit(ik.rotations_from_positions)
_fk = jax.jit(S.forward_kinematics)
# Children of the two multi-child joints keep the rest geometry (up to a uniform scale); every
# other bone may have its own length.
_RIGID = {1, 2, 3, 12, 13, 14}


def fk_motion(T=64, seed=0, amplitude=1.2):
    """FK from random rotations (root included) with random single-child bone lengths."""
    rng = np.random.default_rng(seed)
    aa = rng.normal(size=(T, 22, 3)) * amplitude
    q = R.axis_angle_to_quat(jnp.asarray(aa, jnp.float32))
    off = S.rest_offsets(rng.uniform(0.8, 1.2))
    for c in range(1, 22):
        if c not in _RIGID:
            off[c] *= rng.uniform(0.7, 1.3)
    root = jnp.asarray(rng.normal(size=(T, 3)) * 2.0, jnp.float32)
    pos, glob = _fk(q, root, off)
    return np.asarray(pos), np.asarray(q), np.asarray(glob)


@pytest.mark.parametrize("seed", [0, 1])
def test_fk_of_ik_reproduces_fk_motions(seed):
    pos, _, _ = fk_motion(seed=seed)
    rot = _ik(pos)
    assert rot.shape == (64, 22, 4)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(rot), axis=-1), 1.0, atol=1e-5)
    rec, _ = _fk(rot, pos[:, 0], S.offsets_from_joints(pos))
    err = np.abs(np.asarray(rec) - pos).max()
    assert err < 1e-3, err   # metres; measured ~1e-6


def test_multi_child_joints_get_the_true_global_rotation():
    pos, q, glob = fk_motion(seed=2)
    rot = _ik(pos)
    _, g = _fk(rot, pos[:, 0], S.offsets_from_joints(pos))
    for j in (0, 9):  # pelvis and spine3 are fully determined by their three children
        m_true = np.asarray(R.quat_to_matrix(jnp.asarray(glob[:, j])))
        m_ik = np.asarray(R.quat_to_matrix(g[:, j]))
        assert np.abs(m_true - m_ik).max() < 1e-4, j
    # single-child joints: the child's bone direction matches; leaves are identity
    for j in ik.LEAVES:
        np.testing.assert_allclose(np.abs(np.asarray(rot)[:, j, 0]), 1.0, atol=1e-6)


def test_rest_pose_is_identity_and_yaw_is_root_only():
    rest = np.broadcast_to(S.REST_POSITIONS, (64, 22, 3)).copy()  # same shape: no recompile
    rot = np.asarray(_ik(rest))
    np.testing.assert_allclose(np.abs(rot[..., 0]), 1.0, atol=1e-5)
    # A rest pose turned by 1 rad about Z: the root is that yaw, every other joint identity.
    turned = np.asarray(R.rotate_z(jnp.asarray(rest), 1.0)) + np.array([1.0, 2.0, 0.0], np.float32)
    rot = np.asarray(_ik(turned))
    np.testing.assert_allclose(np.abs(rot[:, 1:, 0]), 1.0, atol=1e-5)
    ang = np.asarray(R.quat_angle(jnp.asarray(rot[:, 0]), R.yaw_to_quat(jnp.float32(1.0))))
    assert ang.max() < 2e-3  # float32 arccos near 1


def test_batched_leading_axes_match():
    p1, _, _ = fk_motion(seed=3)
    p2, _, _ = fk_motion(seed=4)
    both = np.asarray(_ik(np.stack([p1, p2])))
    np.testing.assert_allclose(both[0], np.asarray(_ik(p1)), atol=1e-6)
    np.testing.assert_allclose(both[1], np.asarray(_ik(p2)), atol=1e-6)
    with pytest.raises(ValueError, match="22, 3"):
        ik.rotations_from_positions(np.zeros((5, 21, 3), np.float32))


def test_real_cmu_bvh_positions():
    """Measured on these captures (BVH rigs differ from the SMPL template):
    FK with offsets_from_joints (template bone directions): mean 4-6 cm, max 7-11 cm, all of it
    from the pelvis/spine3 children not matching the template (every single-child bone's
    direction is matched); FK with the data's own offsets (ik.measure_offsets): mean 2.5-8 mm,
    max about 2 cm (the capture's pelvis/spine children are not rigid)."""
    if not CMU.exists():
        pytest.skip(f"{CMU} not present")
    try:
        bvh = importlib.import_module("humanx_jax.data.bvh")
    except ImportError:
        pytest.skip("humanx_jax.data.bvh not written yet")
    for name, fps in [("iclone/002_05.bvh", None), ("amc2bvh/18_01.bvh", 120.0)]:
        j = bvh.load_bvh(CMU / name, fps=fps).joints[:64]
        rot = _ik(j)
        assert np.isfinite(np.asarray(rot)).all()
        rec, _ = _fk(rot, j[:, 0], S.offsets_from_joints(j))
        rec = np.asarray(rec)
        err = np.linalg.norm(rec - j, axis=-1)
        assert err.mean() < 0.08 and err.max() < 0.15, (name, err.mean(), err.max())
        for c in range(1, 22):  # bone directions of single-child parents are matched
            p = S.PARENTS[c]
            if len(ik.CHILDREN[p]) == 1:
                a, b = rec[:, c] - rec[:, p], j[:, c] - j[:, p]
                cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
                assert cos.min() > 1 - 1e-5, (name, c)
        own, _ = _fk(rot, j[:, 0], ik.measure_offsets(j, rot))
        err_own = np.linalg.norm(np.asarray(own) - j, axis=-1)
        assert err_own.mean() < 0.01 and err_own.max() < 0.03, (name, err_own.mean(), err_own.max())
        assert err_own.mean() < 0.3 * err.mean()

"""Shared motion operations (humanx_jax.data.ops) on hand-made cases with known answers."""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from humanx_jax import rotations as R
from humanx_jax.data import ops
from humanx_jax.motion import Motion, MotionFormatError
from humanx_jax.skeleton import FOOT_JOINTS, REST_POSITIONS


def _standing(T, dx_per_frame=0.0, lift=0.0):
    """Rest pose repeated T frames, translated along +x by dx per frame and up by ``lift``."""
    j = np.tile(REST_POSITIONS, (T, 1, 1)).astype(np.float64)
    j[:, :, 0] += np.arange(T)[:, None] * dx_per_frame
    j[:, :, 2] += lift
    return j.astype(np.float32)


# ---------------------------------------------------------------- foot contacts / skating

def test_foot_contacts_shape_and_labels():
    j = _standing(10)
    c = np.asarray(ops.foot_contacts(j, 30.0))
    assert c.shape == (10, 4)
    assert np.all(c == 1.0)  # rest feet are low (ankle 0.08 < 0.12, foot 0.024 < 0.06) and still
    c = np.asarray(ops.foot_contacts(_standing(10, lift=0.2), 30.0))
    assert np.all(c == 0.0)


def test_foot_skating_known_slide():
    # The whole body slides 1 cm per frame at 30 fps (0.3 m/s < 0.5 m/s) with feet low: every foot
    # joint is in contact on every frame and slides exactly 1 cm.
    j = _standing(40, dx_per_frame=0.01)
    assert float(ops.foot_skating(j, 30.0)) == pytest.approx(0.01, abs=1e-6)
    # Diagonal slide: horizontal distance is the xy norm; vertical motion is ignored.
    j2 = j.copy()
    j2[:, :, 1] += np.arange(40)[:, None] * 0.01
    assert float(ops.foot_skating(j2, 30.0)) == pytest.approx(math.sqrt(2) * 0.01, abs=1e-6)


def test_foot_skating_zero_cases():
    assert float(ops.foot_skating(_standing(20), 30.0)) == pytest.approx(0.0, abs=1e-9)
    # Fast (1 m/s > 0.5 m/s): no contact -> 0, not a large number.
    assert float(ops.foot_skating(_standing(20, dx_per_frame=1.0 / 30), 30.0)) == 0.0
    # High feet: no contact.
    assert float(ops.foot_skating(_standing(20, 0.01, lift=0.5), 30.0)) == 0.0


def test_foot_skating_only_contact_joints_count():
    # Left foot planted, right foot sliding 1 cm/frame: mean over the 4 contacting joints'
    # (frame, joint) pairs = (0 + 0 + 1 + 1) / 4 cm.
    j = _standing(30)
    for f in (8, 11):
        j[:, f, 0] += np.arange(30) * 0.01
    assert float(ops.foot_skating(j, 30.0)) == pytest.approx(0.005, abs=1e-6)
    # Right foot lifted while sliding: only the planted left foot is in contact -> 0.
    j[:, 8, 2] += 0.3
    j[:, 11, 2] += 0.3
    assert float(ops.foot_skating(j, 30.0)) == pytest.approx(0.0, abs=1e-9)


def test_foot_skating_jit_and_batch():
    a = _standing(25, dx_per_frame=0.01)
    b = _standing(25, dx_per_frame=0.005)
    batch = jnp.stack([a, b])
    out = jax.jit(lambda x: ops.foot_skating(x, 30.0))(batch)
    assert out.shape == (2,)
    np.testing.assert_allclose(np.asarray(out), [0.01, 0.005], atol=1e-6)
    vm = jax.vmap(lambda x: ops.foot_skating(x, 30.0))(batch)
    np.testing.assert_allclose(np.asarray(vm), np.asarray(out), atol=1e-7)


def test_lowest_foot_height():
    j = _standing(5, lift=0.1)
    j[3, 10, 2] = -0.02  # one frame dips below the floor
    assert ops.lowest_foot_height(j) == pytest.approx(-0.02)
    # Non-foot joints below it do not count.
    j[2, 20, 2] = -1.0
    assert ops.lowest_foot_height(j) == pytest.approx(-0.02)


# ---------------------------------------------------------------- NaN gaps

def _linear_joints(T, J=3):
    t = np.arange(T, dtype=np.float64)[:, None, None]
    base = np.arange(J * 3, dtype=np.float64).reshape(1, J, 3)
    return (base + t * np.array([0.1, -0.2, 0.05])).astype(np.float32)


def test_fill_nan_gap_exact_for_linear_motion():
    j = _linear_joints(20)
    broken = j.copy()
    broken[6:9, 1, :] = np.nan      # 3-frame gap on joint 1
    broken[12, 2, 0] = np.nan       # a single coordinate also marks the point missing
    with pytest.warns(UserWarning, match=r"clipA.*4 frame"):
        filled, n = ops.fill_nan_gaps(broken, max_gap=5, name="clipA")
    assert n == 4
    np.testing.assert_allclose(filled, j, atol=1e-5)
    assert filled.dtype == np.float32


def test_fill_nan_no_nan_passthrough():
    j = _linear_joints(8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        filled, n = ops.fill_nan_gaps(j, name="x")
    assert n == 0
    np.testing.assert_array_equal(filled, j)


def test_fill_nan_long_gap_raises_with_name_and_frame():
    j = _linear_joints(30)
    j[10:17, 0, :] = np.nan  # 7 frames > max_gap 5
    with pytest.raises(MotionFormatError, match=r"clipB.*frame 10") as e:
        ops.fill_nan_gaps(j, max_gap=5, name="clipB")
    assert e.value.frame == 10
    # The same gap is fine with a larger max_gap.
    with pytest.warns(UserWarning):
        filled, n = ops.fill_nan_gaps(j, max_gap=7, name="clipB")
    assert n == 7
    np.testing.assert_allclose(filled, _linear_joints(30), atol=1e-5)


def test_fill_nan_edges():
    j = _linear_joints(20)
    short = j.copy()
    short[:2, 1] = np.nan      # 2 frames at the start: held from frame 2
    short[-1, 0] = np.nan      # last frame: held from frame -2
    with pytest.warns(UserWarning):
        filled, n = ops.fill_nan_gaps(short, max_gap=5, name="edge")
    assert n == 3
    np.testing.assert_allclose(filled[:2, 1], np.broadcast_to(j[2, 1], (2, 3)), atol=1e-6)
    np.testing.assert_allclose(filled[-1, 0], j[-2, 0], atol=1e-6)
    long_start = j.copy()
    long_start[:6, 2] = np.nan
    with pytest.raises(MotionFormatError, match=r"edge2.*start/end.*frame 0"):
        ops.fill_nan_gaps(long_start, max_gap=5, name="edge2")
    long_end = j.copy()
    long_end[13:, 0] = np.nan
    with pytest.raises(MotionFormatError, match=r"edge3.*frame 13"):
        ops.fill_nan_gaps(long_end, max_gap=5, name="edge3")


# ---------------------------------------------------------------- resample

def test_resample_count_formula():
    assert ops.resample_count(171, 60.0, 30.0) == 86
    assert ops.resample_count(303, 120.0, 30.0) == 76
    assert ops.resample_count(10, 30.0, 60.0) == 19
    assert ops.resample_count(1, 120.0, 30.0) == 1
    assert ops.resample_count(4, 120.0, 30.0) == 1


@pytest.mark.parametrize("src,dst", [(60.0, 30.0), (120.0, 30.0), (30.0, 60.0), (50.0, 30.0),
                                     (24.0, 30.0)])
def test_resample_linear_trajectory_exact(src, dst):
    T = 121
    t = np.arange(T) / src
    v = np.array([0.7, -0.3, 0.1])
    j = np.tile(REST_POSITIONS, (T, 1, 1)) + (t[:, None] * v)[:, None, :]
    m = ops.resample(Motion(j, fps=src, name="lin"), dst)
    n = math.floor((T - 1) * dst / src + 1e-9) + 1
    assert m.num_frames == n and m.fps == dst and m.name == "lin"
    tn = np.arange(n) / dst
    expect = REST_POSITIONS[None] + (tn[:, None] * v)[:, None, :]
    np.testing.assert_allclose(m.joints, expect, atol=1e-5)


def test_resample_same_fps_passthrough():
    m = Motion(_standing(7, 0.01), fps=30.0)
    out = ops.resample(m, 30.0)
    np.testing.assert_array_equal(out.joints, m.joints)
    assert out.num_frames == 7


def test_resample_rotations_slerp():
    # Rotation about z growing linearly in time: slerp at the new times is exact.
    T, src, dst = 9, 30.0, 60.0
    ang = np.linspace(0.0, 1.6, T)
    q = np.zeros((T, 22, 4), np.float32)
    q[..., 0] = 1.0
    q[:, 0] = np.asarray(R.yaw_to_quat(ang.astype(np.float32)))
    m = Motion(_standing(T), fps=src, rotations=q)
    out = ops.resample(m, dst)
    assert out.rotations.shape == (17, 22, 4)
    expect = np.asarray(R.yaw_to_quat(np.linspace(0.0, 1.6, 17).astype(np.float32)))
    np.testing.assert_allclose(out.rotations[:, 0], expect, atol=1e-5)
    np.testing.assert_allclose(out.rotations[:, 5], np.tile([1, 0, 0, 0], (17, 1)), atol=1e-6)


# ---------------------------------------------------------------- frames and floor

def test_y_up_to_z_up():
    p = np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    out = ops.y_up_to_z_up(p)
    assert isinstance(out, np.ndarray)
    np.testing.assert_allclose(out, [[1.0, -3.0, 2.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    # Same as rotating by the documented quaternion / matrix (a proper rotation).
    np.testing.assert_allclose(np.asarray(R.quat_rotate(ops.Y_UP_TO_Z_UP_QUAT, p)), out,
                               atol=1e-6)
    np.testing.assert_allclose(p @ ops.Y_UP_TO_Z_UP_MATRIX.T, out, atol=1e-6)
    assert np.linalg.det(ops.Y_UP_TO_Z_UP_MATRIX) == pytest.approx(1.0)
    # JAX in, JAX out.
    assert isinstance(ops.y_up_to_z_up(jnp.asarray(p)), jax.Array)


def test_rotate_frame_quat_matches_point_rotation():
    rng = np.random.default_rng(0)
    q = np.asarray(R.quat_normalize(rng.normal(size=(5, 4)).astype(np.float32)))
    v = rng.normal(size=(5, 3)).astype(np.float32)
    # Rotating in the Y-up frame and converting == converting and rotating with q'.
    lhs = ops.y_up_to_z_up(np.asarray(R.quat_rotate(q, v)))
    rhs = np.asarray(R.quat_rotate(ops.rotate_frame_quat(q), ops.y_up_to_z_up(v)))
    np.testing.assert_allclose(lhs, rhs, atol=1e-5)


def test_align_floor_and_center():
    j = _standing(20, dx_per_frame=0.01, lift=0.3)
    j[:, :, 1] += 2.0
    j[15:, :, 2] -= 0.5  # later frames lower: must not change the floor (first 10 frames only)
    m = ops.align_floor(Motion(j, name="f"))
    first = m.joints[:10][:, list(FOOT_JOINTS), 2]
    assert float(first.min()) == pytest.approx(0.0, abs=1e-6)
    assert float(m.joints[0, 0, 2]) == pytest.approx(REST_POSITIONS[0, 2] - 0.024, abs=1e-5)
    m2 = ops.align_floor(Motion(j), floor_offset=0.02)
    assert float(m2.joints[:10][:, list(FOOT_JOINTS), 2].min()) == pytest.approx(0.02, abs=1e-6)
    c = ops.center_xy(m)
    np.testing.assert_allclose(c.joints[0, 0, :2], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(c.joints[:, :, 2], m.joints[:, :, 2])
    np.testing.assert_allclose(c.joints[5, 0, 0] - c.joints[0, 0, 0], 0.05, atol=1e-6)


def test_motion_summary():
    j = _standing(31, dx_per_frame=0.01)
    s = ops.motion_summary(Motion(j, fps=30.0))
    assert s["frames"] == 31 and s["fps"] == 30.0 and s["joints"] == 22
    assert 1.6 < s["height"] < 1.8
    assert s["lowest_foot"] == pytest.approx(0.024, abs=1e-6)
    assert s["skating_mm"] == pytest.approx(10.0, abs=1e-3)
    assert s["nan"] is False
    j[3, 4] = np.nan
    s = ops.motion_summary(Motion(j))
    assert s["nan"] is True and math.isnan(s["skating_mm"])

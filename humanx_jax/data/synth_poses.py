"""The pose building blocks of the built-in synthetic set (:mod:`humanx_jax.data.synth`).

Host-side NumPy, vectorised over frames: joint indices of the limbs, eased ramps, windows and
keyframes, orthonormal frames, analytic two-bone IK and the rest frames of its limbs, blending
of points about a joint, and forward kinematics from global rotations. Everything here is
private to the synth modules (:mod:`~humanx_jax.data.synth_body`, the kind modules and
:mod:`~humanx_jax.data.synth_locomotion`); the public API is :mod:`humanx_jax.data.synth`.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from humanx_jax import rotations as R
from humanx_jax.skeleton import NUM_JOINTS, PARENTS, REST_POSITIONS

# Joint indices (HumanML3D order, see skeleton.JOINT_NAMES).
_PELVIS, _SPINE1, _SPINE2, _SPINE3, _NECK, _HEAD = 0, 3, 6, 9, 12, 15
_LEG = ((1, 4, 7, 10), (2, 5, 8, 11))           # hip, knee, ankle, foot; side 0 = left
_ARM = ((13, 16, 18, 20), (14, 17, 19, 21))     # collar, shoulder, elbow, wrist
_SIGN = (1.0, -1.0)                             # +1 left (+Y in the body frame), -1 right
_UP = np.array([0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------------------
# Small numeric helpers
# ------------------------------------------------------------------------------------------

@jax.jit
def _euler_zyx_jit(angles):
    return R.euler_to_matrix(angles, "ZYX")


@jax.jit
def _matrix_to_quat_jit(m):
    return R.matrix_to_quat(m)


def _bucketed(fn, x: np.ndarray) -> np.ndarray:
    """Run a jitted rotations.* function with the leading axis padded to a multiple of 64
    (so only a few shapes are ever compiled). x: (N, ...) -> (N, ...) float64."""
    n = x.shape[0]
    pad = max(64, -(-n // 64) * 64)
    buf = np.zeros((pad,) + x.shape[1:], np.float32)
    buf[:n] = x
    return np.asarray(fn(buf), np.float64)[:n]


def _euler(angles: np.ndarray) -> np.ndarray:
    """Intrinsic Z-Y-X (yaw, pitch, roll) angles (T, K, 3) -> matrices (T, K, 3, 3)."""
    return _bucketed(_euler_zyx_jit, angles)


def _yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """yaw (T,) -> (T, 3, 3) rotations about +Z."""
    a = np.zeros((len(yaw), 1, 3))
    a[:, 0, 0] = yaw
    return _euler(a)[:, 0]


def _smooth(x):
    """Quintic ease 0 -> 1 on [0, 1] (zero velocity and acceleration at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _ramp(t, t0, t1):
    """0 before t0, eased to 1 at t1. t: (T,)."""
    return _smooth((t - t0) / max(t1 - t0, 1e-6))


def _window(t, t0, t1, t2, t3):
    """Eased 0 -> 1 over [t0, t1], 1 until t2, eased back to 0 over [t2, t3]. t: (T,)."""
    return _ramp(t, t0, t1) * (1.0 - _ramp(t, t2, t3))


def _keys(t, times, values):
    """Eased piecewise interpolation through keyframes.

    t: (T,); times: K increasing key times; values: (K, D) (or (K,)). Before the first key the
    first value holds, after the last the last value. -> (T, D) (or (T,)).
    """
    times = np.asarray(times, np.float64)
    vals = np.asarray(values, np.float64)
    flat = vals.ndim == 1
    if flat:
        vals = vals[:, None]
    if len(times) == 1:
        out = np.broadcast_to(vals[0], (len(t), vals.shape[1])).copy()
    else:
        k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        span = np.maximum(times[k + 1] - times[k], 1e-6)
        u = _smooth((t - times[k]) / span)[:, None]
        out = vals[k] + (vals[k + 1] - vals[k]) * u
    return out[:, 0] if flat else out


def _keys_about(t, times, offsets, bump=(1.0, 0.6, 0.0)):
    """Like :func:`_keys` for offsets (K, 3) from a joint, interpolated as seen from the joint
    (see :func:`_blend_about`), so hand keyframes swing round the shoulder. -> (T, 3)."""
    times = np.asarray(times, np.float64)
    vals = np.asarray(offsets, np.float64)
    if len(times) == 1:
        return np.broadcast_to(vals[0], (len(t), 3)).copy()
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[k + 1] - times[k], 1e-6)
    u = _smooth((t - times[k]) / span)[:, None]
    b = np.broadcast_to(_unit(np.asarray(bump, np.float64)), (len(t), 3))
    return _blend_about(np.zeros((len(t), 3)), vals[k], vals[k + 1], u, b)


def _blend_about(center, a, b, w, bump):
    """Blend two points as seen from ``center``: directions by normalised lerp, distances
    linearly, so a hand going from hanging to raised swings round the shoulder instead of
    cutting through it. When the two directions are far apart the path bulges towards
    ``bump`` (a unit direction, e.g. forward-and-out), which also keeps opposite directions
    well defined. center, a, b, bump: (T, 3); w: (T, 1) in [0, 1]. -> (T, 3)."""
    ra, rb = a - center, b - center
    la = np.linalg.norm(ra, axis=-1, keepdims=True)
    lb = np.linalg.norm(rb, axis=-1, keepdims=True)
    ua, ub = ra / np.maximum(la, 1e-9), rb / np.maximum(lb, 1e-9)
    apart = np.clip(0.3 - np.sum(ua * ub, axis=-1, keepdims=True), 0.0, None)
    d = (1.0 - w) * ua + w * ub + (4.0 * w * (1.0 - w)) * apart * bump
    return center + _unit(d) * ((1.0 - w) * la + w * lb)


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _frame(a, b):
    """Orthonormal frames (columns a, b-orthogonalised, a x b). a, b: (..., 3) -> (..., 3, 3)."""
    e1 = _unit(a)
    e2 = _unit(b - np.sum(b * e1, axis=-1, keepdims=True) * e1)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def _apply(m, v):
    """m: (..., 3, 3), v: (..., 3) or (3,) -> (..., 3)."""
    v = np.asarray(v)
    if v.ndim == 1:
        return m @ v
    return (m @ v[..., None])[..., 0]


def _rot2(yaw: float, v) -> np.ndarray:
    """Rotate a 2-vector by a yaw angle (host-side step planning only)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _horizontal(v):
    out = np.array(v, np.float64, copy=True)
    out[..., 2] = 0.0
    return out


def _two_bone(root, target, pole, l1, l2, reach=0.995, soft=None, pole2=None):
    """Analytic two-bone IK.

    root, target, pole: (T, 3) (pole: the direction the middle joint is pushed away from the
    root-target line); l1, l2: bone lengths. The target distance is clamped to ``reach`` of the
    full length; with ``soft`` (a fraction < reach) distances beyond ``soft`` saturate smoothly
    towards ``reach`` instead (no snap to a straight limb when a target runs out of reach).
    pole2: (T, 3) secondary pole that takes over where ``pole`` is nearly along the limb.
    Returns (mid (T,3), end (T,3), hinge (T,3) unit normal of the limb plane).
    """
    d = target - root
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    u = d / np.maximum(dist, 1e-9)
    full = l1 + l2
    if soft is not None:
        d0, d1 = soft * full, reach * full
        over = np.maximum(dist - d0, 0.0)
        dist = np.where(dist > d0, d0 + (d1 - d0) * (1.0 - np.exp(-over / (d1 - d0))), dist)
    dc = np.clip(dist, abs(l1 - l2) + 1e-4, reach * full)
    p = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    if pole2 is not None:
        q = pole2 - np.sum(pole2 * u, axis=-1, keepdims=True) * u
        p = p + np.clip(0.6 - np.linalg.norm(p, axis=-1, keepdims=True), 0.0, None) * _unit(q)
    bad = np.linalg.norm(p, axis=-1) < 1e-6
    if np.any(bad):  # pole parallel to the limb: any perpendicular
        alt = np.cross(u[bad], np.array([0.0, 0.0, 1.0]))
        alt[np.linalg.norm(alt, axis=-1) < 1e-6] = np.array([1.0, 0.0, 0.0])
        p[bad] = alt
    p = _unit(p)
    cos_a = np.clip((l1 * l1 + dc * dc - l2 * l2) / (2.0 * l1 * dc), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    mid = root + l1 * (cos_a * u + sin_a * p)
    end = root + dc * u
    return mid, end, np.cross(u, p)


def _limb_rest(chain, pole0):
    """Rest frames of a two-bone chain (root, mid, end joint ids) for :func:`_two_bone` poses."""
    r, m, e = (REST_POSITIONS[i].astype(np.float64) for i in chain)
    u0 = _unit(e - r)
    p0 = _unit(pole0 - np.dot(pole0, u0) * u0)
    n0 = np.cross(u0, p0)
    return _frame(m - r, n0), _frame(e - m, n0)


_LEG_REST = [_limb_rest(c[:3], np.array([1.0, 0.0, 0.0])) for c in _LEG]
_ARM_REST = [_limb_rest(c[1:], np.array([-1.0, 0.0, 0.0])) for c in _ARM]


def _limb_rotations(root, mid, end, hinge, rest):
    """Global rotations (T,3,3) of the two bones of a limb placed by :func:`_two_bone`."""
    f1 = _frame(mid - root, hinge)
    f2 = _frame(end - mid, hinge)
    return f1 @ rest[0].T, f2 @ rest[1].T


def _fk(rot, root, off):
    """Numpy forward kinematics from global rotations. rot (T,22,3,3), root (T,3), off (22,3)."""
    pos = np.zeros(rot.shape[:2] + (3,))
    pos[:, 0] = root
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        pos[:, j] = pos[:, p] + _apply(rot[:, p], off[j])
    return pos

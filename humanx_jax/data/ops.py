"""Motion operations shared by every loader and by the representation.

Two kinds of function live here:

* array functions used as training features or evaluation metrics (:func:`foot_contacts`,
  :func:`foot_skating`, :func:`y_up_to_z_up`, :func:`rotate_frame_quat`) are written with
  ``jax.numpy`` so they also run inside ``jit``/``vmap``; they take NumPy input too;
* loader-side clean-up (:func:`fill_nan_gaps`, :func:`resample`, :func:`align_floor`,
  :func:`center_xy`, :func:`lowest_foot_height`, :func:`motion_summary`) runs once per file on the
  host with NumPy and returns NumPy arrays / :class:`~humanx_jax.motion.Motion` objects.

World frame: Z up, metres (see :mod:`humanx_jax.skeleton`).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import jax.numpy as jnp
import numpy as np

from humanx_jax import rotations as R
from humanx_jax.motion import Motion, MotionFormatError
from humanx_jax.skeleton import FOOT_JOINTS, standing_height

# Rotation taking a Y-up frame into the project's Z-up frame: +90 degrees about +X,
# (x, y, z) -> (x, -z, y). As a quaternion (w, x, y, z):
Y_UP_TO_Z_UP_QUAT = np.array([math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0], np.float32)
Y_UP_TO_Z_UP_MATRIX = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], np.float32)


def _xp(x):
    """NumPy for NumPy/list input, jax.numpy for JAX arrays (so host code stays on the host)."""
    return np if isinstance(x, (np.ndarray, list, tuple, float, int)) else jnp


# ----------------------------------------------------------------------------------------------
# Contacts and skating (jit-compatible)
# ----------------------------------------------------------------------------------------------

def foot_contacts(joints, fps: float = 30.0, height=(0.12, 0.06), speed: float = 0.5):
    """Binary foot contact labels from positions.

    joints: (..., T, 22, 3) world positions, Z up, floor at z=0.
    height: (ankle, foot) height thresholds in metres; speed: m/s threshold.
    A foot joint is in contact when it is below its height threshold and its speed (backward
    difference; frame 0 uses the forward one) is below ``speed``.
    Returns (..., T, 4) float32 for (L_ankle, L_foot, R_ankle, R_foot).
    """
    j = jnp.asarray(joints)[..., jnp.array(FOOT_JOINTS), :]
    vel = jnp.diff(j, axis=-3) * fps
    vel = jnp.concatenate([vel[..., :1, :, :], vel], axis=-3)
    spd = jnp.linalg.norm(vel, axis=-1)
    thr = jnp.array([height[0], height[1], height[0], height[1]], j.dtype)
    return ((j[..., 2] < thr) & (spd < speed)).astype(jnp.float32)


def foot_skating(joints, fps: float = 30.0, height=(0.12, 0.06), speed: float = 0.5):
    """Foot skating: mean horizontal slide of a foot joint per contact frame, in metres.

    joints: (..., T, 22, 3) world positions, Z up, floor at z=0, T >= 2.
    Contact labels come from :func:`foot_contacts` (same ``fps``, ``height``, ``speed``). For every
    frame t >= 1 and foot joint f (L_ankle, L_foot, R_ankle, R_foot) in contact at t, the slide is
    the xy distance the joint moved from frame t-1 to t; the result is the mean over all such
    (frame, joint) pairs, 0 when there is no contact. Callers report it in millimetres.
    Pure ``jax.numpy``: usable under ``jit``/``vmap`` as an evaluation metric.
    Returns (...,) float32.
    """
    j = jnp.asarray(joints, jnp.float32)
    c = foot_contacts(j, fps, height, speed)[..., 1:, :]                      # (..., T-1, 4)
    f = j[..., jnp.array(FOOT_JOINTS), :2]                                     # (..., T, 4, 2)
    slide = jnp.linalg.norm(f[..., 1:, :, :] - f[..., :-1, :, :], axis=-1)    # (..., T-1, 4)
    n = jnp.sum(c, axis=(-2, -1))
    return jnp.sum(c * slide, axis=(-2, -1)) / jnp.maximum(n, 1.0)


def lowest_foot_height(joints) -> float:
    """Lowest z of any foot joint (FOOT_JOINTS) over all frames. joints: (..., T, 22, 3) ->
    float."""
    j = np.asarray(joints)
    return float(np.min(j[..., list(FOOT_JOINTS), 2]))


# ----------------------------------------------------------------------------------------------
# Frames
# ----------------------------------------------------------------------------------------------

def y_up_to_z_up(points):
    """Rotate points from a Y-up frame into the Z-up world: (x, y, z) -> (x, -z, y).

    A proper rotation (+90 degrees about +X), so handedness and left/right are preserved.
    points: (..., 3) -> (..., 3). NumPy in, NumPy out; JAX in, JAX out.
    """
    xp = _xp(points)
    p = xp.asarray(points)
    return xp.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def rotate_frame_quat(quats, frame_quat=Y_UP_TO_Z_UP_QUAT):
    """Express rotations in a rotated world frame: ``q' = F q F*``.

    quats: (..., 4) (w, x, y, z) rotations written in the old frame (global or parent-relative,
    as long as their rest pose is converted by the same ``F``); frame_quat: (4,) the rotation
    taking the old frame into the new one (default: Y-up -> Z-up, matching :func:`y_up_to_z_up`).
    Returns (..., 4).
    """
    q = jnp.asarray(quats)
    f = jnp.broadcast_to(jnp.asarray(frame_quat, q.dtype), q.shape)
    return R.quat_mul(R.quat_mul(f, q), R.quat_conj(f))


def align_floor(motion: Motion, frames: int = 10, floor_offset: float = 0.0) -> Motion:
    """Translate a motion vertically so its lowest foot joint sits on the floor.

    The lowest foot joint (FOOT_JOINTS) over the first ``frames`` frames is moved to
    z = ``floor_offset`` (default 0, the HumanML3D/InterHuman convention). The first frames are
    used, not the whole clip, so a later jump or crouch does not change the floor.
    motion.joints: (T, 22, 3). Returns a new Motion (rotations are unchanged: a translation).
    """
    j = np.asarray(motion.joints, np.float64)
    head = j[: max(1, min(frames, len(j))), list(FOOT_JOINTS), 2]
    if not np.all(np.isfinite(head)):
        raise MotionFormatError(f"{motion.name or 'motion'}: NaN foot positions in the first "
                                f"{len(head)} frames; fill gaps before align_floor")
    shift = floor_offset - float(np.min(head))
    out = j.copy()
    out[..., 2] += shift
    return dataclasses.replace(motion, joints=out.astype(np.float32))


def center_xy(motion: Motion) -> Motion:
    """Translate horizontally so the first frame's pelvis is at x = y = 0.

    motion.joints: (T, 22, 3). Returns a new Motion.
    """
    j = np.asarray(motion.joints, np.float64)
    out = j.copy()
    out[..., :2] -= j[0, 0, :2]
    return dataclasses.replace(motion, joints=out.astype(np.float32))


# ----------------------------------------------------------------------------------------------
# Gaps and frame rate (loader side, NumPy)
# ----------------------------------------------------------------------------------------------

def _runs(mask: np.ndarray):
    """Start and stop (exclusive) indices of the True runs of a 1-D bool array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def fill_nan_gaps(joints, max_gap: int = 5, name: str = ""):
    """Fill short runs of missing (NaN) joint positions by linear interpolation.

    joints: (T, J, 3) (any J; a point with any NaN coordinate counts as missing).
    Per joint, every run of missing frames of length <= ``max_gap`` is filled: linearly between
    the valid frames around an inner gap, or by holding the nearest valid frame for a gap at the
    start or end of the clip. A longer gap (or a joint that is never valid) raises
    :class:`MotionFormatError` naming ``name`` and the first frame of that gap; the exception has
    an attribute ``frame`` with that frame index (loaders use it to report a line number).
    A ``warnings.warn`` says how many frames of ``name`` were filled.
    Returns (filled (T, J, 3) float32, n_filled_frames: number of frames that had any NaN).
    """
    j = np.array(joints, np.float64, copy=True)
    if j.ndim != 3:
        raise MotionFormatError(f"{name or 'motion'}: joints must be (T, J, 3), got {j.shape}")
    T = j.shape[0]
    bad = ~np.all(np.isfinite(j), axis=-1)                    # (T, J)
    frames_bad = np.any(bad, axis=1)
    n_filled = int(np.sum(frames_bad))
    if n_filled == 0:
        return j.astype(np.float32), 0
    label = name or "motion"
    t = np.arange(T, dtype=np.float64)
    worst = None  # (first frame, length, joint) of the earliest gap that is too long
    for k in np.flatnonzero(np.any(bad, axis=0)):
        miss = bad[:, k]
        good = ~miss
        starts, stops = _runs(miss)
        for s, e in zip(starts, stops):
            edge = s == 0 or e == T
            if (e - s) > max_gap or not np.any(good):
                if worst is None or s < worst[0]:
                    worst = (int(s), int(e - s), int(k), bool(edge))
        if worst is not None:
            continue
        for c in range(j.shape[2]):
            # np.interp holds the end values outside the valid range: the rule for edge gaps.
            j[miss, k, c] = np.interp(t[miss], t[good], j[good, k, c])
    if worst is not None:
        s, n, k, edge = worst
        where = "at the start/end of the clip " if edge else ""
        err = MotionFormatError(
            f"{label}: joint {k} is missing (NaN) for {n} frames {where}from frame {s} "
            f"(frames {s}..{s + n - 1}); at most max_gap={max_gap} frames can be filled")
        err.frame = s
        raise err
    warnings.warn(f"{label}: filled {n_filled} frame(s) with missing (NaN) joint positions by "
                  f"interpolation (gaps of at most {max_gap} frames)", stacklevel=2)
    return j.astype(np.float32), n_filled


def resample_count(num_frames: int, src_fps: float, fps: float) -> int:
    """Frames after resampling: floor((T - 1) * fps / src_fps) + 1 (T >= 1)."""
    return int(math.floor((num_frames - 1) * fps / src_fps + 1e-6)) + 1


def resample(motion: Motion, fps: float) -> Motion:
    """Resample a motion to ``fps`` frames per second.

    New frame i is at time i / fps, for i < floor((T-1) * fps / src_fps) + 1, so the clip never
    extends past its last source frame. Positions are interpolated linearly, rotations
    (motion.rotations (T, 22, 4), if any) by slerp between the two nearest source frames. Works
    for up- and downsampling; equal rates pass through unchanged. Integer downsampling
    (60->30, 120->30) picks source frames exactly (no low-pass filter: mocap at 60/120 fps has
    little energy above 15 Hz).
    motion.joints: (T, 22, 3). Returns a new Motion at ``fps``.
    """
    src = float(motion.fps)
    fps = float(fps)
    if fps <= 0 or src <= 0:
        raise ValueError(f"{motion.name or 'motion'}: fps must be positive (src {src}, dst {fps})")
    if abs(src - fps) < 1e-9:
        return motion
    T = motion.num_frames
    n = resample_count(T, src, fps)
    pos = np.arange(n, dtype=np.float64) * (src / fps)       # fractional source frame
    pos = np.minimum(pos, T - 1)
    i0 = np.floor(pos + 1e-9).astype(np.int64)
    i0 = np.minimum(i0, T - 1)
    i1 = np.minimum(i0 + 1, T - 1)
    w = np.clip(pos - i0, 0.0, 1.0)
    j = np.asarray(motion.joints, np.float64)
    joints = j[i0] * (1.0 - w)[:, None, None] + j[i1] * w[:, None, None]
    rot = None
    if motion.rotations is not None:
        q = np.asarray(motion.rotations, np.float32)
        tw = np.broadcast_to(w[:, None].astype(np.float32), (n, q.shape[1]))
        rot = np.asarray(R.quat_slerp(q[i0], q[i1], tw), np.float32)
    return dataclasses.replace(motion, joints=joints.astype(np.float32), rotations=rot, fps=fps)


# ----------------------------------------------------------------------------------------------
# Summary
# ----------------------------------------------------------------------------------------------

def motion_summary(motion: Motion) -> dict:
    """Plain-number summary of a motion for ``humanx data check`` and reports.

    Keys: ``frames`` (int), ``fps`` (float), ``joints`` (int, 22), ``height`` (m, standing height
    from bone lengths), ``lowest_foot`` (m, lowest foot joint over the clip), ``skating_mm``
    (mean foot slide per contact frame, mm, at the motion's fps), ``nan`` (bool, any NaN).
    """
    j = np.asarray(motion.joints, np.float32)
    has_nan = bool(np.isnan(j).any())
    if has_nan or len(j) < 2:
        skate = float("nan")
    else:
        skate = float(foot_skating(j, motion.fps)) * 1000.0
    return {
        "frames": int(j.shape[0]),
        "fps": float(motion.fps),
        "joints": int(j.shape[1]),
        "height": float("nan") if has_nan else float(standing_height(j)),
        "lowest_foot": float(np.nanmin(j[:, list(FOOT_JOINTS), 2])) if len(j) else float("nan"),
        "skating_mm": skate,
        "nan": has_nan,
    }

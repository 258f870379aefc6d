"""Motion operations shared by every loader and by the representation.

Two kinds of function live here:

* array functions used as training features or evaluation metrics (:func:`foot_contacts`,
  :func:`foot_skating` and their any-body forms :func:`point_contacts`, :func:`point_skating`,
  :func:`y_up_to_z_up`, :func:`rotate_frame_quat`) are written with
  ``jax.numpy`` so they also run inside ``jit``/``vmap``; they take NumPy input too;
* loader-side clean-up (:func:`fill_nan_gaps`, :func:`complete_range`,
  :func:`repair_discontinuities`, :func:`resample`, :func:`align_floor`, :func:`center_xy`,
  :func:`lowest_foot_height`, :func:`motion_summary`) runs once per file on the host with NumPy
  and returns NumPy arrays / :class:`~humanx_jax.motion.Motion` objects.

The one physical bound on how far a person moves between two frames is
:data:`MAX_FRAME_DISPLACEMENT` (metres per 30 fps frame; :func:`displacement_bound` scales it to a
source's own frame rate). Every loader checks it, before resampling, with
:func:`repair_discontinuities`.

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
from humanx_jax.skeleton import FOOT_JOINTS, FPS, standing_height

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

def foot_contacts(joints, fps: float = FPS, height=(0.12, 0.06), speed: float = 0.5):
    """Binary foot contact labels from positions.

    joints: (..., T, 22, 3) world positions, Z up, floor at z=0.
    height: (ankle, foot) height thresholds in metres; speed: m/s threshold.
    A foot joint is in contact when it is below its height threshold and its speed (backward
    difference; frame 0 uses the forward one) is below ``speed`` (:func:`point_contacts` of the
    four foot joints).
    Returns (..., T, 4) float32 for (L_ankle, L_foot, R_ankle, R_foot).
    """
    feet = jnp.asarray(joints)[..., jnp.array(FOOT_JOINTS), :]
    return point_contacts(feet, fps, (height[0], height[1], height[0], height[1]), speed)


def point_contacts(points, fps: float = FPS, height=(0.12, 0.06, 0.12, 0.06),
                   speed: float = 0.5):
    """Binary contact labels of P foot points (any body: the person's foot joints, a robot's).

    points: (..., T, P, 3) world positions, Z up, floor at z=0; height: (P,) height thresholds
    in metres; speed: m/s threshold. A point is in contact when it is below its threshold and
    its speed (backward difference; frame 0 uses the forward one) is below ``speed``.
    Returns (..., T, P) float32.
    """
    j = jnp.asarray(points)
    vel = jnp.diff(j, axis=-3) * fps
    vel = jnp.concatenate([vel[..., :1, :, :], vel], axis=-3)
    spd = jnp.linalg.norm(vel, axis=-1)
    thr = jnp.asarray(height, j.dtype)
    return ((j[..., 2] < thr) & (spd < speed)).astype(jnp.float32)


def foot_skating(joints, fps: float = FPS, height=(0.12, 0.06), speed: float = 0.5):
    """Foot skating: mean horizontal slide of a foot joint per contact frame, in metres.

    joints: (..., T, 22, 3) world positions, Z up, floor at z=0, T >= 2.
    Contact labels come from :func:`foot_contacts` (same ``fps``, ``height``, ``speed``). For every
    frame t >= 1 and foot joint f (L_ankle, L_foot, R_ankle, R_foot) in contact at t, the slide is
    the xy distance the joint moved from frame t-1 to t; the result is the mean over all such
    (frame, joint) pairs, 0 when there is no contact (:func:`point_skating` of the four foot
    joints). Callers report it in millimetres.
    Pure ``jax.numpy``: usable under ``jit``/``vmap`` as an evaluation metric.
    Returns (...,) float32.
    """
    feet = jnp.asarray(joints, jnp.float32)[..., jnp.array(FOOT_JOINTS), :]
    return point_skating(feet, fps, (height[0], height[1], height[0], height[1]), speed)


def point_skating(points, fps: float = FPS, height=(0.12, 0.06, 0.12, 0.06),
                  speed: float = 0.5):
    """Skating of P foot points: mean xy slide from the previous frame per (frame t >= 1, point
    in contact at t) (contact: :func:`point_contacts`), 0 when there is no contact; metres.
    points: (..., T, P, 3), T >= 2; height: (P,) m. Returns (...,) float32."""
    j = jnp.asarray(points, jnp.float32)
    c = point_contacts(j, fps, height, speed)[..., 1:, :]                     # (..., T-1, P)
    f = j[..., :2]                                                             # (..., T, P, 2)
    slide = jnp.linalg.norm(f[..., 1:, :, :] - f[..., :-1, :, :], axis=-1)    # (..., T-1, P)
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


def fill_nan_gaps(joints, max_gap: int = 5, name: str = "", first_frame: int = 0):
    """Fill short runs of missing (NaN) joint positions by linear interpolation.

    joints: (T, J, 3) (any J; a point with any NaN coordinate counts as missing).
    Per joint, every run of missing frames of length <= ``max_gap`` is filled: linearly between
    the valid frames around an inner gap, or by holding the nearest valid frame for a gap at the
    start or end of the clip. A longer gap (or a joint that is never valid) raises
    :class:`MotionFormatError` naming ``name`` and the first frame of that gap; the exception has
    an attribute ``frame`` with that frame index (loaders use it to report a line number).
    A ``warnings.warn`` says how many frames of ``name`` were filled. first_frame: the file's
    number of row 0 (when ``joints`` is a slice of a clip), added to every frame reported.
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
        s += int(first_frame)
        where = "at the start/end of the clip " if edge else ""
        err = MotionFormatError(
            f"{label}: joint {k} is missing (NaN) for {n} frames {where}from frame {s} "
            f"(frames {s}..{s + n - 1}); at most max_gap={max_gap} frames can be filled")
        err.frame = s
        raise err
    warnings.warn(f"{label}: filled {n_filled} frame(s) with missing (NaN) joint positions by "
                  f"interpolation (gaps of at most {max_gap} frames)", stacklevel=2)
    return j.astype(np.float32), n_filled


# ----------------------------------------------------------------------------------------------
# Missing edges and discontinuities (loader side, NumPy)
# ----------------------------------------------------------------------------------------------

# The physical bound: no person moves more than this between two frames at 30 fps (15 m/s).
MAX_FRAME_DISPLACEMENT = 0.5
# Leading/trailing frames cut off from the rest of a clip by a jump are trimmed when there are at
# most this many seconds of them (a bind frame, an origin frame); a longer piece is an error.
MAX_EDGE_OUTLIER_SECONDS = 0.5


class DiscontinuityError(MotionFormatError):
    """A jump that cannot be repaired. ``frame``: the first frame after it (file numbering),
    ``distance``: how far the body moved into that frame (m)."""

    def __init__(self, message: str, frame: int, distance: float):
        super().__init__(message)
        self.frame = int(frame)
        self.distance = float(distance)


class FrameRepairWarning(UserWarning):
    """A loader trimmed or interpolated frames. ``source``: the file (or file and person);
    ``events``: tuple of dicts, each with ``kind`` ("discontinuity" or "missing"), ``action``
    ("trimmed" or "interpolated"), ``frames`` ([first, last], file numbering) and, for a
    discontinuity, ``frame`` (first frame after the jump), ``distance_m`` and ``bound_m``."""

    def __init__(self, message: str, source: str = "", events=()):
        super().__init__(message)
        self.source = str(source)
        self.events = tuple(events)


@dataclasses.dataclass(frozen=True)
class Repair:
    """What :func:`repair_discontinuities` found. start, stop: the frames kept, ``[start,
    stop)`` of the input; replaced: (T,) bool, frames rebuilt by interpolation; events: tuple of
    dicts as :class:`FrameRepairWarning` has them; joints: (T, 22, 3) the input with the
    replaced frames interpolated (rows outside ``[start, stop)`` are the input's)."""

    joints: np.ndarray
    start: int
    stop: int
    replaced: np.ndarray
    events: tuple


def displacement_bound(fps: float) -> float:
    """:data:`MAX_FRAME_DISPLACEMENT` (metres per 30 fps frame) for one frame at ``fps``."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return MAX_FRAME_DISPLACEMENT * 30.0 / float(fps)


def frame_displacement(joints) -> np.ndarray:
    """How far the body moves into each frame: the median over joints of each joint's
    displacement from the previous frame (one joint's glitch, e.g. a knee flipping about its hip,
    does not count as the person moving). joints: (T, J, 3) metres -> (T - 1,) float64, entry
    t - 1 for the step from frame t - 1 to frame t."""
    j = np.asarray(joints, np.float64)
    if len(j) < 2:
        return np.zeros(0)
    return np.median(np.linalg.norm(np.diff(j, axis=0), axis=-1), axis=1)


def find_discontinuities(joints, fps: float, first_frame: int = 0) -> list[tuple[int, float]]:
    """Frames the body jumps into: [(frame, distance_m)] where :func:`frame_displacement` exceeds
    :func:`displacement_bound` at ``fps``. joints: (T, J, 3) metres, finite. first_frame: the
    file's number of row 0 (added to the frames)."""
    d = frame_displacement(joints)
    bad = np.flatnonzero(d > displacement_bound(fps))
    return [(int(t) + 1 + int(first_frame), float(d[t])) for t in bad]


def complete_range(joints, *rows) -> tuple[int, int]:
    """``(start, stop)``: from the first to one past the last frame in which ``joints`` (T, J, 3)
    and every array of ``rows`` ((T, ...) each, e.g. rotations) are all finite; (0, 0) when no
    frame is. Frames outside are the leading/trailing frames without the person."""
    ok = np.isfinite(np.asarray(joints, np.float64)).reshape(len(joints), -1).all(axis=1)
    for r in rows:
        if r is not None:
            ok &= np.isfinite(np.asarray(r, np.float64)).reshape(len(r), -1).all(axis=1)
    idx = np.flatnonzero(ok)
    return (0, 0) if len(idx) == 0 else (int(idx[0]), int(idx[-1]) + 1)


def _frames_text(a: int, b: int) -> str:
    return f"frame {a}" if a == b else f"frames {a}..{b}"


def repair_discontinuities(joints, fps: float, max_gap: int = 5, name: str = "",
                           first_frame: int = 0) -> Repair:
    """Find jumps faster than the physical bound and handle them; raise for the ones that
    cannot be handled.

    joints: (T, J, 3) metres at the source rate ``fps`` (before resampling), finite. A jump is a
    step whose :func:`frame_displacement` exceeds :func:`displacement_bound` (``fps``); the
    jumps cut the clip into pieces. First, between two pieces longer than ``max_gap``, a run of
    at most ``max_gap`` frames is an excursion (a teleport and back) and is rebuilt by linear
    interpolation, as a NaN gap would be, when the bridge itself stays under the bound. Then
    pieces at the start or the end of at most :data:`MAX_EDGE_OUTLIER_SECONDS` (and shorter
    than what is left) are trimmed: a bind frame, a frame at the origin. Any other jump raises
    :class:`DiscontinuityError` naming ``name``, the frame and the distance. first_frame: the
    file's number of row 0, used in every frame reported. Pure: warns nothing (the loaders do).
    -> :class:`Repair`.
    """
    j = np.asarray(joints, np.float64)
    T = len(j)
    label = name or "motion"
    bound = displacement_bound(fps)
    d = frame_displacement(j)
    jumps = np.flatnonzero(d > bound) + 1                      # frames the body jumps into
    replaced = np.zeros(T, bool)
    if len(jumps) == 0:
        return Repair(j.astype(np.float32), 0, T, replaced, ())
    cuts = [0, *[int(t) for t in jumps], T]
    pieces = [(cuts[i], cuts[i + 1]) for i in range(len(cuts) - 1)]   # [a, b) each
    max_edge = max(1, int(round(MAX_EDGE_OUTLIER_SECONDS * fps)))
    f0 = int(first_frame)
    events = []

    def event(action, a, b, at):
        return {"kind": "discontinuity", "action": action, "frames": [a + f0, b - 1 + f0],
                "frame": at + f0, "distance_m": round(float(d[at - 1]), 4),
                "bound_m": round(bound, 4), "fps": float(fps)}

    # Interior first: a run of at most max_gap frames between two longer pieces, whose ends
    # bridge under the bound, is an excursion (a teleport and back): interpolate it.
    long_ = [k for k, (a, b) in enumerate(pieces) if b - a > max_gap]
    for k0, k1 in zip(long_[:-1], long_[1:]):
        a, b = pieces[k0][1], pieces[k1][0]                    # the run [a, b) between them
        if not 0 < b - a <= max_gap:
            continue
        bridge = np.median(np.linalg.norm(j[b] - j[a - 1], axis=-1)) / (b - a + 1)
        if bridge > bound:
            continue
        w = (np.arange(a, b) - (a - 1)) / (b - a + 1.0)
        j[a:b] = j[a - 1] + w[:, None, None] * (j[b] - j[a - 1])
        replaced[a:b] = True
        events.append(event("interpolated", a, b, a))
    left = [(a, b) for a, b in pieces if not replaced[a:b].all()]
    merged = [list(left[0])]
    for a, b in left[1:]:
        if a > merged[-1][1] and replaced[merged[-1][1]:a].all():   # only rebuilt between
            merged[-1][1] = b
        else:
            merged.append([a, b])
    pieces = [tuple(p) for p in merged]
    # Then the ends: leading and trailing pieces are trimmed while short (and less than what
    # remains): a bind frame, an origin frame.
    start, stop = 0, T
    while (len(pieces) > 1 and pieces[0][1] - start <= max_edge
           and pieces[0][1] - start < stop - pieces[0][1]):
        a, b = pieces.pop(0)
        events.append(event("trimmed", start, b, b))
        start = b
    while (len(pieces) > 1 and stop - pieces[-1][0] <= max_edge
           and stop - pieces[-1][0] < pieces[-1][0] - start):
        a, b = pieces.pop()
        events.append(event("trimmed", a, stop, a))
        stop = a
    if len(pieces) > 1:
        at = pieces[1][0]
        raise DiscontinuityError(
            f"{label}: discontinuity at frame {at + f0}: the body jumps {d[at - 1]:.2f} m in "
            f"one frame (bound {bound:.3g} m per frame at {fps:g} fps); it is neither at an "
            f"end of the clip (at most {max_edge} frames are trimmed there) nor an excursion of "
            f"at most max_gap={max_gap} frames that comes back (those are interpolated)",
            at + f0, d[at - 1])
    events.sort(key=lambda e: e["frames"][0])
    return Repair(j.astype(np.float32), start, stop, replaced, tuple(events))


def describe_events(events) -> str:
    """One line per kind of repair, for warnings: e.g. "trimmed frame 0 (a jump of 2.51 m into
    frame 1, bound 0.25 m per frame at 60 fps)". events: dicts as in :class:`Repair`."""
    parts = []
    for e in events:
        a, b = e["frames"]
        if e["kind"] == "missing":
            parts.append(f"trimmed {_frames_text(a, b)} (no person: missing joints)")
        elif e["kind"] == "partner":
            parts.append(f"kept {_frames_text(a, b)}, the frames where both people are")
        else:
            parts.append(f"{e['action']} {_frames_text(a, b)} (a jump of {e['distance_m']:.2f} m "
                         f"into frame {e['frame']}, bound {e['bound_m']:.3g} m per frame at "
                         f"{e['fps']:g} fps)")
    return "; ".join(parts)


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

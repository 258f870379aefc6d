"""Where is the floor, and which way is up? Estimated from a motion stream itself.

A depth-camera client (Kinect, Nuitrack) sends joints in its own frame: the floor a metre or
more below the origin, the up axis tilted with the camera, feet often missing. This module finds
the up direction ``u`` (unit, in the input frame) and the floor height ``f`` (the floor is the
plane ``u . x = f``) from the joints alone, and makes the rigid transform into the project frame
(Z up, floor at z = 0): ``x' = R x + t`` with ``R`` the smallest rotation taking ``u`` to +Z (yaw
is left as it is) and ``t = (0, 0, -f)``.

The floor convention is the loaders' (``data.ops.align_floor``): the lowest foot joint (10, 11)
of a standing person is at z = 0.

How (all NumPy, pure functions; joints ``(T, 22, 3)`` with NaN rows where a joint is missing):

1. **Body axis** (:func:`body_axis`): per frame, from the support point (the middle of the
   ankles and feet that are present; an ankle alone is moved forward to the middle of its foot)
   to the body's mass centre (a mass-weighted mean of the present joints); knees, then the
   pelvis-to-neck direction when no ankle or foot is present. Its robust mean over frames (the
   frames more than 15 degrees off the median dropped: bows, falls) is the first estimate of up:
   within about 1 degree on the built-in set, 1-4 degrees on CMU captures (people lean).
2. **Floor contacts** (:func:`floor_points`): per frame the lowest foot point along that up (a
   foot joint as is, an ankle lowered by the ankle height, learned from frames where both are
   seen, else :data:`ANKLE_HEIGHT`; knees by the standing knee height), kept where it is still
   (slower than :data:`CONTACT_SPEED`: a foot on the floor).
3. **Floor plane** (:func:`fit_up`): the normal of the contact points, a least-squares plane fit
   with outliers dropped, regularised towards the body axis where the contacts do not span the
   floor (a person standing still constrains little, one walking about pins the plane down).
4. **Height**: the median contact height along the final up (low percentile without contacts).

:func:`estimate` does this over a clip (``humanx react``); the stream functions
(:func:`stream_start`, :func:`stream_observe`) over the first :data:`LOCK_FRAMES` usable frames
(re-estimated every few frames, the estimate used at once), then locked and refined every
:data:`REFRESH_FRAMES` frames from the last :data:`WINDOW_FRAMES`, an exponential update
(:data:`REFRESH_GAIN`) that rejects candidates far from the current estimate.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humanx_jax.skeleton import FPS, NUM_JOINTS, REST_POSITIONS

ANKLE_JOINTS = (7, 8)
FOOT_JOINTS = (10, 11)
KNEE_JOINTS = (4, 5)
# Default height (m) of an ankle joint above the floor when its foot joint was never seen: the
# built-in set has 0.05-0.06, CMU captures 0.03-0.045.
ANKLE_HEIGHT = 0.05
# Standing knee height above the floor per metre of thigh (hip -> knee), from the rest pose.
_THIGH = float(np.linalg.norm(REST_POSITIONS[1] - REST_POSITIONS[4]))
KNEE_HEIGHT_PER_THIGH = float(REST_POSITIONS[4, 2] - REST_POSITIONS[10, 2]) / _THIGH
FOOT_FORWARD = 0.06       # m: the middle of a foot in front of its ankle (an ankle alone)
CONTACT_SPEED = 0.3       # m/s: a lowest foot point slower than this is on the floor
AXIS_OUTLIER_DEG = 15.0   # body axes this far from their median are not used
PLANE_OUTLIER = 0.03      # m: contact points this far from the fitted plane are dropped
# Regularisation of the plane fit towards the body axis (m^2 x contacts): the body axis counts
# like a spread of sqrt(PRIOR / n) m of n contact points.
PLANE_PRIOR = 0.9
LEVEL_TOLERANCE_DEG = 3.0  # an estimated tilt below this is taken as level (see estimate())
# A whole capture (``humanx react``) comes through the project's loaders, which make it Z-up with
# its floor at 0 (BVH always): it is only changed when clearly off. On the 31 level CMU captures
# the estimator's worst tilt is 5.8 degrees (dance, sideways dribbling: a lean the foot points do
# not pin down) and its worst floor 8.4 cm (dance on the toes) from the loaders'.
CLIP_LEVEL_TOLERANCE_DEG = 8.0
CLIP_FLOOR_TOLERANCE = 0.1
LOCK_FRAMES = 60           # usable frames of the first estimate (2 s), then locked
ESTIMATE_EVERY = 5         # until then: re-estimated at each of the first 5 frames, then every 5th
WINDOW_FRAMES = 300        # frames of a refresh estimate (10 s)
REFRESH_FRAMES = 30        # frames between refreshes after locking
REFRESH_GAIN = 0.2         # exponential update per refresh (time constant ~5 s)
REFRESH_MAX_DEG = 10.0     # refresh candidates further off than this are rejected ...
REFRESH_MAX_FLOOR = 0.15   # ... or whose floor is this far (m) from the current one
MAX_FLOOR = 100.0          # m: a floor height beyond this is refused as a setting

# Rough segment masses (fractions) lumped at the joints, for the mass centre.
_MASS = np.zeros(NUM_JOINTS)
for _i, _w in {0: 0.11, 1: 0.10, 2: 0.10, 3: 0.08, 4: 0.05, 5: 0.05, 6: 0.08, 7: 0.015,
               8: 0.015, 9: 0.10, 10: 0.01, 11: 0.01, 12: 0.03, 13: 0.03, 14: 0.03, 15: 0.07,
               16: 0.03, 17: 0.03, 18: 0.02, 19: 0.02, 20: 0.01, 21: 0.01}.items():
    _MASS[_i] = _w
_MASS /= _MASS.sum()

Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Calibration:
    """The floor and up direction of an input frame, and how they were found.

    up: (3,) unit up in the input frame; floor: the floor plane is ``up . x = floor``;
    status: "estimating" | "locked" | "manual" | "off" | "estimate" (one clip);
    cue: what gave the floor ("feet", "ankles", "knees", "pelvis", "given", "none");
    frames: usable frames behind it; tilt_deg: the estimated up's angle from +Z;
    level: whether that tilt was below LEVEL_TOLERANCE_DEG and so not applied (up is +Z then);
    translation_xy: (2,) extra horizontal translation (a manual transform only).
    """
    up: np.ndarray
    floor: float
    status: str = "estimate"
    cue: str = "none"
    frames: int = 0
    tilt_deg: float = 0.0
    level: bool = False
    translation_xy: tuple = (0.0, 0.0)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3): the smallest rotation taking ``up`` to +Z."""
        return rotation_to_z(self.up)

    @property
    def translation(self) -> np.ndarray:
        """(3,): puts the floor at z = 0."""
        return np.array([self.translation_xy[0], self.translation_xy[1], -self.floor])

    def apply(self, joints) -> np.ndarray:
        """joints (..., 3) in the input frame -> the project frame (NaN rows stay NaN)."""
        return apply_transform(self.rotation, self.translation, joints)

    def as_dict(self) -> dict:
        """JSON-ready summary (``/stats``, logs, ``--calibration FILE``)."""
        return {"status": self.status, "up": [round(float(v), 5) for v in self.up],
                "floor": round(float(self.floor), 4), "cue": self.cue, "frames": int(self.frames),
                "tilt_deg": round(float(self.tilt_deg), 2), "level": bool(self.level),
                "rotation": np.round(self.rotation, 6).tolist(),
                "translation": np.round(self.translation, 5).tolist()}


IDENTITY = Calibration(Z.copy(), 0.0, status="off", cue="given")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rotation_to_z(up) -> np.ndarray:
    """up (3,) (any length > 0) -> (3, 3) the smallest rotation R with R @ up_unit = +Z."""
    u = _unit(np.asarray(up, np.float64))
    c = float(u @ Z)
    axis = np.cross(u, Z)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])   # half turn about X
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def apply_transform(rotation, translation, joints) -> np.ndarray:
    """x' = R x + t for joints (..., 3) (e.g. (T, 22, 3) or (22, 3)); rotation (3, 3),
    translation (3,). A row with a NaN stays all NaN; the dtype is kept (float32 for ints)."""
    j = np.asarray(joints)
    dtype = j.dtype if np.issubdtype(j.dtype, np.floating) else np.float32
    out = j.astype(np.float64) @ np.asarray(rotation, np.float64).T + np.asarray(translation)
    out[~np.isfinite(out).all(axis=-1)] = np.nan
    return out.astype(dtype)


def make_calibration(up, floor: float, status: str = "manual", cue: str = "given",
                     frames: int = 0, translation_xy=(0.0, 0.0)) -> Calibration:
    """A validated Calibration. up: (3,) finite and non-zero; floor: finite, |floor| <= 100 m.
    Raises ValueError otherwise."""
    u = np.asarray(up, np.float64).reshape(-1)
    if u.shape != (3,) or not np.isfinite(u).all() or np.linalg.norm(u) < 1e-6:
        raise ValueError(f"up must be 3 finite numbers, not all zero; got {np.asarray(up)}")
    if not np.isfinite(floor) or abs(floor) > MAX_FLOOR:
        raise ValueError(f"floor must be a finite height within {MAX_FLOOR:g} m; got {floor}")
    txy = np.asarray(translation_xy, np.float64).reshape(-1)
    if txy.shape != (2,) or not np.isfinite(txy).all() or np.abs(txy).max() > MAX_FLOOR:
        raise ValueError(f"the horizontal translation must be 2 finite numbers; got {txy}")
    u = _unit(u)
    tilt = float(np.degrees(np.arccos(np.clip(u @ Z, -1.0, 1.0))))
    return Calibration(u, float(floor), status=status, cue=cue, frames=int(frames),
                       tilt_deg=tilt, translation_xy=(float(txy[0]), float(txy[1])))


def from_transform(rotation, translation, status: str = "manual") -> Calibration:
    """A Calibration from a rigid transform x' = R x + t: rotation (3, 3), translation (3,).
    Its yaw is not kept (the smallest rotation taking R's up to +Z is used); t's x and y are.
    Raises ValueError on a matrix that is not a rotation."""
    R = np.asarray(rotation, np.float64)
    t = np.asarray(translation, np.float64).reshape(-1)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f"rotation must be a finite 3x3 matrix; got shape {R.shape}")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
        raise ValueError("rotation is not a rotation matrix (orthonormal, determinant +1)")
    if t.shape != (3,) or not np.isfinite(t).all():
        raise ValueError(f"translation must be 3 finite numbers; got {t}")
    up = R[2]            # R^T e_z: the input-frame direction R takes to +Z
    return make_calibration(up, -float(t[2]), status=status, translation_xy=t[:2])


# -------------------------------------------------------------------------------------------
# Estimation

def _present(joints: np.ndarray) -> np.ndarray:
    return np.isfinite(joints).all(axis=-1)


def _nanmean_rows(x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """x (T, K, 3), ok (T, K) -> (T, 3) mean of the present rows (NaN where none)."""
    n = ok.sum(axis=1)
    s = np.where(ok[..., None], np.nan_to_num(x), 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where((n > 0)[:, None], s / np.maximum(n, 1)[:, None], np.nan)


def body_axis(joints, up_hint=None) -> np.ndarray:
    """Per-frame up from the body. joints: (T, 22, 3), NaN rows missing; up_hint: (3,) a rough
    up to find the forward direction (default: the frame's own axis). -> (T, 3) unit vectors,
    NaN rows where a frame has too little (no pelvis or hips and nothing below them)."""
    j = np.asarray(joints, np.float64).reshape(-1, NUM_JOINTS, 3)
    ok = _present(j)
    w = _MASS[None, :] * ok
    mass = w.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        centre = (w[..., None] * np.nan_to_num(j)).sum(axis=1) / mass[:, None]
    centre[mass < 0.3] = np.nan
    # support point: per side the middle of ankle and foot, an ankle alone moved forward
    across = _nanmean_rows(np.stack([j[:, 1] - j[:, 2], j[:, 16] - j[:, 17]], 1),
                           np.stack([ok[:, 1] & ok[:, 2], ok[:, 16] & ok[:, 17]], 1))
    low = _nanmean_rows(j[:, [7, 8, 10, 11]], ok[:, [7, 8, 10, 11]])
    rough = centre - np.where(np.isfinite(low), low, j[:, 0])
    hint = rough if up_hint is None else np.broadcast_to(np.asarray(up_hint, np.float64),
                                                         rough.shape)
    fwd = np.cross(across, hint)
    with np.errstate(invalid="ignore", divide="ignore"):
        fwd = fwd - (fwd * _unit(hint)).sum(-1, keepdims=True) * _unit(hint)
        fwd = _unit(fwd)
    fwd = np.where(np.isfinite(fwd), fwd, 0.0)
    sides = []
    for a, f in zip(ANKLE_JOINTS, FOOT_JOINTS):
        both = 0.5 * (j[:, a] + j[:, f])
        alone = j[:, a] + FOOT_FORWARD * fwd
        s = np.where((ok[:, a] & ok[:, f])[:, None], both,
                     np.where(ok[:, a][:, None], alone, np.where(ok[:, f][:, None], j[:, f],
                                                                  np.nan)))
        sides.append(s)
    sides = np.stack(sides, 1)
    support = _nanmean_rows(sides, _present(sides))
    knees = _nanmean_rows(j[:, list(KNEE_JOINTS)], ok[:, list(KNEE_JOINTS)])
    support = np.where(np.isfinite(support), support, knees)
    axis = centre - support
    torso = j[:, 12] - j[:, 0]
    axis = np.where(np.isfinite(axis).all(-1, keepdims=True), axis, torso)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.linalg.norm(axis, axis=-1, keepdims=True)
        axis = np.where(norm > 0.2, axis / norm, np.nan)
    return axis


def robust_mean_direction(v, max_deg: float = AXIS_OUTLIER_DEG) -> np.ndarray | None:
    """v: (N, 3) unit vectors (NaN rows ignored) -> (3,) the mean direction of those within
    ``max_deg`` of their component-wise median, or None when there is none."""
    v = np.asarray(v, np.float64).reshape(-1, 3)
    v = v[np.isfinite(v).all(-1)]
    if not len(v):
        return None
    med = np.median(v, axis=0)
    if np.linalg.norm(med) < 1e-6:
        med = v.mean(0)
    med = _unit(med)
    keep = v @ med >= np.cos(np.radians(max_deg))
    return _unit(v[keep].mean(0)) if keep.any() else med


def ankle_height(joints, up) -> float | None:
    """joints (T, 22, 3), up (3,): the median height of an ankle above its own foot joint, over
    frames where both are seen on one side (None when never)."""
    j = np.asarray(joints, np.float64).reshape(-1, NUM_JOINTS, 3)
    ok = _present(j)
    u = _unit(np.asarray(up, np.float64))
    d = []
    for a, f in zip(ANKLE_JOINTS, FOOT_JOINTS):
        both = ok[:, a] & ok[:, f]
        d.append((j[both, a] - j[both, f]) @ u)
    d = np.concatenate(d)
    return float(np.median(d)) if len(d) >= 5 else None


def _thigh(j: np.ndarray, ok: np.ndarray) -> float:
    d = [np.linalg.norm(j[ok[:, h] & ok[:, k], h] - j[ok[:, h] & ok[:, k], k], axis=-1)
         for h, k in ((1, 4), (2, 5))]
    d = np.concatenate(d)
    return float(np.median(d)) if len(d) else _THIGH


def floor_points(joints, up, ankle_h: float = ANKLE_HEIGHT, fps: float = FPS):
    """The lowest foot point of every frame along ``up``.

    joints: (T, 22, 3) NaN rows missing; up: (3,); ankle_h: an ankle's height above the floor.
    -> (points (T, 3) on the floor, heights (T,) along up, contact (T,) bool: the point is
    still, cue (T,) int: 0 foot, 1 ankle, 2 knee, 3 pelvis, -1 nothing). NaN where nothing.
    """
    j = np.asarray(joints, np.float64).reshape(-1, NUM_JOINTS, 3)
    T = len(j)
    ok = _present(j)
    u = _unit(np.asarray(up, np.float64))
    knee_h = KNEE_HEIGHT_PER_THIGH * _thigh(j, ok)
    pelvis_h = knee_h * float(REST_POSITIONS[0, 2] - REST_POSITIONS[10, 2]) / float(
        REST_POSITIONS[4, 2] - REST_POSITIONS[10, 2])
    cand = [(k, 0.0, 0) for k in FOOT_JOINTS] + [(k, ankle_h, 1) for k in ANKLE_JOINTS]
    cand += [(k, knee_h, 2) for k in KNEE_JOINTS] + [(0, pelvis_h, 3)]
    heights = np.full(T, np.inf)
    which = np.full(T, -1)
    cue = np.full(T, -1)
    best_level = np.full(T, 99)
    for k, off, level_ in cand:
        h = np.where(ok[:, k], np.nan_to_num(j[:, k]) @ u - off, np.inf)
        # a coarser cue only where no finer one is present
        better = (ok[:, k] & ((level_ < best_level) | ((level_ == best_level) & (h < heights))))
        heights = np.where(better, h, heights)
        which = np.where(better, k, which)
        cue = np.where(better, level_, cue)
        best_level = np.where(better, level_, best_level)
    found = which >= 0
    idx = np.maximum(which, 0)
    pts = j[np.arange(T), idx]
    off = np.select([cue == 1, cue == 2, cue == 3], [ankle_h, knee_h, pelvis_h], 0.0)
    pts = pts - off[:, None] * u
    speed = np.full(T, np.inf)
    for d in (1, -1):   # the same joint one frame before (or after)
        other = np.clip(np.arange(T) - d, 0, T - 1)
        valid = (np.arange(T) - d >= 0) & (np.arange(T) - d < T) & ok[other, idx]
        s = np.linalg.norm(np.nan_to_num(j[np.arange(T), idx] - j[other, idx]), axis=-1) * fps
        speed = np.where(valid & found, np.minimum(speed, s), speed)
    contact = found & (speed < CONTACT_SPEED)
    heights = np.where(found, heights, np.nan)
    pts[~found] = np.nan
    return pts, heights, contact, cue


def fit_up(points, prior, prior_weight: float = PLANE_PRIOR) -> np.ndarray:
    """The floor normal of contact points, regularised towards ``prior``.

    points: (N, 3) floor points (N >= 1); prior: (3,) unit up from the body.
    Minimises sum_i (n . (p_i - mean))^2 / N + (PRIOR / N) |n - prior|^2 over n, drops points
    further than PLANE_OUTLIER from the plane, refits (three rounds). -> (3,) unit, on prior's
    side.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    b = _unit(np.asarray(prior, np.float64))
    n = b
    keep = np.ones(len(p), bool)
    for _ in range(3):
        q = p[keep]
        if len(q) < 3:
            break
        d = q - q.mean(0)
        C = d.T @ d / len(q)
        lam = prior_weight / len(q)
        # the normal: the smallest direction of C + lam (I - b b^T) (a penalty on leaving b)
        M = C + lam * (np.eye(3) - np.outer(b, b))
        w, V = np.linalg.eigh(M)
        n = V[:, 0] * np.sign(V[:, 0] @ b or 1.0)
        r = np.abs((p - q.mean(0)) @ n)
        new = r < max(PLANE_OUTLIER, 3.0 * float(np.median(r[keep])))
        if (new == keep).all():
            break
        keep = new
    return _unit(n)


def estimate(joints, fps: float = FPS, status: str = "estimate", ankle_h: float | None = None,
             level_deg: float = LEVEL_TOLERANCE_DEG) -> Calibration | None:
    """Up and floor of a clip or a buffer of stream frames.

    joints: (T, 22, 3) in the input frame, NaN rows where missing; ankle_h: ankle height above
    the floor (default: learned from the frames where an ankle and its foot are both seen, else
    ANKLE_HEIGHT); level_deg: an estimated tilt below this (within what the body tells) is taken
    as level, so a stream that is already Z-up is not tilted by a lean (``level`` is then True,
    ``up`` +Z and the floor measured along +Z); 0 keeps every estimate.
    -> Calibration, or None when no frame has a body axis.
    """
    j = np.asarray(joints, np.float64).reshape(-1, NUM_JOINTS, 3)
    b = robust_mean_direction(body_axis(j))
    if b is None:
        return None
    b = robust_mean_direction(body_axis(j, b))   # the forward direction from a good up
    if b is None:
        return None
    up = b
    if ankle_h is None:
        ankle_h = ankle_height(j, up)
        ankle_h = ANKLE_HEIGHT if ankle_h is None else float(np.clip(ankle_h, 0.0, 0.15))
    for _ in range(2):
        pts, h, contact, cue = floor_points(j, up, ankle_h, fps)
        if contact.sum() >= 5:
            up = fit_up(pts[contact], b)
    tilt = float(np.degrees(np.arccos(np.clip(up @ Z, -1.0, 1.0))))
    flat = tilt < level_deg
    if flat:
        up = Z.copy()
    pts, h, contact, cue = floor_points(j, up, ankle_h, fps)
    found = np.isfinite(h)
    if not found.any():
        return None
    if contact.sum() >= 3:
        floor = float(np.median(h[contact]))
        best = int(np.median(cue[contact]))
    else:
        floor = float(np.percentile(h[found], 10))
        best = int(np.median(cue[found]))
    names = ("feet", "ankles", "knees", "pelvis")
    cal = make_calibration(up, floor, status=status, cue=names[best], frames=int(found.sum()))
    return dataclasses.replace(cal, tilt_deg=tilt, level=flat)


def estimate_clip(joints, fps: float = FPS, level_deg: float = CLIP_LEVEL_TOLERANCE_DEG,
                  floor_tol: float = CLIP_FLOOR_TOLERANCE) -> Calibration:
    """:func:`estimate` over a whole capture, for ``humanx react``. joints: (T, 22, 3).

    A tilt under ``level_deg`` is taken as level and, when level, a floor within ``floor_tol``
    of z = 0 is kept at 0 (``cue`` "kept"): what the loaders did is only overridden when it is
    clearly off. Raises ValueError when the capture has no usable frame."""
    cal = estimate(joints, fps, level_deg=level_deg)
    if cal is None:
        raise ValueError("cannot estimate the floor: no frame has a pelvis or hips")
    if cal.level and abs(cal.floor) < floor_tol:
        cal = dataclasses.replace(cal, floor=0.0, cue=f"kept ({cal.cue}: {cal.floor:+.3f} m)")
    return cal


# -------------------------------------------------------------------------------------------
# Streams

@dataclass(frozen=True)
class StreamState:
    """Calibration of a stream. mode: "auto" (estimate), "manual" or "off"; cal: the one
    applied (None: nothing seen yet, identity); buffer: (N, 22, 3) recent usable frames; seen:
    usable frames since the (re)start; rejected: refresh candidates rejected as outliers;
    ankle_h: the ankle height (m) learned by the lock, or None."""
    mode: str
    cal: Calibration | None
    buffer: np.ndarray
    seen: int = 0
    rejected: int = 0
    ankle_h: float | None = None


_EMPTY = np.zeros((0, NUM_JOINTS, 3), np.float32)


def stream_start(setting: Calibration | str = "auto") -> StreamState:
    """A fresh stream calibration: "auto" (estimate from the stream), "off" (the input is the
    project frame) or a Calibration (a fixed, manual one)."""
    if isinstance(setting, Calibration):
        return StreamState("manual", dataclasses.replace(setting, status="manual"), _EMPTY)
    if setting == "off":
        return StreamState("off", IDENTITY, _EMPTY)
    if setting != "auto":
        raise ValueError(f"calibration must be 'auto', 'off' or a Calibration; got {setting!r}")
    return StreamState("auto", None, _EMPTY)


def _usable(frame: np.ndarray) -> bool:
    ok = _present(frame)
    return bool(ok[0] or (ok[1] and ok[2]))


def stream_observe(state: StreamState, frame, fps: float = FPS) -> StreamState:
    """Take one input frame (22, 3) (NaN rows missing) into the estimate. -> the new state.

    Until LOCK_FRAMES usable frames: the estimate over all of them (at each of the first
    ESTIMATE_EVERY frames, then at every ESTIMATE_EVERY-th, ~8 ms on the 2-core CPU). Then every
    REFRESH_FRAMES frames a candidate over the last WINDOW_FRAMES; one within REFRESH_MAX_DEG and
    REFRESH_MAX_FLOOR of the current estimate moves it by REFRESH_GAIN, others are rejected.
    """
    if state.mode != "auto":
        return state
    f = np.asarray(frame, np.float32).reshape(1, NUM_JOINTS, 3)
    if not _usable(f[0]):
        return state
    seen = state.seen + 1
    buf = np.concatenate([state.buffer, f])[-WINDOW_FRAMES:]
    keep = dataclasses.replace(state, buffer=buf, seen=seen)
    if seen <= LOCK_FRAMES:
        if seen > ESTIMATE_EVERY and seen % ESTIMATE_EVERY and seen < LOCK_FRAMES:
            return keep
        est = estimate(buf, fps, "estimating" if seen < LOCK_FRAMES else "locked")
        if est is None:
            return keep
        learned = ankle_height(buf, est.up) if seen == LOCK_FRAMES else None
        ankle_h = None if learned is None else float(np.clip(learned, 0.0, 0.15))
        return dataclasses.replace(keep, cal=est, ankle_h=ankle_h)
    if (seen - LOCK_FRAMES) % REFRESH_FRAMES or state.cal is None:
        return keep
    cur = state.cal
    learned = ankle_height(buf, cur.up)
    ankle_h = state.ankle_h if learned is None else float(np.clip(learned, 0.0, 0.15))
    new = estimate(buf, fps, "locked", ankle_h=ankle_h)
    if new is None:
        return keep
    off_deg = float(np.degrees(np.arccos(np.clip(new.up @ cur.up, -1.0, 1.0))))
    if off_deg > REFRESH_MAX_DEG or abs(new.floor - cur.floor) > REFRESH_MAX_FLOOR:
        return dataclasses.replace(keep, rejected=state.rejected + 1)
    g = REFRESH_GAIN
    est = make_calibration((1 - g) * cur.up + g * new.up, (1 - g) * cur.floor + g * new.floor,
                           status="locked", cue=new.cue, frames=seen)
    est = dataclasses.replace(est, tilt_deg=(1 - g) * cur.tilt_deg + g * new.tilt_deg,
                              level=new.level and cur.level)
    return dataclasses.replace(keep, cal=est, ankle_h=ankle_h)


def stream_calibration(state: StreamState) -> Calibration:
    """The calibration a state applies (identity while nothing has been seen)."""
    if state.cal is None:
        return dataclasses.replace(IDENTITY, status="estimating", cue="none")
    return state.cal


# -------------------------------------------------------------------------------------------
# Settings from the command line / messages

def from_dict(d: dict) -> Calibration:
    """A manual Calibration from ``{"up": [x, y, z], "floor": f}`` or
    ``{"rotation": [[...] * 3], "translation": [x, y, z]}`` (what ``as_dict`` writes holds both;
    rotation/translation win). Raises ValueError on anything else."""
    if not isinstance(d, dict):
        raise ValueError("a calibration must be a JSON object")
    try:
        if "rotation" in d or "translation" in d:
            return from_transform(np.asarray(d["rotation"], np.float64),
                                  np.asarray(d["translation"], np.float64))
        if "up" in d and "floor" in d:
            return make_calibration(np.asarray(d["up"], np.float64), float(d["floor"]))
    except KeyError as e:
        raise ValueError(f"calibration needs {e.args[0]!r} too") from None
    except (TypeError, ValueError) as e:
        raise ValueError(f"bad calibration: {e}") from None
    raise ValueError("a calibration needs 'up' and 'floor', or 'rotation' and 'translation'")


def parse_setting(text: str) -> Calibration | str:
    """``--calibration`` value -> "auto" | "off" | a manual Calibration.

    "auto", "off", "UX,UY,UZ,FLOOR" (up in the input frame and the floor height along it), or a
    JSON file holding ``{"up", "floor"}`` or ``{"rotation", "translation"}`` (e.g. the
    ``calibration`` object of ``/stats``). Raises ValueError / FileNotFoundError.
    """
    s = str(text).strip()
    if s in ("auto", "off"):
        return s
    parts = s.split(",")
    if len(parts) == 4:
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            vals = None
        if vals is not None:
            return make_calibration(vals[:3], vals[3])
    p = Path(s)
    if not p.is_file():
        raise FileNotFoundError(f"--calibration {s}: not 'auto', 'off', four numbers "
                                "'UX,UY,UZ,FLOOR' or a JSON file")
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"--calibration {s}: not valid JSON ({e})") from None
    if isinstance(d, dict) and isinstance(d.get("calibration"), dict):
        d = d["calibration"]
    return from_dict(d)

"""Depth-camera noise for an actor's joints (issue 25, part 3): pure NumPy functions.

A Kinect/Nuitrack-style body tracker delivers the actor with a few centimetres of jitter, hands
and feet that drop out for runs of frames (NaN, confidence 0), and whole frames that never
arrive. :func:`corrupt` makes that stream from clean joints; :func:`complete` fills it back the
way the system fills its input:

* ``fill="live"``: the live loop's rule (``humanx_jax.live.protocol.ActorCompleter``, rules 2-3):
  a missing joint takes its last good position relative to the pelvis in the body's heading
  frame, and a joint never seen yet comes from the standing pose under the pelvis (lower legs at
  their standing heights);
* ``fill="interp"``: the loaders' rule (``data.ops.fill_nan_gaps``): linear interpolation in
  time between good frames, the nearest good frame held at the clip's ends (no gap limit here);

and a dropped frame repeats the last delivered one (what the live loop does when no new frame
came). :func:`noisy_actor` is corrupt + complete, used as training augmentation
(``planner_train.actor_noise``, applied by ``data.windows.WindowSampler``) and to make a noisy
copy of the built-in test split (:func:`noisy_copy`, ``eval/engagement.py``).

The pelvis, hips, spine, neck, head, collars and shoulders are never removed (body trackers keep
the torso; they lose the extremities), so the heading and the pelvis are always defined.
Everything is deterministic in the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.ndimage import gaussian_filter1d

from humanx_jax.skeleton import NUM_JOINTS, standing_pose

HANDS = ((20,), (21,))              # left, right wrist
FEET = ((7, 10), (8, 11))           # left ankle + toe, right ankle + toe
EXTREMITIES = (7, 8, 10, 11, 18, 19, 20, 21)
_LOWER_LEGS = (4, 5, 7, 8, 10, 11)
_STAND = standing_pose((0.0, 0.0), 0.0).astype(np.float64)


@dataclasses.dataclass(frozen=True)
class CameraNoise:
    """What the camera does to the actor (per frame at 30 fps)."""

    jitter: float = 0.02             # m, std of each coordinate's noise (torso joints)
    extremity_jitter: float = 1.5    # hands, elbows and feet jitter this many times more
    smooth: float = 1.0              # frames, Gaussian time correlation of the jitter (0: white)
    hands_missing: float = 0.15      # share of frames each hand is missing
    feet_missing: float = 0.3        # share of frames each foot (ankle and toe) is missing
    missing_run: float = 8.0         # frames, mean length of a run of missing frames
    drop: float = 0.05               # share of frames dropped (the previous frame repeats)
    drop_run: float = 1.5            # frames, mean length of a run of dropped frames
    fill: str = "live"               # live | interp (see the module docstring)

    def __post_init__(self):
        if self.fill not in ("live", "interp"):
            raise ValueError(f"CameraNoise.fill {self.fill!r}: expected 'live' or 'interp'")
        for name in ("hands_missing", "feet_missing", "drop"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"CameraNoise.{name} must be in [0, 1)")


def camera_noise(spec) -> CameraNoise | None:
    """A CameraNoise from a config value: None / False / {} -> None (no noise); True -> the
    defaults; a mapping -> those fields over the defaults."""
    if spec is None or spec is False or (isinstance(spec, dict) and not spec):
        return None
    if spec is True:
        return CameraNoise()
    if isinstance(spec, CameraNoise):
        return spec
    if isinstance(spec, dict):
        return CameraNoise(**spec)
    raise ValueError(f"actor noise {spec!r}: expected true, false or a mapping of CameraNoise "
                     "fields")


def markov_runs(rng: np.random.Generator, shape, share: float, mean_run: float) -> np.ndarray:
    """Bool runs along the last axis (time) of ``shape`` (..., T): True for a ``share`` of the
    frames, in runs of mean length ``mean_run`` (a two-state Markov chain started from its
    stationary distribution). -> (..., T) bool."""
    shape = tuple(shape)
    if share <= 0.0:
        return np.zeros(shape, bool)
    p_end = 1.0 / max(mean_run, 1.0)
    p_start = min(1.0, share * p_end / max(1.0 - share, 1e-9))
    u = rng.random(shape)
    out = np.empty(shape, bool)
    state = u[..., 0] < share
    out[..., 0] = state
    for t in range(1, shape[-1]):
        state = np.where(state, u[..., t] >= p_end, u[..., t] < p_start)
        out[..., t] = state
    return out


def corrupt(joints: np.ndarray, rng: np.random.Generator, cfg: CameraNoise = CameraNoise()):
    """The camera's view of clean joints.

    joints: (..., T, 22, 3) world joints (any leading batch axes). Returns dict(joints (..., T,
    22, 3) float32 with NaN rows where a joint is missing, confidence (..., T, 22) float32 in
    {0, 1}, delivered (..., T) bool: False for a dropped frame, frame 0 always delivered).
    """
    j = np.asarray(joints, np.float32)
    lead, T = j.shape[:-3], j.shape[-3]
    scale = np.ones(NUM_JOINTS, np.float32)
    scale[list(EXTREMITIES)] = cfg.extremity_jitter
    noise = rng.standard_normal(j.shape, dtype=np.float32)
    if cfg.smooth > 0 and T > 1:
        noise = gaussian_filter1d(noise, cfg.smooth, axis=-3, mode="nearest")
        noise /= np.sqrt(np.mean(noise ** 2)) + 1e-12      # keep the std at ``jitter``
    out = j + noise * (np.float32(cfg.jitter) * scale)[:, None]
    missing = np.zeros(lead + (T, NUM_JOINTS), bool)
    for groups, share in ((HANDS, cfg.hands_missing), (FEET, cfg.feet_missing)):
        runs = markov_runs(rng, lead + (len(groups), T), share, cfg.missing_run)
        for g, idx in enumerate(groups):
            for k in idx:
                missing[..., k] = runs[..., g, :]
    out[missing] = np.nan
    delivered = ~markov_runs(rng, lead + (T,), cfg.drop, cfg.drop_run)
    delivered[..., 0] = True
    return {"joints": out.astype(np.float32), "confidence": (~missing).astype(np.float32),
            "delivered": delivered}


def _heading(j: np.ndarray) -> np.ndarray:
    """Facing yaw from hips, shoulders and collars (as the live completer). j: (..., 22, 3)
    -> (...,)."""
    across = (j[..., 1, :] - j[..., 2, :]) + (j[..., 16, :] - j[..., 17, :]) \
        + (j[..., 13, :] - j[..., 14, :])
    return np.arctan2(-across[..., 0], across[..., 1])


def _turn(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotate v (..., J, 3) about +Z by the angle whose cos/sin are c, s (...,) -> (..., J, 3)."""
    c, s = c[..., None], s[..., None]
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x - s * y, s * x + c * y, v[..., 2]], -1)


def _last_good(ok: np.ndarray) -> np.ndarray:
    """Index of the last True at or before each frame along axis -2 (time), -1 if none.
    ok: (..., T, J) -> (..., T, J) int64."""
    T = ok.shape[-2]
    t = np.arange(T).reshape((T, 1))
    return np.maximum.accumulate(np.where(ok, t, -1), axis=-2)


def fill_live(joints: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Missing joints filled by the live loop's rule (module docstring); the torso must be
    present. joints: (..., T, 22, 3) with NaN where missing; confidence: (..., T, 22).
    -> (..., T, 22, 3) float32, finite."""
    j = np.asarray(joints, np.float32)
    ok = (np.asarray(confidence) > 0) & np.isfinite(j).all(-1)
    pelvis = j[..., 0:1, :]
    yaw = _heading(j)                                         # (..., T)
    c, s = np.cos(yaw), np.sin(yaw)
    rel = _turn(j - pelvis, c, -s)                            # heading frame: R^T (j - p)
    idx = _last_good(ok)
    seen = idx >= 0
    src = np.take_along_axis(rel, np.maximum(idx, 0)[..., None], axis=-3)
    stand = np.broadcast_to(_STAND - _STAND[0], rel.shape)
    rel_fill = np.where(seen[..., None], src, stand)
    filled = pelvis + _turn(rel_fill, c, s)
    lower = np.zeros(NUM_JOINTS, bool)
    lower[list(_LOWER_LEGS)] = True
    never = ~seen & lower
    filled[..., 2] = np.where(never, _STAND[:, 2], filled[..., 2])
    return np.where(ok[..., None], j, filled).astype(np.float32)


def fill_interp(joints: np.ndarray) -> np.ndarray:
    """Missing joints linearly interpolated in time (held at the ends), per joint.
    joints: (..., T, 22, 3) with NaN where missing. -> (..., T, 22, 3) float32."""
    j = np.asarray(joints, np.float64)
    ok = np.isfinite(j).all(-1)
    T = j.shape[-3]
    t = np.arange(T).reshape((T, 1))
    prev = np.maximum.accumulate(np.where(ok, t, -1), axis=-2)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(ok, t, T), axis=-2), axis=-2), axis=-2)
    none = prev < 0
    prev_c = np.where(none, nxt, prev).clip(0, T - 1)
    nxt_c = np.where(nxt >= T, prev_c, nxt).clip(0, T - 1)
    jp = np.take_along_axis(j, prev_c[..., None], axis=-3)
    jn = np.take_along_axis(j, nxt_c[..., None], axis=-3)
    span = np.maximum(nxt_c - prev_c, 1)
    w = np.clip((t - prev_c) / span, 0.0, 1.0)[..., None]
    out = np.where(ok[..., None], j, jp + (jn - jp) * w)
    return np.nan_to_num(out).astype(np.float32)    # a joint never seen at all: 0 (cannot be)


def repeat_dropped(joints: np.ndarray, delivered: np.ndarray) -> np.ndarray:
    """Frames that were not delivered repeat the last delivered one.
    joints: (..., T, 22, 3); delivered: (..., T) bool. -> (..., T, 22, 3)."""
    T = joints.shape[-3]
    idx = np.maximum.accumulate(np.where(delivered, np.arange(T), 0), axis=-1)
    return np.take_along_axis(joints, idx[..., None, None], axis=-3)


def complete(stream: dict, cfg: CameraNoise = CameraNoise()) -> np.ndarray:
    """A :func:`corrupt` stream filled (``cfg.fill``) and its dropped frames repeated.
    -> (..., T, 22, 3) float32, finite."""
    if cfg.fill == "live":
        j = fill_live(stream["joints"], stream["confidence"])
    else:
        j = fill_interp(stream["joints"])
    return repeat_dropped(j, stream["delivered"])


def noisy_actor(joints: np.ndarray, rng: np.random.Generator,
                cfg: CameraNoise = CameraNoise()) -> np.ndarray:
    """The actor as the system sees it through a depth camera: :func:`complete` of
    :func:`corrupt`. joints: (..., T, 22, 3) -> (..., T, 22, 3) float32, finite."""
    return complete(corrupt(joints, rng, cfg), cfg)


def noisy_copy(actors: np.ndarray, seed: int = 0, cfg: CameraNoise = CameraNoise()) -> np.ndarray:
    """A noisy copy of a test split's actors, clip i from its own stream (seed, i), so a clip's
    noise does not depend on which other clips are in the split. actors: (N, T, 22, 3)."""
    return np.stack([noisy_actor(a, np.random.default_rng([int(seed), i]), cfg)
                     for i, a in enumerate(np.asarray(actors))])

"""The built-in procedural two-person interaction dataset (no download needed).

Every clip is an :class:`~humanx_jax.motion.Interaction`: an *actor* who initiates and a *reactor*
who answers after a short reaction delay (0.2-0.6 s), with three text descriptions, at 30 fps, in
the project's world frame (Z up, metres) and skeleton (22 joints, ``REST_POSITIONS`` scaled per
person). Clips are 4-8 s long.

How a body is made (all vectorised over frames; Python loops only over the 22-joint tree,
footsteps and keyframes):

* **Feet first.** A footstep planner (:class:`_Feet`) turns "walk to", "side step", "turn" and
  "stumble back" commands into footprints on the floor. A planted foot is fixed (toe joint on
  z = 0, the HumanML3D/InterHuman floor convention: the lowest foot joint touches the floor); it
  rolls about the toe (heel-off) before lifting, swings along an arc and lands flat.
* **Pelvis from the feet.** The pelvis follows the smoothed centre of the two footprints (with a
  sideways weight shift onto the stance foot and a small vertical bob), plus per-kind shifts,
  drops and tilts. Wherever a leg could not reach its foot, the pelvis is lowered (smoothly and
  conservatively), so the leg IK target is always reachable and planted feet never slide.
* **Rigid bones.** Legs and arms are placed by analytic two-bone IK (knees bend forward, elbows
  point down/back/out) and every segment gets a global rotation; positions come from forward
  kinematics of the per-person scaled rest offsets, so bone lengths are constant to float
  precision. Local rotations (``(w, x, y, z)``, relative to the parent, joint 0 global) are
  returned too and reproduce the joints through :func:`humanx_jax.skeleton.forward_kinematics`.
* **Upper body.** Spine bend/twist/roll channels (bows, leans, dodges, breathing), a neck/head
  look-at towards the partner, and hand targets that come from the partner's body (hands meet in
  handshakes, high fives, passes and pulls; wrists go behind the partner's back in a hug; a push
  lands on the chest; a punch goes where the head was).

Kinds (:data:`KINDS`, 15): handshake, high_five, wave_back, hug, push (the reactor stumbles
back 1-3 steps), pull_by_hand, bow, walk_together, dance_mirror, dodge_punch (the actor lunges
and punches at where the reactor's head was; the reactor leans, ducks, sways back or steps
aside), pass_object, sit_beside (deep squat on the floor, no chair), follow, back_away,
point_and_look.

Guarantees (checked on every clip, tests/test_synth.py measures them): bone lengths constant;
the lowest foot joint is on the floor (|z| < 1 cm) in every frame and never below -5 mm; foot
skating well under 5 mm/frame (about 0.3 mm/frame on average); pelvises more than 0.3 m apart
horizontally (0.2 m in hugs); in handshake / high_five / pass_object / pull_by_hand a wrist of
each person comes within 8 cm of the other's; hug wrists end behind the partner's back; a push
reaches the chest; a punch never comes within 10 cm of the head; face-to-face kinds
(:data:`FACE_TO_FACE`) face each other; the actor moves first. A try that fails a check is
redrawn from the next derived seed (rare: about 1 in 600).

Randomised per clip: body heights (1.5-1.9 m, each person), distances, approach mode and
direction, walking gait, timing, reaction delay, amplitudes, handedness (left-hand variants are
exact mirror images of the right-hand ones, with the text's hand word swapped), and the world
heading and offset of the whole scene.

Public API: :data:`KINDS`, :func:`generate_clip`, :func:`generate_clip_info`,
:func:`generate_dataset`, :func:`clip_seed`, :func:`split_of`, :func:`kind_of`,
:func:`write_dataset`, :func:`dataset_report`.
"""

from __future__ import annotations

import hashlib
import json
import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d, uniform_filter1d

from humanx_jax import rotations as R
from humanx_jax.motion import Interaction, Motion, atomic_write, save_npz
from humanx_jax.skeleton import (MIRROR, NUM_JOINTS, PARENTS, REST_POSITIONS, rest_offsets,
                                 standing_height)

FPS = 30.0
KINDS: tuple[str, ...] = (
    "handshake", "high_five", "wave_back", "hug", "push", "pull_by_hand", "bow",
    "walk_together", "dance_mirror", "dodge_punch", "pass_object", "sit_beside",
    "follow", "back_away", "point_and_look",
)
# Kinds in which the two people face each other during the interaction.
FACE_TO_FACE = frozenset({"handshake", "high_five", "wave_back", "hug", "push", "pull_by_hand",
                          "bow", "dance_mirror", "dodge_punch", "pass_object", "back_away"})
# Kinds in which one wrist of each person meets the other's (< 8 cm) at the contact frames.
HAND_CONTACT = frozenset({"handshake", "high_five", "pass_object", "pull_by_hand"})
HEIGHT_RANGE = (1.5, 1.9)          # standing height (sole to crown), metres
REACTION_DELAY = (0.2, 0.6)        # seconds
MIN_FRAMES, MAX_FRAMES = 120, 240  # 4-8 s at 30 fps
MIN_PELVIS_DISTANCE = 0.3          # m, horizontal, every kind but hug
MIN_PELVIS_DISTANCE_HUG = 0.2
WRIST_CONTACT = 0.08               # m
PUNCH_CLEARANCE = 0.10             # m, wrist to head in dodge_punch

_REST_HEIGHT = float(standing_height(REST_POSITIONS[None]))
_MAX_ATTEMPTS = 12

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


# ------------------------------------------------------------------------------------------
# Footstep planner
# ------------------------------------------------------------------------------------------

@dataclass
class _Gait:
    step_len: float   # m, body advance per step
    swing: float      # s, a foot in the air
    ds: float         # s, double support between steps
    height: float     # m, toe clearance of a full step
    heel: float       # s, heel-off before lift


def _sample_gait(rng, scale, fast=False) -> _Gait:
    if fast:
        return _Gait(rng.uniform(0.25, 0.38) * scale, rng.uniform(0.26, 0.32),
                     rng.uniform(0.05, 0.09), rng.uniform(0.05, 0.07) * scale, 0.08)
    return _Gait(rng.uniform(0.48, 0.68) * scale, rng.uniform(0.38, 0.46),
                 rng.uniform(0.08, 0.16), rng.uniform(0.06, 0.09) * scale,
                 rng.uniform(0.1, 0.16))


@dataclass
class _Step:
    side: int
    t_lift: float
    t_land: float
    heel: float
    xy0: np.ndarray
    xy1: np.ndarray
    yaw0: float
    yaw1: float
    height: float
    pitch: float


class _Feet:
    """Footprints of one person over time (toe joint position, foot yaw and pitch per foot).

    A body centre ``c`` with heading ``yaw`` has its feet at ``c + Rz(yaw) rest_toe`` (the rest
    pose's toe joints, stance width scaled) with the feet turned out by ``splay``.
    """

    def __init__(self, scale: float, center, yaw: float, width: float = 1.0, splay: float = 0.05):
        self.s = scale
        self.splay = splay
        self.rest_toe = [REST_POSITIONS[j, :2].astype(np.float64) * scale * np.array([1.0, width])
                         for j in (10, 11)]
        self.toe = [self.footprint(k, center, yaw) for k in (0, 1)]
        self.fyaw = [yaw + _SIGN[k] * splay for k in (0, 1)]
        self.init = ([t.copy() for t in self.toe], list(self.fyaw))
        self.free = [0.0, 0.0]
        self.steps: list[_Step] = []
        self.next_side: int | None = None

    def footprint(self, side, center, yaw):
        return np.asarray(center, np.float64)[:2] + _rot2(yaw, self.rest_toe[side])

    def center(self):
        """Current body centre (2,) and heading implied by the two footprints."""
        cs = [self.toe[k] - _rot2(self.fyaw[k] - _SIGN[k] * self.splay, self.rest_toe[k])
              for k in (0, 1)]
        yaws = [self.fyaw[k] - _SIGN[k] * self.splay for k in (0, 1)]
        yaw = math.atan2(math.sin(yaws[0]) + math.sin(yaws[1]),
                         math.cos(yaws[0]) + math.cos(yaws[1]))
        return 0.5 * (cs[0] + cs[1]), yaw

    @property
    def yaw(self):
        return self.center()[1]

    def step(self, side, t_lift, swing, center, yaw, gait: _Gait, heel=None):
        """Move one foot to its footprint for (center, yaw). Returns the landing time."""
        heel = gait.heel if heel is None else heel
        t_lift = max(t_lift, self.free[side] + heel + 0.04)
        xy1 = self.footprint(side, center, yaw)
        fy1 = self.fyaw[side] + _wrap(yaw + _SIGN[side] * self.splay - self.fyaw[side])
        dist = float(np.linalg.norm(xy1 - self.toe[side]))
        dyaw = abs(fy1 - self.fyaw[side])
        if dist < 0.01 and dyaw < 0.05:
            return t_lift
        height = float(np.clip(0.025 + 0.12 * dist, 0.025, 1.0) * min(1.0, gait.height / 0.08))
        height = min(height, gait.height)
        pitch = float(np.clip(0.1 + 0.6 * dist, 0.08, 0.55)) if heel > 0.06 else 0.05
        self.steps.append(_Step(side, t_lift, t_lift + swing, heel, self.toe[side].copy(), xy1,
                                self.fyaw[side], fy1, height, pitch))
        self.toe[side] = xy1
        self.fyaw[side] = fy1
        self.free[side] = t_lift + swing
        return t_lift + swing

    def walk_to(self, t, center, yaw, gait: _Gait, face="final", stop=True, lead=None):
        """Plan steps from the current stance to stand at ``center`` (2,) facing ``yaw``.

        face: "final" turns gradually towards ``yaw`` on the way (forward, backward or sideways
        walking as the direction demands); "travel" faces the walking direction and turns at the
        end. Mostly-sideways moves are done as step-close side steps. stop=False leaves the last
        foot forward so another walk_to continues the gait. Returns the time the last foot lands.
        """
        center = np.asarray(center, np.float64)[:2]
        c0, y0 = self.center()
        d = center - c0
        dist = float(np.linalg.norm(d))
        if dist < 0.02 and abs(_wrap(yaw - y0)) < 0.05:
            return t
        period = gait.swing + gait.ds
        travel = math.atan2(d[1], d[0]) if dist > 1e-6 else y0
        if face == "travel" and dist > 0.7:
            if abs(_wrap(travel - y0)) > 0.9:
                t = self.walk_to(t, c0, travel, gait) + gait.ds
                c0, y0 = self.center()
            n = max(1, math.ceil(dist / gait.step_len))
            yaws = [travel] * n
            tail_turn = yaw
            yaw_end = travel if abs(_wrap(yaw - travel)) > 0.7 else yaw
            yaws[-1] = yaw_end
        else:
            local = _rot2(-y0, d)
            dy = _wrap(yaw - y0)
            if abs(local[1]) > 1.2 * abs(local[0]) and dist > 0.05:
                lead = 0 if local[1] > 0 else 1
                n = max(1, math.ceil(dist / (0.7 * gait.step_len)))
                for k in range(1, n + 1):
                    ck = c0 + d * k / n
                    yk = y0 + dy * k / n
                    t = self.step(lead, t, gait.swing * 0.9, ck, yk, gait, heel=0.05) + gait.ds
                    t = self.step(1 - lead, t, gait.swing * 0.9, ck, yk, gait, heel=0.05) + gait.ds
                self.next_side = None
                return t - gait.ds
            n = max(1, math.ceil(dist / gait.step_len), math.ceil(abs(dy) / 0.9))
            yaws = [y0 + dy * k / n for k in range(1, n + 1)]
            tail_turn = None
        if lead is None:
            lead = self.next_side
        if lead is None:
            if dist < 0.15 and abs(_wrap(yaw - y0)) > 0.2:
                lead = 0 if _wrap(yaw - y0) > 0 else 1
            else:   # the foot that is behind (relative to the travel direction) goes first
                proj = [float(np.dot(self.toe[k], d)) for k in (0, 1)]
                lead = 0 if proj[0] <= proj[1] else 1
        side = lead
        for k in range(1, n + 1):
            ck = c0 + d * k / n
            t = self.step(side, t, gait.swing, ck, yaws[k - 1], gait) + gait.ds
            side = 1 - side
        if stop:
            t = self.step(side, t, gait.swing, center, yaws[-1], gait) + gait.ds
            self.next_side = None
        else:
            self.next_side = side
        t -= gait.ds
        if stop and tail_turn is not None and abs(_wrap(tail_turn - yaws[-1])) > 0.05:
            t = self.walk_to(t + gait.ds, center, tail_turn, gait)
        return t

    def render(self, t):
        """Per-frame feet. t: (T,) seconds.

        Returns toe (2, T, 3), foot yaw (2, T), foot pitch (2, T) (positive: toe down, i.e. heel
        up), planted (2, T) bool, swing phase (2, T) in [0, 1] (sin-shaped, 0 when planted).
        """
        T = len(t)
        toe = np.zeros((2, T, 3))
        fyaw = np.zeros((2, T))
        pitch = np.zeros((2, T))
        planted = np.ones((2, T), bool)
        phase = np.zeros((2, T))
        for k in (0, 1):
            toe[k, :, :2] = self.init[0][k]
            fyaw[k] = self.init[1][k]
        for st in self.steps:
            k = st.side
            u = np.clip((t - st.t_lift) / (st.t_land - st.t_lift), 0.0, 1.0)
            s = _smooth(u)
            toe[k, :, :2] += (st.xy1 - st.xy0)[None] * s[:, None]
            fyaw[k] += (st.yaw1 - st.yaw0) * s
            arc = np.sin(np.pi * u)
            toe[k, :, 2] += st.height * arc
            hu = _smooth((t - (st.t_lift - st.heel)) / st.heel)
            pitch[k] += st.pitch * np.where(t <= st.t_lift, hu, 1.0 - _smooth(u / 0.75))
            swing = (t > st.t_lift) & (t < st.t_land)
            planted[k] &= ~swing
            phase[k] += arc * swing
        return toe, fyaw, pitch, planted, phase


# ------------------------------------------------------------------------------------------
# One body
# ------------------------------------------------------------------------------------------

class _Body:
    """One person's channels and their solution into joints and rotations.

    Channels (all per frame, (T,) or (T, 3)) are set by the scene code; ``solve_torso`` places
    pelvis, legs, spine, collars and shoulders; the scene may then read those (to aim hands at
    the partner) and set arm targets and a look target; ``solve_upper`` places neck, head and
    arms. ``joints`` (T, 22, 3) and ``rot`` (T, 22, 3, 3) global rotations are then complete.
    """

    def __init__(self, scale: float, feet: _Feet, T: int, rng):
        self.s = float(scale)
        self.feet = feet
        self.T = T
        self.t = np.arange(T) / FPS
        self.off = rest_offsets(scale).astype(np.float64)
        self.shift = np.zeros((T, 3))     # pelvis shift in the body frame (fwd, left, up)
        self.drop = np.zeros(T)           # pelvis lowering (m)
        self.pitch = np.zeros(T)          # pelvis pitch (+ forward), rad
        self.roll = np.zeros(T)           # pelvis roll (+ towards the right), rad
        self.yaw_add = np.zeros(T)
        self.spine = np.zeros((T, 3))     # total (twist, pitch, roll) over spine1..3
        self.look_target = None           # (T, 3) world
        self.look_w = np.ones(T)
        self.head_pitch = np.zeros(T)     # extra nod (+ down)
        self.arm_target = [None, None]    # (T, 3) world wrist targets
        self.arm_w = [np.zeros(T), np.zeros(T)]
        self.arm_pole = [None, None]      # (T, 3) world elbow pole
        self.arm_hang = rng.uniform(0.03, 0.08)   # hands slightly forward of the thighs
        self.knee_soft = rng.uniform(0.012, 0.03) * self.s
        self.bob = rng.uniform(0.008, 0.016) * self.s
        self.sway = rng.uniform(0.015, 0.03) * self.s
        # Idle life: slow postural sway and breathing.
        ph = rng.uniform(0.0, 2.0 * np.pi, 4)
        fr = rng.uniform(0.12, 0.3, 3)
        amp = rng.uniform(0.004, 0.01, 2) * self.s
        tt = self.t
        self.shift[:, 0] += amp[0] * np.sin(2 * np.pi * fr[0] * tt + ph[0])
        self.shift[:, 1] += amp[1] * np.sin(2 * np.pi * fr[1] * tt + ph[1])
        self.spine[:, 1] += 0.015 * np.sin(2 * np.pi * (0.2 + fr[2]) * tt + ph[2])
        self.spine[:, 0] += 0.02 * np.sin(2 * np.pi * fr[2] * 0.7 * tt + ph[3])
        self.joints = np.zeros((T, NUM_JOINTS, 3))
        self.rot = np.broadcast_to(np.eye(3), (T, NUM_JOINTS, 3, 3)).copy()

    # -- body frame helpers (valid after solve_torso) --
    @property
    def fwd(self):
        return np.stack([np.cos(self.yaw), np.sin(self.yaw), np.zeros(self.T)], -1)

    @property
    def left(self):
        return np.stack([-np.sin(self.yaw), np.cos(self.yaw), np.zeros(self.T)], -1)

    def chest_frame(self):
        """Horizontal forward and left of the chest (spine3). -> (T, 3), (T, 3)."""
        f = _unit(_horizontal(self.rot[:, _SPINE3, :, 0]))
        return f, np.cross(_UP, f)

    def local_point(self, origin, local, frame=None):
        """origin (T,3) + local (T,3 or 3,) in (fwd, left, up) of the chest frame -> (T, 3)."""
        f, l = self.chest_frame() if frame is None else frame
        local = np.broadcast_to(local, (self.T, 3))
        return origin + f * local[:, :1] + l * local[:, 1:2] + _UP * local[:, 2:3]

    def arm_length(self, side):
        c = _ARM[side]
        return float(np.linalg.norm(self.off[c[2]]) + np.linalg.norm(self.off[c[3]]))

    def set_arm(self, side, target, weight, pole=None, pole_local=None):
        """Wrist target (T,3) world with blend weight (T,) in [0,1]; elbow pole as a world
        (T,3) direction or ``pole_local`` (fwd, out, up) in the chest frame (out = away from
        the body's midline on that arm's side)."""
        self.arm_target[side] = np.asarray(target, np.float64)
        self.arm_w[side] = np.clip(np.asarray(weight, np.float64), 0.0, 1.0)
        if pole_local is not None:
            pl = np.asarray(pole_local, np.float64) * np.array([1.0, _SIGN[side], 1.0])
            pole = self.local_point(np.zeros((self.T, 3)), pl)
        self.arm_pole[side] = None if pole is None else _unit(np.asarray(pole, np.float64))

    # -- solving --
    def solve_torso(self):
        T, t, off, s = self.T, self.t, self.off, self.s
        toe, fyaw, fpitch, planted, phase = self.feet.render(t)
        self.toe, self.planted = toe, planted
        feet = self.feet
        cent = np.zeros((2, T, 2))
        for k in (0, 1):
            by = fyaw[k] - _SIGN[k] * feet.splay
            rt = feet.rest_toe[k]
            cent[k, :, 0] = toe[k, :, 0] - (np.cos(by) * rt[0] - np.sin(by) * rt[1])
            cent[k, :, 1] = toe[k, :, 1] - (np.sin(by) * rt[0] + np.cos(by) * rt[1])
        by = [fyaw[k] - _SIGN[k] * feet.splay for k in (0, 1)]
        yaw = np.unwrap(np.arctan2(np.sin(by[0]) + np.sin(by[1]), np.cos(by[0]) + np.cos(by[1])))
        c, yaw = _support_path(t, 0.5 * (cent[0] + cent[1]), yaw, feet.steps)
        c = gaussian_filter1d(c, 3.0, axis=0, mode="nearest")
        yaw = gaussian_filter1d(yaw, 3.0, mode="nearest") + self.yaw_add
        self.yaw = yaw
        fwd, left = self.fwd, self.left
        # Weight shift onto the stance foot while the other swings, and a vertical bob.
        lateral = self.sway * (phase[1] - phase[0])
        moving = gaussian_filter1d(np.clip(phase[0] + phase[1], 0, 1), 5.0, mode="nearest")
        bob = self.bob * (phase[0] + phase[1] - 0.8 * moving)
        p0 = np.zeros((T, 3))
        p0[:, :2] = c
        p0 += fwd * self.shift[:, :1] + left * (self.shift[:, 1:2] + lateral[:, None])
        p0[:, 2] = (REST_POSITIONS[0, 2] - REST_POSITIONS[10, 2]) * s - self.knee_soft \
            + bob - self.drop + self.shift[:, 2]

        # Rotations from angle channels: pelvis, spine1..3, feet.
        ang = np.zeros((T, 6, 3))
        ang[:, 0] = np.stack([yaw, self.pitch, self.roll], -1)
        for i, wgt in enumerate((0.35, 0.35, 0.3)):
            ang[:, 1 + i] = self.spine * wgt
        for k in (0, 1):
            ang[:, 4 + k, 0] = fyaw[k]
            ang[:, 4 + k, 1] = fpitch[k]
        mats = _euler(ang)
        rot = self.rot
        rot[:, 0] = mats[:, 0]
        rot[:, _SPINE1] = rot[:, 0] @ mats[:, 1]
        rot[:, _SPINE2] = rot[:, _SPINE1] @ mats[:, 2]
        rot[:, _SPINE3] = rot[:, _SPINE2] @ mats[:, 3]

        # Legs: ankle targets from the toes, lower the pelvis where a leg cannot reach.
        ankles, hips, lens = [], [], []
        for k in (0, 1):
            hip, knee, ank, foot = _LEG[k]
            rot[:, ank] = mats[:, 4 + k]
            rot[:, foot] = mats[:, 4 + k]
            ankles.append(toe[k] - _apply(mats[:, 4 + k], off[foot]))
            hips.append(_apply(rot[:, 0], off[hip]))
            lens.append((np.linalg.norm(off[knee]), np.linalg.norm(off[ank])))
        need = np.zeros(T)
        for k in (0, 1):
            reach = 0.99 * (lens[k][0] + lens[k][1])
            d = p0 + hips[k] - ankles[k]
            r2 = np.minimum(d[:, 0] ** 2 + d[:, 1] ** 2, (0.98 * reach) ** 2)
            need = np.maximum(need, d[:, 2] - np.sqrt(reach * reach - r2))
        need = np.maximum(need, 0.0)
        if np.any(need > 0):
            m = maximum_filter1d(need, size=13, mode="nearest")
            need = uniform_filter1d(uniform_filter1d(m, 7, mode="nearest"), 7, mode="nearest")
            p0[:, 2] -= need
        self.lowered = need
        pos = self.joints
        pos[:, 0] = p0
        for k in (0, 1):
            hip, knee, ank, foot = _LEG[k]
            pos[:, hip] = p0 + hips[k]
            pole = np.stack([np.cos(fyaw[k]), np.sin(fyaw[k]), np.zeros(T)], -1) \
                + 0.1 * _SIGN[k] * left
            mid, end, hinge = _two_bone(pos[:, hip], ankles[k], pole, *lens[k], reach=0.9999)
            rot[:, hip], rot[:, knee] = _limb_rotations(pos[:, hip], mid, end, hinge, _LEG_REST[k])
            pos[:, knee] = pos[:, hip] + _apply(rot[:, hip], off[knee])
            pos[:, ank] = pos[:, knee] + _apply(rot[:, knee], off[ank])
            pos[:, foot] = pos[:, ank] + _apply(rot[:, ank], off[foot])
        pos[:, _SPINE1] = p0 + _apply(rot[:, 0], off[_SPINE1])
        pos[:, _SPINE2] = pos[:, _SPINE1] + _apply(rot[:, _SPINE1], off[_SPINE2])
        pos[:, _SPINE3] = pos[:, _SPINE2] + _apply(rot[:, _SPINE2], off[_SPINE3])
        pos[:, _NECK] = pos[:, _SPINE3] + _apply(rot[:, _SPINE3], off[_NECK])
        for k in (0, 1):
            col, sh = _ARM[k][:2]
            rot[:, col] = rot[:, _SPINE3]
            pos[:, col] = pos[:, _SPINE3] + _apply(rot[:, _SPINE3], off[col])
            pos[:, sh] = pos[:, col] + _apply(rot[:, col], off[sh])
        # Rough head position for partners' look-at before solve_upper.
        pos[:, _HEAD] = pos[:, _NECK] + _apply(rot[:, _SPINE3], off[_HEAD])

    def shoulder(self, side):
        return self.joints[:, _ARM[side][1]].copy()

    def solve_upper(self):
        T, off, s, rot, pos = self.T, self.off, self.s, self.rot, self.joints
        f, l = self.chest_frame()
        ang = np.zeros((T, 4, 3))
        # Neck and head look at the target (yaw/pitch in the chest frame), with limits.
        if self.look_target is None:
            tgt = pos[:, _NECK] + 3.0 * f
        else:
            tgt = self.look_target
        v = np.einsum("tji,tj->ti", rot[:, _SPINE3], tgt - pos[:, _NECK])
        raw = np.arctan2(v[:, 1], v[:, 0])
        # Targets behind the chest fade out (no jump where arctan2 wraps at +-pi).
        lw = self.look_w * _smooth((np.pi - np.abs(raw)) / (np.pi - 1.2))
        yaw = np.clip(raw, -1.2, 1.2) * lw
        pitch = np.clip(np.arctan2(-v[:, 2], np.hypot(v[:, 0], v[:, 1])), -0.5, 0.7) * lw
        yaw = gaussian_filter1d(yaw, 2.0, mode="nearest")      # heads turn, they do not snap
        pitch = gaussian_filter1d(pitch, 2.0, mode="nearest") + self.head_pitch
        ang[:, 0] = np.stack([0.6 * yaw, 0.5 * pitch, np.zeros(T)], -1)
        ang[:, 1] = np.stack([0.4 * yaw, 0.5 * pitch, np.zeros(T)], -1)
        # Collars lift a little when the hand goes above the shoulder.
        targets, poles = [], []
        for k in (0, 1):
            col, sh, el, wr = _ARM[k]
            la = self.arm_length(k)
            sh0 = pos[:, sh]
            # Arm swing opposite to the same-side leg while walking.
            other = self.toe[1 - k] - self.toe[k]
            swing = np.clip(0.22 * np.sum(other * self.fwd, -1), -0.12 * s, 0.12 * s)
            fw = self.arm_hang * s + swing
            out = 0.05 * s
            down = np.sqrt(np.maximum((0.93 * la) ** 2 - fw ** 2 - out ** 2, 0.01))
            default = sh0 + f * fw[:, None] + l * (_SIGN[k] * out) - _UP * down[:, None]
            pole_def = _unit(-f + l * (_SIGN[k] * 0.35) - 0.1 * _UP)
            w = self.arm_w[k][:, None]
            if self.arm_target[k] is None:
                target, pole = default, pole_def
            else:
                bump = _unit(f + l * (_SIGN[k] * 0.6))
                target = _blend_about(sh0, default, self.arm_target[k], w, bump)
                task_pole = pole_def if self.arm_pole[k] is None else self.arm_pole[k]
                pole = _unit(pole_def * (1.0 - w) + task_pole * w)
            # Never fold the arm completely (the wrist stays >= 0.35 arm lengths away).
            rel = target - sh0
            r = np.linalg.norm(rel, axis=-1, keepdims=True)
            target = sh0 + rel / np.maximum(r, 1e-9) * np.maximum(r, 0.35 * la)
            elev = 0.28 * np.clip((target[:, 2] - sh0[:, 2]) / la + 0.15, 0.0, 1.0)
            ang[:, 2 + k, 2] = _SIGN[k] * elev
            targets.append(target)
            poles.append(pole)
        mats = _euler(ang)
        rot[:, _NECK] = rot[:, _SPINE3] @ mats[:, 0]
        rot[:, _HEAD] = rot[:, _NECK] @ mats[:, 1]
        pos[:, _HEAD] = pos[:, _NECK] + _apply(rot[:, _NECK], off[_HEAD])
        for k in (0, 1):
            col, sh, el, wr = _ARM[k]
            rot[:, col] = rot[:, _SPINE3] @ mats[:, 2 + k]
            pos[:, sh] = pos[:, col] + _apply(rot[:, col], off[sh])
            l1, l2 = np.linalg.norm(off[el]), np.linalg.norm(off[wr])
            pole2 = _unit(l * (_SIGN[k] * 1.0) - _UP * 0.7 - f * 0.3)   # out, down, back
            mid, end, hinge = _two_bone(pos[:, sh], targets[k], poles[k], l1, l2,
                                        reach=0.995, soft=0.93, pole2=pole2)
            rot[:, sh], rot[:, el] = _limb_rotations(pos[:, sh], mid, end, hinge, _ARM_REST[k])
            rot[:, wr] = rot[:, el]
            pos[:, el] = pos[:, sh] + _apply(rot[:, sh], off[el])
            pos[:, wr] = pos[:, el] + _apply(rot[:, el], off[wr])
        self.arm_targets_final = targets

    def solve(self):
        self.solve_torso()
        self.solve_upper()


def _support_path(t, center, yaw, steps):
    """Pelvis path from the footprints: linear through the support centre at every landing
    (and at lift-offs that end a pause), so steady walking moves at a steady speed instead of
    stopping in every double support.

    t: (T,) s; center: (T, 2) raw centre of the two feet; yaw: (T,) unwrapped body yaw;
    steps: the feet's _Step list. Returns (center (T, 2), yaw (T,)).
    """
    T = len(t)

    def at(time):
        return min(max(int(round(time * FPS)), 0), T - 1)

    knots = [0]
    prev_land = -np.inf
    for st in sorted(steps, key=lambda x: x.t_land):
        if st.t_lift - prev_land > 0.25:
            knots.append(at(st.t_lift))
        knots.append(at(st.t_land))
        prev_land = st.t_land
    knots.append(T - 1)
    knots = np.unique(np.asarray(knots))
    out = np.stack([np.interp(np.arange(T), knots, center[knots, i]) for i in (0, 1)], -1)
    return out, np.interp(np.arange(T), knots, yaw[knots])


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


def _fk(rot, root, off):
    """Numpy forward kinematics from global rotations. rot (T,22,3,3), root (T,3), off (22,3)."""
    pos = np.zeros(rot.shape[:2] + (3,))
    pos[:, 0] = root
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        pos[:, j] = pos[:, p] + _apply(rot[:, p], off[j])
    return pos


# ------------------------------------------------------------------------------------------
# Scene helpers
# ------------------------------------------------------------------------------------------

class _Scene:
    """Per-clip random state shared by the kind functions: scales, delay, gaits, feet."""

    def __init__(self, rng, kind):
        self.rng = rng
        self.kind = kind
        self.heights = rng.uniform(*HEIGHT_RANGE, size=2)
        self.sa, self.sr = (float(h / _REST_HEIGHT) for h in self.heights)
        self.sm = 0.5 * (self.sa + self.sr)
        self.delay = float(rng.uniform(*REACTION_DELAY))
        self.gait_a = _sample_gait(rng, self.sa)
        self.gait_r = _sample_gait(rng, self.sr)
        self.width = rng.uniform(0.85, 1.3, size=2)
        self.splay = rng.uniform(0.0, 0.12, size=2)

    def feet(self, who, center, yaw, width=None, splay=None):
        i = 0 if who == "a" else 1
        return _Feet(self.sa if i == 0 else self.sr, center, yaw,
                     self.width[i] if width is None else width,
                     self.splay[i] if splay is None else splay)

    def u(self, lo, hi):
        return float(self.rng.uniform(lo, hi))

    def bodies(self, fa, fr, t_end):
        T = int(np.clip(round(t_end * FPS), MIN_FRAMES, MAX_FRAMES))
        self.T = T
        self.t = np.arange(T) / FPS
        return _Body(self.sa, fa, T, self.rng), _Body(self.sr, fr, T, self.rng)


def _face_prelude(sc: _Scene, D: float, max_time: float = 2.5):
    """Feet for a face-to-face interaction: the actor ends at (0, 0) facing +X, the reactor at
    (D, 0) facing -X. Randomly they already stand there, the actor walks in from some direction
    (the reactor turns to face), both walk towards each other, or the reactor first faces away
    and turns round as the actor comes. Returns (feet_a, feet_r, t_ready, mode)."""
    rng = sc.rng
    mode = rng.choice(["static", "actor_walks", "both_walk", "reactor_turns"],
                      p=[0.3, 0.35, 0.15, 0.2])
    if mode == "static":
        fa = sc.feet("a", (0.0, 0.0), sc.u(-0.08, 0.08))
        fr = sc.feet("r", (D, 0.0), np.pi + sc.u(-0.08, 0.08))
        t = sc.u(0.2, 0.6)
        ta = fa.walk_to(t, (0.0, 0.0), 0.0, sc.gait_a)
        tr = fr.walk_to(t + sc.delay, (D, 0.0), np.pi, sc.gait_r)
        return fa, fr, max(ta, tr, 0.4), mode
    if mode in ("actor_walks", "reactor_turns"):
        a = sc.u(0.8, 2.0) if mode == "actor_walks" else sc.u(0.4, 0.9)
        a = min(a, max_time * sc.gait_a.step_len / (sc.gait_a.swing + sc.gait_a.ds) - 0.2)
        phi = sc.u(-0.8, 0.8)
        start = -a * np.array([math.cos(phi), math.sin(phi)])
        fa = sc.feet("a", start, phi + sc.u(-0.15, 0.15))
        if mode == "actor_walks":
            look = math.atan2(start[1], start[0] - D)
            fr = sc.feet("r", (D, 0.0), look + sc.u(-0.2, 0.2))
        else:
            fr = sc.feet("r", (D, 0.0), np.pi + rng.choice([-1, 1]) * sc.u(1.0, 2.4))
        t = sc.u(0.1, 0.4)
        ta = fa.walk_to(t, (0.0, 0.0), 0.0, sc.gait_a, face="travel")
        tr = fr.walk_to(t + sc.delay, (D, 0.0), np.pi, sc.gait_r)
        return fa, fr, max(ta, tr), mode
    a1, a2 = sc.u(0.5, 1.2), sc.u(0.4, 1.0)
    fa = sc.feet("a", (-a1, sc.u(-0.3, 0.3)), sc.u(-0.2, 0.2))
    fr = sc.feet("r", (D + a2, sc.u(-0.3, 0.3)), np.pi + sc.u(-0.2, 0.2))
    t = sc.u(0.1, 0.4)
    ta = fa.walk_to(t, (0.0, 0.0), 0.0, sc.gait_a, face="travel")
    tr = fr.walk_to(t + sc.delay, (D, 0.0), np.pi, sc.gait_r, face="travel")
    return fa, fr, max(ta, tr), mode


def _meet_point(sh_a, sh_b, la, lb, z_pref, margin=0.92):
    """Per-frame point both hands can reach, between two shoulders.

    sh_a, sh_b: (T, 3) shoulders; la, lb: arm lengths; z_pref: (T,) or float preferred height.
    The point splits the horizontal shoulder gap in proportion to the arm lengths; its height is
    z_pref clamped to what both arms reach with ``margin``. -> (T, 3).
    """
    frac = la / (la + lb)
    p = sh_a + (sh_b - sh_a) * frac
    ha = np.linalg.norm((p - sh_a)[:, :2], axis=-1)
    hb = np.linalg.norm((p - sh_b)[:, :2], axis=-1)
    ra = np.sqrt(np.maximum((margin * la) ** 2 - ha ** 2, 0.0))
    rb = np.sqrt(np.maximum((margin * lb) ** 2 - hb ** 2, 0.0))
    lo = np.maximum(sh_a[:, 2] - ra, sh_b[:, 2] - rb)
    hi = np.minimum(sh_a[:, 2] + ra, sh_b[:, 2] + rb)
    z = np.clip(np.broadcast_to(z_pref, lo.shape), lo, np.maximum(lo, hi))
    out = p.copy()
    out[:, 2] = np.where(lo <= hi, z, 0.5 * (sh_a[:, 2] + sh_b[:, 2]))
    return out


def _hand_pair(P, a_pos, b_pos, gap):
    """Two wrist targets ``gap`` apart around P, each on its own person's side. (T,3) each."""
    e = _unit(_horizontal(b_pos - a_pos))
    return P - e * (0.5 * gap), P + e * (0.5 * gap)


def _look_at_each_other(A: _Body, B: _Body):
    A.look_target = B.joints[:, _HEAD].copy()
    B.look_target = A.joints[:, _HEAD].copy()


def _pick(rng, options, k=3):
    idx = rng.choice(len(options), size=k, replace=False)
    return [options[i] for i in idx]


# ------------------------------------------------------------------------------------------
# Kinds (scene frame: the actor faces +X from near the origin; right-handed version)
# Each returns (A, B, texts, info); info["contact"] is a (T,) bool of interaction frames.
# ------------------------------------------------------------------------------------------

def _kind_handshake(sc: _Scene):
    D = sc.u(0.68, 0.8) * sc.sm
    fa, fr, t0, mode = _face_prelude(sc, D)
    ta = t0 + sc.u(0.1, 0.4)
    da, dr = sc.u(0.5, 0.8), sc.u(0.45, 0.7)
    tr = ta + sc.delay
    tc = max(ta + da, tr + dr)
    cycles, freq = sc.u(2.0, 3.5), sc.u(1.8, 2.6)
    t_rel = tc + cycles / freq + sc.u(0.05, 0.25)
    t_end = t_rel + sc.u(1.0, 1.6)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    lean_a, lean_r = sc.u(0.04, 0.14), sc.u(0.04, 0.14)
    A.spine[:, 1] += lean_a * _window(t, ta, ta + da, t_rel, t_rel + 0.6)
    B.spine[:, 1] += lean_r * _window(t, tr, tr + dr, t_rel, t_rel + 0.6)
    A.solve_torso()
    B.solve_torso()
    sa, sb = A.shoulder(1), B.shoulder(1)
    z = 0.5 * (sa[:, 2] + sb[:, 2]) - sc.u(0.32, 0.42) * sc.sm
    P = _meet_point(sa, sb, A.arm_length(1), B.arm_length(1), z)
    amp = sc.u(0.025, 0.05) * sc.sm
    osc = (amp * np.sin(2 * np.pi * freq * (t - tc))
           * _window(t, tc - 0.05, tc + 0.15, t_rel - 0.15, t_rel))
    P[:, 2] += osc
    wa_t, wb_t = _hand_pair(P, A.joints[:, 0], B.joints[:, 0], 0.05)
    wa = _window(t, ta, ta + da, t_rel, t_rel + sc.u(0.5, 0.7))
    wb = _window(t, tr, tr + dr, t_rel + sc.u(0.0, 0.15), t_rel + sc.u(0.6, 0.8))
    A.set_arm(1, wa_t, wa, pole_local=(-0.3, 0.7, -1.0))
    B.set_arm(1, wb_t, wb, pole_local=(-0.3, 0.7, -1.0))
    _look_at_each_other(A, B)
    hands = 0.5 * (wa_t + wb_t)
    gl = 0.35 * _window(t, tc - 0.3, tc, tc + 0.4, tc + 0.8)[:, None]
    A.look_target = A.look_target * (1 - gl) + hands * gl
    B.look_target = B.look_target * (1 - gl) + hands * gl
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people shake hands.",
        "One person offers a {hand} hand and the other shakes it.",
        "A person reaches out with the {hand} hand, and the other person takes it and shakes it.",
        "The two greet each other with a handshake.",
        "Someone extends a hand for a handshake; the other person responds and they shake hands.",
        "One person holds out the {hand} hand, the other grasps it and they shake it up and down.",
        "After a short pause, the second person accepts the first person's handshake.",
    ]
    return A, B, texts, {"contact": (wa > 0.999) & (wb > 0.999), "mode": mode,
                         "hand_pairs": [(1, 1)]}


def _kind_high_five(sc: _Scene):
    D = sc.u(0.6, 0.72) * sc.sm
    fa, fr, t0, mode = _face_prelude(sc, D)
    ta = t0 + sc.u(0.1, 0.4)
    da, dr = sc.u(0.35, 0.6), sc.u(0.3, 0.5)
    tr = ta + sc.delay
    th = max(ta + da, tr + dr) + sc.u(0.0, 0.2)
    dh, hold = sc.u(0.14, 0.24), sc.u(0.08, 0.16)
    t_rel = th + dh + hold
    t_end = t_rel + sc.u(1.2, 1.8)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    sa, sb = A.shoulder(1), B.shoulder(1)
    z = np.maximum(sa[:, 2], sb[:, 2]) + sc.u(0.22, 0.34) * sc.sm
    P = _meet_point(sa, sb, A.arm_length(1), B.arm_length(1), z)
    pa, pb = _hand_pair(P, A.joints[:, 0], B.joints[:, 0], 0.05)
    ready_a = A.local_point(sa, np.array([0.12, -0.06, 0.33]) * A.s)
    ready_b = B.local_point(sb, np.array([0.12, -0.06, 0.33]) * B.s)
    hit = _window(t, th, th + dh, t_rel, t_rel + 0.25)[:, None]
    wa = _window(t, ta, ta + da, t_rel + 0.1, t_rel + sc.u(0.5, 0.8))
    wb = _window(t, tr, tr + dr, t_rel + 0.1, t_rel + sc.u(0.5, 0.8))
    A.set_arm(1, ready_a * (1 - hit) + pa * hit, wa, pole_local=(0.0, 1.0, -0.6))
    B.set_arm(1, ready_b * (1 - hit) + pb * hit, wb, pole_local=(0.0, 1.0, -0.6))
    A.spine[:, 1] += 0.06 * hit[:, 0]
    B.spine[:, 1] += 0.06 * hit[:, 0]
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people give each other a high five.",
        "One person raises the {hand} hand and the other slaps it in a high five.",
        "A person lifts a hand up high, and the other person high-fives it.",
        "The first person holds up a palm and the second person claps it with their own.",
        "They celebrate with a high five.",
        "Someone puts a {hand} hand up and the other person answers with a high five.",
    ]
    return A, B, texts, {"contact": (hit[:, 0] > 0.999) & (wa > 0.999) & (wb > 0.999),
                         "mode": mode, "hand_pairs": [(1, 1)]}


def _wave_target(body: _Body, side, t, t0, t1, freq, amp, raise_local):
    sh = body.shoulder(side)
    loc = np.array(raise_local) * body.s * np.array([1.0, _SIGN[side], 1.0])
    base = body.local_point(sh, loc)
    f, l = body.chest_frame()
    osc = amp * np.sin(2 * np.pi * freq * (t - t0)) * _window(t, t0, t0 + 0.25, t1 - 0.25, t1)
    return base + l * osc[:, None]


def _kind_wave_back(sc: _Scene):
    D = sc.u(1.8, 4.0)
    fa, fr, t0, mode = _face_prelude(sc, D, max_time=1.8)
    ta = t0 + sc.u(0.1, 0.5)
    na, fqa = sc.u(2.5, 4.5), sc.u(1.6, 2.4)
    tr = ta + sc.delay + sc.u(0.0, 0.3)
    nr, fqr = sc.u(2.0, 4.0), sc.u(1.6, 2.4)
    ra, rr = sc.u(0.4, 0.6), sc.u(0.4, 0.6)
    ea = ta + ra + na / fqa
    er = tr + rr + nr / fqr
    t_end = max(ea, er) + sc.u(0.8, 1.3)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    side_r = 1 if sc.rng.random() < 0.75 else 0
    up_a = (sc.u(0.05, 0.15), sc.u(0.15, 0.25), sc.u(0.3, 0.4))
    up_r = (sc.u(0.05, 0.15), sc.u(0.15, 0.25), sc.u(0.3, 0.4))
    A.set_arm(1, _wave_target(A, 1, t, ta + ra, ea, fqa, sc.u(0.06, 0.11) * A.s, up_a),
              _window(t, ta, ta + ra, ea, ea + 0.6), pole_local=(0.0, 1.0, -0.5))
    B.set_arm(side_r, _wave_target(B, side_r, t, tr + rr, er, fqr, sc.u(0.06, 0.11) * B.s, up_r),
              _window(t, tr, tr + rr, er, er + 0.6), pole_local=(0.0, 1.0, -0.5))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person waves and the other waves back.",
        "A person raises the {hand} hand and waves at someone, who waves back.",
        "Two people wave at each other from a distance.",
        "Someone greets the other person with a wave, and the other person returns the wave.",
        "The first person waves hello; the second person notices and waves in return.",
        "One person waves the {hand} hand to say hello and the other answers with a wave.",
    ]
    contact = (A.arm_w[1] > 0.999) & (B.arm_w[side_r] > 0.999)
    return A, B, texts, {"contact": contact, "mode": mode, "hand_pairs": []}


def _kind_hug(sc: _Scene):
    D0 = sc.u(1.1, 1.6)
    Dh = sc.u(0.3, 0.35) * sc.sm
    off = sc.u(0.03, 0.05) * sc.sm      # each body a little to its own right: heads pass
    rng = sc.rng
    fa = sc.feet("a", (0.0, 0.0), sc.u(-0.05, 0.05))
    fr = sc.feet("r", (D0, 0.0), np.pi + sc.u(-0.1, 0.1))
    t1 = sc.u(0.3, 0.7)
    xr = D0 - sc.u(0.12, 0.3)
    xa = xr - Dh
    ga = _sample_gait(rng, sc.sa)
    ga.step_len = min(ga.step_len, 0.45 * sc.sa)
    ta = fa.walk_to(t1 + 0.2, (xa, -off), 0.0, ga)
    tr = fr.walk_to(t1 + sc.delay + 0.2, (xr, off), np.pi, sc.gait_r)
    t_wrap = max(ta, tr) - 0.1
    dw = sc.u(0.45, 0.7)
    hold = sc.u(1.0, 1.8)
    t_rel = t_wrap + dw + hold
    back = sc.rng.random() < 0.6
    t_back = t_rel + sc.u(0.3, 0.5)
    if back:
        fa.walk_to(t_back, (xa - sc.u(0.2, 0.35), -off), 0.0, _sample_gait(rng, sc.sa))
        fr.walk_to(t_back + sc.delay * 0.5, (xr + sc.u(0.2, 0.35), off), np.pi, sc.gait_r)
    t_end = t_rel + sc.u(1.2, 1.8)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    lean = _window(t, t_wrap - 0.3, t_wrap + dw, t_rel, t_rel + 0.6)
    for body in (A, B):
        body.pitch += sc.u(0.1, 0.15) * lean
        body.spine[:, 1] += sc.u(0.1, 0.16) * lean
        body.spine[:, 2] += sc.u(0.06, 0.1) * lean   # upper body a little to its own right
    rock_f = sc.u(0.4, 0.7)
    rock = sc.u(0.04, 0.09) * np.sin(2 * np.pi * rock_f * (t - t_wrap)) * lean
    A.spine[:, 0] += rock
    B.spine[:, 0] += rock
    A.solve_torso()
    B.solve_torso()
    ob_a = _window(t, t1, t1 + 0.5, t_wrap, t_wrap + dw)
    ob_r = _window(t, t1 + sc.delay, t1 + sc.delay + 0.5, t_wrap, t_wrap + dw)
    wrap = _window(t, t_wrap, t_wrap + dw, t_rel, t_rel + 0.5)
    contact = wrap > 0.999
    a_over = sc.heights[0] >= sc.heights[1] - 0.05   # the taller one's arms go over
    hug_lat, hug_depth = sc.u(0.1, 0.14), sc.u(0.1, 0.14)
    for body, partner, ob, over in ((A, B, ob_a, a_over), (B, A, ob_r, not a_over)):
        pf, pl = partner.chest_frame()
        for k in (0, 1):
            sh = body.shoulder(k)
            opened = body.local_point(sh, np.array([0.28, _SIGN[k] * 0.22, -0.08]) * body.s)
            lateral = np.sum((sh - partner.joints[:, _SPINE3]) * pl, -1, keepdims=True)
            # Wrists around the partner's back, outside the torso (the forearm is straight, so
            # the wrist sits behind the shoulder blade rather than on the spine).
            lat = np.sign(lateral) * hug_lat * partner.s
            if over:
                anchor = partner.joints[:, _SPINE3] + 0.04 * partner.s * _UP
            else:
                anchor = partner.joints[:, _SPINE2] - 0.02 * partner.s * _UP
            back = anchor - pf * (hug_depth * partner.s) + pl * lat
            w_wrap = wrap[:, None]
            tgt = opened * (1 - w_wrap) + back * w_wrap
            weight = np.maximum(ob, wrap)
            # Elbows out to the sides of the partner's torso.
            pole = pl * np.sign(lateral) - _UP * (0.3 if over else 0.6) - pf * 0.2
            pole_open = body.local_point(np.zeros_like(sh), np.array([-0.1, _SIGN[k], -0.5]))
            body.set_arm(k, tgt, weight, pole=pole * w_wrap + pole_open * (1 - w_wrap))
    A.look_target = B.joints[:, _HEAD] + B.left * (0.5 * lean[:, None]) + 0.0
    B.look_target = A.joints[:, _HEAD] + A.left * (0.5 * lean[:, None])
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people hug each other.",
        "One person opens their arms and the other steps in for a hug.",
        "The two embrace, wrapping their arms around each other's backs.",
        "A person walks up to the other with open arms and they hug.",
        "They give each other a warm hug and then let go.",
        "One person approaches and hugs the other, who hugs back.",
    ]
    return A, B, texts, {"contact": contact, "mode": "approach", "hand_pairs": []}


def _kind_push(sc: _Scene):
    rng = sc.rng
    D0 = sc.u(0.95, 1.25) * sc.sm
    Dp = sc.u(0.48, 0.56) * sc.sm
    fa, fr, t0, mode = _face_prelude(sc, D0, max_time=1.8)
    t1 = t0 + sc.u(0.1, 0.4)
    ga = _sample_gait(rng, sc.sa)
    ta = fa.walk_to(t1, (D0 - Dp, 0.0), 0.0, ga)
    tc = ta + sc.u(0.05, 0.15)
    follow = sc.u(0.2, 0.3)
    t_react = max(tc + sc.u(0.05, 0.12), t1 + sc.delay)
    n_steps = int(rng.integers(1, 4))
    fast = _sample_gait(rng, sc.sr, fast=True)
    dist = sc.u(0.22, 0.35) * sc.sr * n_steps
    fast.step_len = dist / n_steps + 1e-3
    side_drift = sc.u(-0.15, 0.15) * dist
    t_stop = fr.walk_to(t_react, (D0 + dist, side_drift), np.pi + sc.u(-0.2, 0.2), fast)
    t_end = max(t_stop, tc + follow) + sc.u(1.2, 2.0)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    jolt = _window(t, tc, tc + 0.15, tc + 0.25, t_stop + 0.5)
    B.spine[:, 1] -= sc.u(0.15, 0.3) * jolt
    B.shift[:, 0] -= sc.u(0.03, 0.06) * B.s * jolt
    push_lean = _window(t, t1, tc, tc + follow, tc + follow + 0.6)
    A.spine[:, 1] += sc.u(0.1, 0.2) * push_lean
    A.solve_torso()
    B.solve_torso()
    bf, bl = B.chest_frame()
    chest = B.joints[:, _SPINE3] + bf * (0.09 * B.s) - _UP * (0.03 * B.s)
    w_push = _window(t, t1 + 0.05, tc, tc + follow, tc + follow + sc.u(0.4, 0.6))
    for k in (0, 1):
        sh = A.shoulder(k)
        lat = np.sign(np.sum((sh - B.joints[:, _SPINE3]) * bl, -1, keepdims=True))
        A.set_arm(k, chest + bl * lat * (0.1 * B.s), w_push, pole_local=(-0.2, 0.8, -1.0))
    flail = _window(t, t_react, t_react + 0.25, t_stop, t_stop + 0.6)
    for k in (0, 1):
        sh = B.shoulder(k)
        out = B.local_point(sh, np.array([sc.u(0.05, 0.25), _SIGN[k] * sc.u(0.3, 0.4),
                                          sc.u(-0.25, 0.0)]) * B.s)
        B.set_arm(k, out, flail * sc.u(0.6, 1.0), pole_local=(-0.5, 0.5, -0.5))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    steps_word = {1: "a step", 2: "two steps", 3: "a few steps"}[n_steps]
    texts = [
        "One person pushes the other, who stumbles backwards.",
        "A person shoves the other person in the chest with both hands, and the other "
        "staggers back.",
        "Someone pushes the other away; the other person loses balance and steps back.",
        f"The first person pushes the second person, who takes {steps_word} backwards.",
        f"One person walks up and pushes the other, who stumbles back {steps_word}.",
        "One person pushes the other person hard on the chest and the other is knocked back.",
    ]
    return A, B, texts, {"contact": w_push > 0.999, "mode": mode, "hand_pairs": []}


def _kind_pull_by_hand(sc: _Scene):
    rng = sc.rng
    D = sc.u(0.66, 0.76) * sc.sm
    fa, fr, t0, mode = _face_prelude(sc, D, max_time=1.6)
    ta = t0 + sc.u(0.1, 0.3)
    da, dr = sc.u(0.5, 0.7), sc.u(0.45, 0.65)
    tr = ta + sc.delay
    tg = max(ta + da, tr + dr)
    dist = sc.u(0.6, 1.2) * sc.sm
    ga = _sample_gait(rng, sc.sa)
    ga.step_len = sc.u(0.26, 0.34) * sc.sa
    gr = _sample_gait(rng, sc.sr)
    gr.step_len = ga.step_len * sc.sr / sc.sa
    gr.swing, gr.ds = ga.swing, ga.ds
    t_pull = tg + sc.u(0.1, 0.3)
    lag = sc.u(0.2, 0.4)
    turn = sc.u(-0.3, 0.3)
    end_a = np.array([-dist * math.cos(turn), -dist * math.sin(turn)])
    end_r = end_a + D * np.array([math.cos(turn), math.sin(turn)])
    t_a = fa.walk_to(t_pull, end_a, turn, ga)
    t_r = fr.walk_to(t_pull + lag, end_r, turn + np.pi, gr)
    t_rel = max(t_a, t_r) + sc.u(0.2, 0.5)
    t_end = t_rel + sc.u(0.9, 1.4)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    pull = _window(t, t_pull - 0.2, t_pull + 0.2, max(t_a, t_r) - 0.2, t_rel)
    A.spine[:, 1] -= sc.u(0.05, 0.12) * pull
    B.spine[:, 1] += sc.u(0.08, 0.16) * pull
    A.solve_torso()
    B.solve_torso()
    sa, sb = A.shoulder(1), B.shoulder(0)
    z = 0.5 * (sa[:, 2] + sb[:, 2]) - sc.u(0.3, 0.4) * sc.sm
    P = _meet_point(sa, sb, A.arm_length(1), B.arm_length(0), z, margin=0.96)
    pa, pb = _hand_pair(P, A.joints[:, 0], B.joints[:, 0], 0.05)
    wa = _window(t, ta, ta + da, t_rel, t_rel + 0.6)
    wb = _window(t, tr, tr + dr, t_rel, t_rel + 0.6)
    A.set_arm(1, pa, wa, pole_local=(-0.2, 0.8, -1.0))
    B.set_arm(0, pb, wb, pole_local=(-0.2, 0.8, -1.0))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person takes the other by the hand and pulls them along.",
        "A person grabs the other person's hand and walks backwards, pulling them forward.",
        "Someone holds the other's hand and leads them a few steps.",
        "The first person pulls the second person by the hand, and the second person follows.",
        "One person takes the other's {other} hand with the {hand} hand and draws them closer.",
        "A person reaches for the other's hand and tugs them forward, and the other follows.",
    ]
    return A, B, texts, {"contact": (wa > 0.999) & (wb > 0.999), "mode": mode,
                         "hand_pairs": [(1, 0)]}


def _kind_bow(sc: _Scene):
    D = sc.u(1.2, 2.2)
    fa, fr, t0, mode = _face_prelude(sc, D, max_time=2.0)
    ta = t0 + sc.u(0.2, 0.5)
    dn_a, hold_a, up_a = sc.u(0.6, 1.0), sc.u(0.3, 0.9), sc.u(0.6, 0.9)
    tr = ta + sc.delay + sc.u(0.0, 0.3)
    dn_r, hold_r, up_r = sc.u(0.6, 1.0), sc.u(0.3, 0.9), sc.u(0.6, 0.9)
    t_end = max(ta + dn_a + hold_a + up_a, tr + dn_r + hold_r + up_r) + sc.u(0.6, 1.2)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    infos = []
    for body, t_b, dn, hold, up in ((A, ta, dn_a, hold_a, up_a), (B, tr, dn_r, hold_r, up_r)):
        w = _window(t, t_b, t_b + dn, t_b + dn + hold, t_b + dn + hold + up)
        depth = sc.u(0.35, 0.75)
        body.pitch += depth * w
        body.spine[:, 1] += sc.u(0.1, 0.25) * w
        body.shift[:, 0] -= 0.14 * body.s * math.sin(depth) * w
        body.look_w = 1.0 - 0.8 * w
        body.head_pitch += 0.3 * w
        infos.append(w)
    A.solve_torso()
    B.solve_torso()
    hands_front = sc.rng.random() < 0.5
    for body, w in zip((A, B), infos):
        for k in (0, 1):
            hip, knee = _LEG[k][:2]
            thigh = 0.45 * body.joints[:, hip] + 0.55 * body.joints[:, knee]
            f, l = body.chest_frame()
            inward = -0.06 if hands_front else 0.03
            tgt = thigh + f * (0.09 * body.s) + l * (_SIGN[k] * inward * body.s)
            body.set_arm(k, tgt, 0.8 * w, pole_local=(-0.6, 0.6, 0.0))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people bow to each other.",
        "One person bows and the other bows back.",
        "A person bends forward at the waist in a bow; the other person returns the bow.",
        "The first person bows politely, and the second person answers with a bow.",
        "They face each other and bow in greeting.",
        "One person bows to the other, who then bows in return.",
    ]
    contact = (infos[0] > 0.5) | (infos[1] > 0.5)
    return A, B, texts, {"contact": contact, "mode": mode, "hand_pairs": []}


def _kind_walk_together(sc: _Scene):
    rng = sc.rng
    side = 1.0 if rng.random() < 0.5 else -1.0
    lat = sc.u(0.55, 0.85)
    behind = sc.u(0.0, 0.35)
    L = sc.u(2.5, 4.2)
    curve = sc.u(-0.35, 0.35)
    fa = sc.feet("a", (0.0, 0.0), sc.u(-0.1, 0.1))
    fr = sc.feet("r", (-behind, side * lat), sc.u(-0.1, 0.1))
    t1 = sc.u(0.3, 0.8)
    mid = np.array([L / 2, 0.0])
    dirn = np.array([math.cos(curve), math.sin(curve)])
    end = mid + dirn * L / 2
    n1 = np.array([0.0, 1.0])
    n2 = np.array([-dirn[1], dirn[0]])
    n12 = _unit(n1 + n2)
    ga, gr = sc.gait_a, sc.gait_r
    gr.swing, gr.ds = ga.swing * sc.u(0.95, 1.0), ga.ds
    ta = fa.walk_to(t1, mid, curve / 2, ga, stop=False)
    ta = fa.walk_to(ta + ga.ds, end, curve, ga)
    mid_r = mid + n12 * side * lat / max(np.dot(n12, n1), 0.5)
    end_r = end + n2 * side * lat
    tr = fr.walk_to(t1 + sc.delay, mid_r, curve / 2, gr, stop=False)
    tr = fr.walk_to(tr + gr.ds, end_r, curve, gr)
    t_end = max(ta, tr) + sc.u(0.6, 1.2)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    for body, partner in ((A, B), (B, A)):
        # Look ahead, with a glance at the partner (both look points at the same distance,
        # so the head turns at an even rate).
        dist = np.linalg.norm(partner.joints[:, _HEAD] - body.joints[:, _NECK], axis=-1)
        ahead = body.joints[:, _NECK] + body.fwd * dist[:, None] + 0.03 * _UP
        tg = sc.u(0.8, max(1.0, t_end - 2.0))
        g = _window(t, tg, tg + 0.4, tg + 0.8, tg + 1.2)[:, None] * sc.u(0.0, 1.0)
        body.look_target = ahead * (1 - g) + partner.joints[:, _HEAD] * g
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people walk side by side.",
        "One person starts walking and the other walks along beside them.",
        "The two people walk forward together.",
        "A person begins to walk and the other person follows, walking next to them.",
        "They walk together in the same direction, side by side.",
        "One person sets off and the other person catches up and walks alongside.",
    ]
    moving = np.zeros(A.T, bool)
    moving[int(t1 * FPS):] = True
    return A, B, texts, {"contact": moving, "mode": "side_by_side", "hand_pairs": []}


_DANCE_POSES = {
    "down": None,
    "up": (0.08, 0.12, 0.45),
    "out": (0.12, 0.42, 0.08),
    "front": (0.38, 0.05, 0.02),
    "hip": (-0.05, 0.2, -0.32),
}


def _kind_dance_mirror(sc: _Scene):
    rng = sc.rng
    D = sc.u(1.0, 1.6)
    fa, fr, t0, mode = _face_prelude(sc, D, max_time=1.5)
    beat = sc.u(0.5, 0.68)
    ts = t0 + sc.u(0.2, 0.5)
    room = (MAX_FRAMES / FPS - 0.8 - ts - sc.delay) / (2 * beat)
    n = int(np.clip(rng.integers(3, 7), 2, max(2, math.floor(room))))
    amp = sc.u(0.22, 0.38)
    d0 = 1.0 if rng.random() < 0.5 else -1.0
    moves, y = [], 0.0
    for i in range(n):
        d = (d0 * (1 if i % 2 == 0 else -1) if rng.random() < 0.8
             else -d0 * (1 if i % 2 == 0 else -1))
        y = float(np.clip(y + d * amp, -0.8, 0.8))
        poses = [rng.choice(list(_DANCE_POSES)) for _ in range(2)]
        if rng.random() < 0.3:
            poses[1] = poses[0]
        moves.append((y, poses))
    ga = _Gait(amp, beat * 0.45, beat * 0.05, 0.05 * sc.sa, 0.05)
    gr = _Gait(amp, beat * 0.45, beat * 0.05, 0.05 * sc.sr, 0.05)
    key_a, key_r = [], []
    for i, (y, poses) in enumerate(moves):
        tb = ts + i * beat * 2
        fa.walk_to(tb, (0.0, y), 0.0, ga)
        fr.walk_to(tb + sc.delay, (D, y), np.pi, gr)
        key_a.append((tb, poses))
        key_r.append((tb + sc.delay, poses[::-1]))   # mirror: the arm on the same world side
    t_last = ts + n * beat * 2 + sc.delay
    t_end = t_last + sc.u(0.6, 1.0)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    bounce = sc.u(0.015, 0.035)
    for body, keys in ((A, key_a), (B, key_r)):
        tb0 = keys[0][0]
        active = _window(t, tb0 - 0.2, tb0, keys[-1][0] + 2 * beat, keys[-1][0] + 2 * beat + 0.4)
        body.drop += bounce * body.s * np.abs(np.sin(np.pi * (t - tb0) / beat)) * active
        body.spine[:, 2] += 0.06 * np.sin(np.pi * (t - tb0) / beat) * active
    A.solve_torso()
    B.solve_torso()
    for body, keys in ((A, key_a), (B, key_r)):
        for k in (0, 1):
            times, locs, ws = [], [], []
            for tb, poses in keys:
                p = _DANCE_POSES[poses[k]]
                times.append(tb + 0.5 * beat)
                locs.append((0.2, 0.2, -0.3) if p is None else p)
                ws.append(0.0 if p is None else 1.0)
            times.append(keys[-1][0] + 2 * beat)
            locs.append((0.2, 0.2, -0.3))
            ws.append(0.0)
            loc = _keys_about(t, times, np.array(locs) * body.s) * np.array([1.0, _SIGN[k], 1.0])
            w = _keys(t, [times[0] - 0.5 * beat] + times, [0.0] + ws)
            tgt = body.local_point(body.shoulder(k), loc)
            body.set_arm(k, tgt, w, pole_local=(-0.3, 1.0, -0.6))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people dance facing each other, mirroring each other's steps.",
        "One person dances side to side and the other copies the moves like a mirror.",
        "A person does a dance step and the other person mirrors it.",
        "The two dance together; the second person follows the first person's steps.",
        "They face each other and step from side to side in rhythm, moving their arms.",
        "One person leads a little dance and the other person imitates it as a mirror image.",
    ]
    contact = (t >= key_r[0][0]) & (t <= key_a[-1][0] + beat)
    return A, B, texts, {"contact": contact, "mode": mode, "hand_pairs": []}


def _kind_dodge_punch(sc: _Scene):
    rng = sc.rng
    D = sc.u(0.62, 0.74) * sc.sm
    fa, fr, t0, mode = _face_prelude(sc, D, max_time=1.6)
    delay = sc.u(0.2, 0.32)     # quick: the dodge must land before the punch does
    sc.delay = delay
    t_guard = t0 + sc.u(0.0, 0.2)
    tw = t_guard + sc.u(0.4, 0.7)
    wind = sc.u(0.28, 0.42)
    punch = sc.u(0.16, 0.24)
    t_dodge = tw + delay
    dodge_dur = sc.u(0.22, 0.3)
    wind = max(wind, t_dodge + dodge_dur - 0.02 - punch - tw)
    t_hit = tw + wind + punch
    t_back = t_hit + sc.u(0.05, 0.12)
    t_recover = t_hit + sc.u(0.4, 0.7)
    style = rng.choice(["lean_left", "lean_right", "duck", "sway_back", "step_side"])
    if style == "step_side":
        dy = rng.choice([-1.0, 1.0]) * sc.u(0.25, 0.35)
        fr.walk_to(t_dodge, (D + sc.u(0.0, 0.1), dy), np.pi + sc.u(-0.2, 0.2),
                   _sample_gait(rng, sc.sr, fast=True))
    elif style == "sway_back":
        fr.walk_to(t_dodge + 0.05, (D + sc.u(0.2, 0.3), 0.0), np.pi,
                   _sample_gait(rng, sc.sr, fast=True))
    # The actor lunges: the foot opposite the punching hand steps in with the punch, then back.
    c0, y0 = fa.center()
    fwd0 = np.array([math.cos(y0), math.sin(y0)])
    lunge_gait = _sample_gait(rng, sc.sa, fast=True)
    fa.step(0, tw + wind - 0.1, punch + 0.12, c0 + fwd0 * sc.u(0.3, 0.45) * sc.sa, y0,
            lunge_gait, heel=0.06)
    t_end = fa.step(0, t_recover, sc.u(0.3, 0.4), c0, y0, lunge_gait, heel=0.06)
    t_end = max(t_recover, t_end) + sc.u(0.9, 1.5)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    dw = _window(t, t_dodge, t_dodge + dodge_dur, t_hit + 0.2, t_recover + 0.3)
    if style in ("lean_left", "lean_right"):
        sgn = 1.0 if style == "lean_right" else -1.0
        B.spine[:, 2] += sgn * sc.u(0.35, 0.5) * dw
        B.shift[:, 1] -= sgn * sc.u(0.06, 0.1) * B.s * dw
        B.drop += sc.u(0.03, 0.06) * B.s * dw
    elif style == "duck":
        B.drop += sc.u(0.2, 0.28) * B.s * dw
        B.pitch += sc.u(0.15, 0.25) * dw
        B.spine[:, 1] += sc.u(0.15, 0.3) * dw
        B.shift[:, 0] -= 0.12 * B.s * dw      # duck down and back, away from the fists
    elif style == "sway_back":
        B.spine[:, 1] -= sc.u(0.3, 0.45) * dw
        B.shift[:, 0] -= sc.u(0.05, 0.08) * B.s * dw
    else:
        B.spine[:, 2] += -np.sign(dy) * 0.2 * dw
    guard_w = _window(t, t_guard, t_guard + 0.35, t_recover, t_recover + 0.5)
    A.spine[:, 0] -= 0.25 * _window(t, tw + wind, t_hit, t_back, t_recover)
    A.spine[:, 0] += 0.12 * _window(t, tw, tw + wind, tw + wind, t_hit)
    A.spine[:, 1] += 0.1 * _window(t, tw + wind, t_hit, t_back, t_recover)
    B.solve_torso()
    A.solve_torso()
    B.look_target = A.joints[:, _HEAD].copy()
    B.solve_upper()
    head = B.joints[min(int(tw * FPS), B.T - 1), _HEAD]
    A.look_target = B.joints[:, _HEAD].copy()
    guards = []
    for k in (0, 1):
        sh = A.shoulder(k)
        guards.append(A.local_point(sh, np.array([0.26, -_SIGN[k] * 0.12, 0.02]) * A.s))
        A.set_arm(k, guards[k], guard_w, pole_local=(-0.2, 0.6, -1.0))
    sh = A.shoulder(1)
    chamber = A.local_point(sh, np.array([0.17, 0.07, -0.06]) * A.s)
    extend = 1.0
    info_min = None
    for _ in range(6):
        to_head = head[None] - sh
        reach = np.minimum(np.linalg.norm(to_head, axis=-1, keepdims=True) * extend,
                           A.arm_length(1))
        goal = sh + _unit(to_head) * reach      # towards where the head was, up to arm's reach
        w_ch = _window(t, tw, tw + wind, tw + wind, tw + wind + 0.01)[:, None]
        w_pu = _window(t, tw + wind, t_hit, t_back, t_back + 0.3)[:, None]
        tgt = guards[1] * (1 - w_ch - w_pu) + chamber * w_ch + goal * w_pu
        A.set_arm(1, tgt, guard_w, pole_local=(-0.2, 0.6, -1.0))
        A.solve_upper()
        gap = np.linalg.norm(A.joints[:, 20:22] - B.joints[:, None, _HEAD], axis=-1)
        info_min = float(gap.min())
        if info_min > PUNCH_CLEARANCE + 0.03:
            break
        extend *= 0.85
    texts = [
        "One person throws a punch and the other dodges it.",
        "A person swings a {hand} punch at the other person, who {dodge} to avoid it.",
        "Someone punches at the other's head; the other person evades the blow.",
        "The first person attacks with a punch and the second person dodges.",
        "One person tries to hit the other, but the other {dodge} and avoids the punch.",
        "A person raises the fists and punches with the {hand} hand; the other {dodge} in time.",
    ]
    words = {"lean_left": "leans to the side", "lean_right": "leans to the side",
             "duck": "ducks", "sway_back": "sways back", "step_side": "steps aside"}
    contact = _window(t, tw, t_hit, t_hit, t_back) > 0.5
    return A, B, texts, {"contact": contact, "mode": mode, "hand_pairs": [],
                         "dodge": words[style], "punch_gap": info_min}


def _kind_pass_object(sc: _Scene):
    rng = sc.rng
    D = sc.u(0.78, 0.95) * sc.sm
    fa, fr, t0, mode = _face_prelude(sc, D)
    ta = t0 + sc.u(0.2, 0.5)
    da, dr = sc.u(0.6, 0.9), sc.u(0.5, 0.8)
    tr = ta + sc.delay + sc.u(0.0, 0.2)
    tm = max(ta + da, tr + dr)
    hold = sc.u(0.3, 0.6)
    t_rel = tm + hold
    t_end = t_rel + sc.u(1.2, 1.7)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    side_r = 1 if rng.random() < 0.7 else 0
    A.spine[:, 1] += 0.08 * _window(t, ta, ta + da, t_rel, t_rel + 0.5)
    B.spine[:, 1] += 0.08 * _window(t, tr, tr + dr, t_rel, t_rel + 0.5)
    A.solve_torso()
    B.solve_torso()
    sa, sb = A.shoulder(1), B.shoulder(side_r)
    z = 0.5 * (sa[:, 2] + sb[:, 2]) - sc.u(0.3, 0.4) * sc.sm
    P = _meet_point(sa, sb, A.arm_length(1), B.arm_length(side_r), z)
    P[:] = P[min(int(tm * FPS), A.T - 1)]   # the object is held still while it changes hands
    pa, pb = _hand_pair(P, A.joints[:, 0], B.joints[:, 0], 0.06)
    hold_a = A.local_point(sa, np.array([0.25, 0.1, -0.33]) * A.s)
    hold_b = B.local_point(sb, np.array([0.25, 0.1 * _SIGN[1 - side_r], -0.33]) * B.s)
    ext_a = _ramp(t, ta, ta + da)[:, None]
    wa = 1.0 - _ramp(t, t_rel, t_rel + sc.u(0.5, 0.7))
    A.set_arm(1, hold_a * (1 - ext_a) + pa * ext_a, wa, pole_local=(-0.3, 0.7, -1.0))
    take = _ramp(t, t_rel + 0.1, t_rel + sc.u(0.6, 0.8))[:, None]
    wb = _ramp(t, tr, tr + dr)
    B.set_arm(side_r, pb * (1 - take) + hold_b * take, wb, pole_local=(-0.3, 0.7, -1.0))
    _look_at_each_other(A, B)
    g = 0.6 * _window(t, ta + 0.2, tm - 0.2, t_rel, t_rel + 0.5)[:, None]
    A.look_target = A.look_target * (1 - g) + P * g
    B.look_target = B.look_target * (1 - g) + P * g
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person hands an object to the other.",
        "A person passes something to the other person, who takes it.",
        "Someone holds out an item with the {hand} hand and the other person takes it.",
        "The first person gives an object to the second person.",
        "One person offers something and the other reaches out and receives it.",
        "A person hands over a small object and the other person takes it with the {rhand} hand.",
    ]
    contact = (ext_a[:, 0] > 0.999) & (wa > 0.999) & (wb > 0.999) & (take[:, 0] < 1e-3)
    return A, B, texts, {"contact": contact, "mode": mode, "hand_pairs": [(1, side_r)],
                         "rhand": side_r}


def _squat(body: _Body, t, t0, dur, sc: _Scene):
    w = _ramp(t, t0, t0 + dur)
    body.drop += sc.u(0.36, 0.44) * body.s * w
    body.shift[:, 0] -= sc.u(0.1, 0.15) * body.s * w
    body.pitch += sc.u(0.3, 0.5) * w
    body.spine[:, 1] += sc.u(0.1, 0.3) * w
    body.head_pitch -= 0.25 * w
    return w


def _kind_sit_beside(sc: _Scene):
    rng = sc.rng
    side = 1.0 if rng.random() < 0.5 else -1.0
    fa = sc.feet("a", (0.0, 0.0), sc.u(-0.1, 0.1), width=sc.u(1.3, 1.6), splay=sc.u(0.2, 0.35))
    r0, phi = sc.u(1.2, 2.0), side * sc.u(0.6, 2.6)
    yaw_noise, width, splay = sc.u(-0.3, 0.3), sc.u(1.3, 1.6), sc.u(0.2, 0.35)
    t_s = sc.u(0.4, 0.9)
    dur_a = sc.u(1.0, 1.4)
    spot = np.array([sc.u(-0.1, 0.15), side * sc.u(0.6, 0.75) * sc.sm])
    yaw_r = -side * sc.u(0.0, 0.35)
    dur_r = sc.u(1.0, 1.3)
    wait = sc.u(0.15, 0.4)
    for shrink in (1.0, 0.8, 0.65, 0.5, 0.4):   # start closer if the walk would not fit in 8 s
        start = spot + (r0 * shrink) * np.array([math.cos(phi), math.sin(phi)])
        yaw0 = math.atan2(-start[1], -start[0]) + yaw_noise
        fr = sc.feet("r", start, yaw0, width=width, splay=splay)
        t_arrive = fr.walk_to(t_s + 0.3 + sc.delay, spot, yaw_r, sc.gait_r, face="travel")
        t_r = t_arrive + wait
        if t_r + dur_r + 0.5 <= MAX_FRAMES / FPS:
            break
    t_end = min(t_r + dur_r + sc.u(0.6, 1.2), MAX_FRAMES / FPS)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    wa = _squat(A, t, t_s, dur_a, sc)
    wr = _squat(B, t, t_r, dur_r, sc)
    A.solve_torso()
    B.solve_torso()
    for body, w in ((A, wa), (B, wr)):
        f, l = body.chest_frame()
        for k in (0, 1):
            knee = body.joints[:, _LEG[k][1]]
            tgt = (knee + f * (0.14 * body.s) - _UP * (0.06 * body.s)
                   - l * (_SIGN[k] * 0.03 * body.s))
            body.set_arm(k, tgt, w, pole_local=(-0.3, 1.0, -0.3))
    _look_at_each_other(A, B)
    A.look_w = 0.3 + 0.7 * _ramp(t, t_s + 0.3 + sc.delay, t_s + sc.delay + 0.8)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person squats down and the other comes over and sits down beside them.",
        "A person crouches low, and the other person walks over and crouches next to them.",
        "Someone sits down low on the floor and the other person joins them.",
        "The first person squats down; the second person comes and squats down beside the first.",
        "Two people end up crouching side by side.",
        "One person gets down into a squat and the other walks up and squats next to them.",
    ]
    contact = wr > 0.999
    if not contact.any():
        contact = wr > 0.5
    return A, B, texts, {"contact": contact, "mode": "side_by_side", "hand_pairs": []}


def _kind_follow(sc: _Scene):
    rng = sc.rng
    D = sc.u(1.2, 1.8)
    fa, fr, t0, mode = _face_prelude(sc, D, max_time=0.8)
    tb = t0 + sc.u(0.1, 0.3)
    nb, fb = sc.u(1.0, 2.0), sc.u(1.6, 2.2)
    t_beck = tb + 0.4 + nb / fb
    turn = rng.choice([-1.0, 1.0]) * sc.u(1.6, np.pi)
    L = sc.u(1.5, 2.4)
    end_a = L * np.array([math.cos(turn), math.sin(turn)])
    t_walk = t_beck - sc.u(0.0, 0.3)
    t_turned = fa.walk_to(t_walk, (0.0, 0.0), turn, sc.gait_a)     # turn round first
    ta = fa.walk_to(t_turned + sc.gait_a.ds, end_a, turn, sc.gait_a, face="travel")
    # The reactor follows after the delay and stops behind the actor.
    gap = sc.u(0.9, 1.3)
    start_r = np.array([D, 0.0])
    to_end = end_a - start_r
    end_r = end_a - _unit(to_end) * gap
    yaw_r = math.atan2(to_end[1], to_end[0])
    gr = sc.gait_r
    gr.swing, gr.ds = sc.gait_a.swing, sc.gait_a.ds
    gr.step_len = min(gr.step_len, sc.gait_a.step_len * 1.05)
    tr = fr.walk_to(t_turned + sc.u(0.1, 0.3) + sc.delay, end_r, yaw_r, gr, face="travel")
    t_end = max(ta, tr) + sc.u(0.6, 1.0)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    sh = A.shoulder(1)
    base = A.local_point(sh, np.array([0.3, 0.08, -0.12]) * A.s)
    f, l = A.chest_frame()
    osc = 0.08 * A.s * np.sin(2 * np.pi * fb * (t - tb - 0.4)) * \
        _window(t, tb + 0.3, tb + 0.5, t_beck - 0.2, t_beck)
    target = base - f * osc[:, None] + _UP * (0.5 * osc[:, None])
    A.set_arm(1, target, _window(t, tb, tb + 0.4, t_beck, t_beck + 0.5),
              pole_local=(-0.3, 0.6, -1.0))
    _look_at_each_other(A, B)
    ahead = A.joints[:, _NECK] + A.fwd * 2.0
    g = _ramp(t, t_walk, t_walk + 0.6)[:, None] * sc.u(0.6, 1.0)
    A.look_target = A.look_target * (1 - g) + ahead * g
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person waves the other over and walks away, and the other follows.",
        "A person beckons with the {hand} hand, then turns and walks off; "
        "the other person follows.",
        "Someone signals the other to come along and leads the way.",
        "The first person gestures to follow and walks away, and the second person "
        "walks after them.",
        "One person calls the other with a hand gesture and the other person follows behind.",
        "A person turns and leaves after beckoning, and the other person goes after them.",
    ]
    contact = _window(t, t_walk + sc.delay + 0.3, t_walk + sc.delay + 0.5, tr - 0.3, tr) > 0.5
    if not contact.any():
        contact = t > t_walk
    return A, B, texts, {"contact": contact, "mode": mode, "hand_pairs": []}


def _kind_back_away(sc: _Scene):
    rng = sc.rng
    D0 = sc.u(1.1, 1.5)
    fa, fr, t0, mode = _face_prelude(sc, D0, max_time=1.0)
    t1 = t0 + sc.u(0.1, 0.4)
    dist = sc.u(0.9, 1.6)
    ga = _sample_gait(rng, sc.sa)
    ga.step_len = sc.u(0.3, 0.42) * sc.sa
    ga.swing, ga.ds = sc.u(0.42, 0.5), sc.u(0.12, 0.2)
    drift = sc.u(-0.25, 0.25) * dist
    ta = fa.walk_to(t1, (dist, drift), 0.0, ga)
    gr = _sample_gait(rng, sc.sr)
    gr.step_len = sc.u(0.28, 0.38) * sc.sr
    shrink = sc.u(0.1, 0.35)
    tr0 = t1 + sc.delay
    tr = fr.walk_to(tr0, (D0 + dist - shrink, drift), np.pi + sc.u(-0.2, 0.2), gr)
    t_end = max(ta, tr) + sc.u(0.8, 1.4)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    A.spine[:, 1] += sc.u(0.05, 0.12) * _window(t, t1, t1 + 0.5, ta, ta + 0.6)
    B.spine[:, 1] -= sc.u(0.05, 0.15) * _window(t, tr0, tr0 + 0.4, tr, tr + 0.8)
    A.solve_torso()
    B.solve_torso()
    wa = _window(t, t1, t1 + 0.5, ta, ta + 0.7)
    wb = _window(t, tr0, tr0 + 0.35, tr + 0.2, tr + 0.9)
    fists = rng.random() < 0.5
    for k in (0, 1):
        if fists:
            loc_a = np.array([0.22, -0.1, -0.12])
        else:
            loc_a = np.array([0.1, 0.28, -0.38])   # arms held out from the sides
        A.set_arm(k, A.local_point(A.shoulder(k), loc_a * A.s * np.array([1, _SIGN[k], 1])), wa,
                  pole_local=(-0.4, 0.8, -0.8))
        loc_b = (np.array([sc.u(0.25, 0.35), 0.1, sc.u(-0.1, 0.05)]) * B.s
                 * np.array([1, _SIGN[k], 1]))
        B.set_arm(k, B.local_point(B.shoulder(k), loc_b), wb, pole_local=(-0.3, 0.6, -1.0))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person walks towards the other, who backs away.",
        "A person advances threateningly and the other person retreats step by step.",
        "Someone moves aggressively towards the other, who raises both hands and steps back.",
        "The first person approaches and the second person walks backwards to keep away.",
        "One person closes in on the other; the other holds up the hands and backs off.",
        "As one person comes closer, the other person steps backwards defensively.",
    ]
    return A, B, texts, {"contact": wb > 0.999, "mode": mode, "hand_pairs": []}


def _kind_point_and_look(sc: _Scene):
    rng = sc.rng
    D = sc.u(1.0, 2.0)
    fa, fr, t0, mode = _face_prelude(sc, D, max_time=1.5)
    tp = t0 + sc.u(0.2, 0.5)
    dp = sc.u(0.4, 0.6)
    hold = sc.u(1.2, 2.0)
    # A point in the distance on the actor's right (the pointing hand's side), beside or
    # behind the reactor.
    phi = -sc.u(0.6, 2.2)
    far = sc.u(3.0, 5.0) * np.array([math.cos(phi), math.sin(phi), 0.0])
    far[2] = sc.u(0.3, 1.8)
    tr = tp + sc.delay + sc.u(0.1, 0.3)
    # The reactor turns its body part of the way when the point is well behind it.
    to_far = far[:2] - np.array([D, 0.0])
    ang = _wrap(math.atan2(to_far[1], to_far[0]) - np.pi)
    body_turn = 0.6 * ang if abs(ang) > 1.0 else 0.0
    t_back = tp + dp + hold
    if body_turn:
        fr.walk_to(tr + 0.2, (D, 0.0), np.pi + body_turn, sc.gait_r)
        fr.walk_to(t_back + sc.delay + 0.3, (D, 0.0), np.pi, sc.gait_r)
    t_end = t_back + sc.delay + sc.u(1.3, 2.0)
    A, B = sc.bodies(fa, fr, t_end)
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    sh = A.shoulder(1)
    aim = sh + _unit(far[None] - sh) * (0.97 * A.arm_length(1))
    wa = _window(t, tp, tp + dp, t_back, t_back + 0.6)
    A.set_arm(1, aim, wa, pole_local=(-0.2, 0.5, -1.0))
    _look_at_each_other(A, B)
    ga = _window(t, tp - 0.1, tp + dp * 0.8, t_back - 0.6, t_back)[:, None]
    gb = _window(t, tr, tr + 0.5, t_back + sc.delay, t_back + sc.delay + 0.5)[:, None]
    farT = np.broadcast_to(far, (A.T, 3))
    A.look_target = A.look_target * (1 - ga) + farT * ga
    B.look_target = B.look_target * (1 - gb) + farT * gb
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person points somewhere and the other turns to look.",
        "A person points with the {hand} hand and the other person looks in that direction.",
        "Someone points at something in the distance and the other person turns round to see it.",
        "The first person points to the side; the second person follows the gesture "
        "with their eyes.",
        "One person shows the other something by pointing, and the other looks over there.",
        "A person raises an arm to point, and the other person turns the head to look.",
    ]
    return A, B, texts, {"contact": gb[:, 0] > 0.999, "mode": mode, "hand_pairs": []}


_KIND_FN = {
    "handshake": _kind_handshake, "high_five": _kind_high_five, "wave_back": _kind_wave_back,
    "hug": _kind_hug, "push": _kind_push, "pull_by_hand": _kind_pull_by_hand, "bow": _kind_bow,
    "walk_together": _kind_walk_together, "dance_mirror": _kind_dance_mirror,
    "dodge_punch": _kind_dodge_punch, "pass_object": _kind_pass_object,
    "sit_beside": _kind_sit_beside, "follow": _kind_follow, "back_away": _kind_back_away,
    "point_and_look": _kind_point_and_look,
}
assert set(_KIND_FN) == set(KINDS)


# ------------------------------------------------------------------------------------------
# Assembly: mirror, world transform, rotations, checks
# ------------------------------------------------------------------------------------------

_M = np.diag([1.0, -1.0, 1.0])


def _mirror(joints, rot):
    """Reflect y -> -y and swap left/right joints. joints (T,22,3), rot (T,22,3,3)."""
    j = joints.copy()
    j[..., 1] *= -1.0
    r = _M @ rot @ _M
    return j[:, list(MIRROR)], r[:, list(MIRROR)]


def _local_quats(rot):
    """Global rotations (T,22,3,3) -> local (w,x,y,z) quaternions (T,22,4)."""
    loc = np.empty_like(rot)
    loc[:, 0] = rot[:, 0]
    for j in range(1, NUM_JOINTS):
        loc[:, j] = np.swapaxes(rot[:, PARENTS[j]], -1, -2) @ rot[:, j]
    T = rot.shape[0]
    q = _bucketed(_matrix_to_quat_jit, loc.reshape(T * NUM_JOINTS, 3, 3)).reshape(T, NUM_JOINTS, 4)
    # Sign-continuous over time (q and -q are the same rotation; no flips between frames).
    flips = np.where(np.sum(q[1:] * q[:-1], axis=-1) < 0.0, -1.0, 1.0)
    q[1:] *= np.cumprod(flips, axis=0)[..., None]
    return q


def _check(kind, ja, jb, info) -> str | None:
    """Physical checks on a finished clip (world joints (T,22,3) each). None when it passes,
    else the reason."""
    foot = [7, 8, 10, 11]
    for name, j in (("actor", ja), ("reactor", jb)):
        low = j[:, foot, 2].min(axis=1)
        if low.min() < -0.005:
            return f"{name} foot below floor ({low.min():.4f})"
        if low.min() > 0.01:
            return f"{name} never touches the floor ({low.min():.4f})"
    d = np.linalg.norm(ja[:, 0, :2] - jb[:, 0, :2], axis=-1)
    lim = MIN_PELVIS_DISTANCE_HUG if kind == "hug" else MIN_PELVIS_DISTANCE
    if d.min() <= lim:
        return f"pelvises {d.min():.3f} m apart"
    contact = info["contact"]
    if not contact.any():
        return "no contact frames"
    for ka, kb in info["hand_pairs"]:
        g = np.linalg.norm(ja[:, 20 + ka] - jb[:, 20 + kb], axis=-1)
        if g[contact].min() >= WRIST_CONTACT:
            return f"wrists never meet ({g[contact].min():.3f})"
    if kind == "hug":
        for who, partner in ((ja, jb), (jb, ja)):
            fwd = _unit(_horizontal(np.cross(partner[:, 1] - partner[:, 2] + partner[:, 16]
                                             - partner[:, 17], _UP)))
            for w in (20, 21):
                depth = np.sum((who[:, w] - partner[:, _SPINE3]) * fwd, -1)
                if depth[contact].max() >= 0.0:
                    return f"hug wrist not behind the back ({depth[contact].max():.3f})"
    if kind == "push":
        g = np.minimum(np.linalg.norm(ja[:, 20] - jb[:, _SPINE3], axis=-1),
                       np.linalg.norm(ja[:, 21] - jb[:, _SPINE3], axis=-1))
        if g.min() > 0.18:
            return f"push does not reach the chest ({g.min():.3f})"
    if kind == "dodge_punch":
        g = np.linalg.norm(ja[:, 20:22] - jb[:, None, _HEAD], axis=-1).min()
        if g <= PUNCH_CLEARANCE:
            return f"punch hits the head ({g:.3f})"
    if kind in FACE_TO_FACE:
        for who, partner in ((ja, jb), (jb, ja)):
            fwd = _unit(_horizontal(np.cross(who[:, 1] - who[:, 2] + who[:, 16] - who[:, 17], _UP)))
            to = _unit(_horizontal(partner[:, 0] - who[:, 0]))
            cosang = np.sum(fwd * to, -1)
            if np.median(cosang[contact]) < math.cos(math.radians(35)):
                return "not facing each other"
    return None


def clip_seed(seed: int, index: int) -> int:
    """Seed of clip ``index`` of a dataset made with ``seed`` (a 31-bit int)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


def _kind_rng(kind: str, seed: int, attempt: int):
    return np.random.default_rng(np.random.SeedSequence(
        [int(seed) & 0xFFFFFFFF, zlib.crc32(kind.encode()), attempt]))


def _build(kind: str, seed: int, attempt: int, version: int = 1):
    """One generation try: (scene, hand, [(joints, global rots, scale)] x2, texts, info, rng)."""
    rng = _kind_rng(kind, seed, attempt)
    sc = _Scene(rng, kind) if version == 1 else _locomotion().LivelyScene(rng, kind)
    hand = "left" if rng.random() < 0.3 else "right"
    world_yaw = rng.uniform(-np.pi, np.pi)
    world_off = rng.uniform(-2.0, 2.0, size=2)
    A, B, texts, info = _KIND_FN[kind](sc)
    if hand == "left":   # mirrored below: the hands swap sides
        info["hand_pairs"] = [(1 - a, 1 - b) for a, b in info["hand_pairs"]]
        if "rhand" in info:
            info["rhand"] = 1 - info["rhand"]
    people = []
    for body in (A, B):
        rot = body.rot
        joints = _fk(rot, body.joints[:, 0], body.off)
        if hand == "left":
            joints, rot = _mirror(joints, rot)
        rz = _yaw_matrix(np.full(body.T, world_yaw))
        rot = rz[:, None] @ rot
        joints = _apply(rz[:, None], joints)
        joints[..., :2] += world_off
        people.append((joints, rot, body.s))
    return sc, hand, people, texts, info, rng


def generate_clip_info(kind: str, seed: int, version: int = 1) -> tuple[Interaction, dict]:
    """One clip of ``kind`` from ``seed`` plus generation details.

    Returns (Interaction, info) with info keys: kind, seed, hand ("right"/"left"), heights
    (actor, reactor) in m, delay (s), mode (how they came together), contact ((T,) bool: the
    interaction frames, e.g. hands clasped), attempts (generation tries that passed the physical
    checks at the last one), key_frame (int, the middle contact frame). version: 1 (the first
    set) or 2 (lively people and the locomotion kinds of :mod:`synth_locomotion`, which are
    made in version 2's style whatever ``version`` says).
    """
    if kind not in _KIND_FN or version != 1:
        version = 2 if kind in _locomotion().KIND_FN else _version(version)
    if kind not in _KIND_FN:
        raise ValueError(f"unknown synthetic kind {kind!r}; expected one of {', '.join(KINDS)}")
    reason = None
    for attempt in range(_MAX_ATTEMPTS):
        sc, hand, people, texts, info, rng = _build(kind, seed, attempt, version)
        reason = _check(kind, people[0][0], people[1][0], info)
        if reason is None and version != 1:
            reason = _locomotion().check(kind, people, info)
        if reason is None:
            break
    else:
        raise RuntimeError(f"synth: {kind} seed {seed}: no valid clip in {_MAX_ATTEMPTS} tries "
                           f"(last failure: {reason})")
    other = "right" if hand == "left" else "left"
    rhand = info.get("rhand", 1)
    rhand_word = ("left", "right")[rhand]
    fill = {"hand": hand, "other": other, "dodge": info.get("dodge", "dodges"),
            "rhand": rhand_word}
    chosen = [s.format(**fill) for s in _pick(rng, texts, 3)]
    name = f"{kind}-{int(seed)}"
    motions = [Motion(j.astype(np.float32), fps=FPS, rotations=_local_quats(r).astype(np.float32),
                      scale=s, text=tuple(chosen), name=name) for j, r, s in people]
    inter = Interaction(motions[0], motions[1], text=tuple(chosen), name=name)
    contact = info["contact"]
    idx = np.flatnonzero(contact)
    out = {"kind": kind, "seed": int(seed), "hand": hand,
           "heights": (float(sc.heights[0]), float(sc.heights[1])), "delay": sc.delay,
           "mode": str(info.get("mode", "")), "contact": contact, "attempts": attempt + 1,
           "key_frame": int(idx[len(idx) // 2]) if len(idx) else inter.num_frames // 2}
    return inter, out


def generate_clip(kind: str, seed: int, version: int = 1) -> Interaction:
    """One synthetic two-person clip of ``kind`` (one of :data:`KINDS`), deterministic in
    ``seed``. Actor and reactor joints (T, 22, 3) float32, local rotations (T, 22, 4), 30 fps,
    4-8 s, three text descriptions; named ``"<kind>-<seed>"``."""
    return generate_clip_info(kind, seed, version)[0]


def generate_dataset(n: int, seed: int = 0, version: int = 1) -> list[Interaction]:
    """``n`` clips; clip i has kind ``KINDS[i % len(KINDS)]`` and seed ``clip_seed(seed, i)``,
    and is named ``"<i:05d>-<kind>-<clip seed>"`` (see :func:`kind_of`, :func:`split_of`).
    version 2 (config ``data.synthetic_version``): kinds from ``synth_locomotion.kind_cycle()``
    made in its lively style; version 1 (the default) is the first set, unchanged."""
    out = []
    kinds = dataset_kinds(version)
    for i in range(int(n)):
        kind = kinds[i % len(kinds)]
        cs = clip_seed(seed, i)
        clip = generate_clip(kind, cs, version)
        clip.name = f"{i:05d}-{kind}-{cs}"
        clip.actor.name = clip.reactor.name = clip.name
        out.append(clip)
    return out


def _seed_from(item) -> int:
    if isinstance(item, Interaction):
        item = item.name
    if isinstance(item, str):
        tail = item.rsplit("-", 1)[-1]
        if not tail.isdigit():
            raise ValueError(f"split_of: cannot read a clip seed from the name {item!r}")
        return int(tail)
    return int(item)


def split_of(clip) -> str:
    """"train" | "val" | "test" for a clip seed (int), a clip name or a synthetic Interaction:
    a hash of the seed, about 80/10/10."""
    h = hashlib.blake2b(str(_seed_from(clip)).encode(), digest_size=8).digest()
    r = int.from_bytes(h, "little") % 100
    return "train" if r < 80 else "val" if r < 90 else "test"


def kind_of(clip) -> str:
    """The kind of a synthetic clip (Interaction or name)."""
    name = clip.name if isinstance(clip, Interaction) else str(clip)
    for part in name.split("-"):
        if part in _KIND_FN or part in _locomotion().KIND_FN:
            return part
    raise ValueError(f"kind_of: {name!r} is not a synthetic clip name")


def write_dataset(out_dir, n: int, seed: int = 0, progress: bool = True,
                  version: int = 1) -> Path:
    """Write ``n`` clips to ``out_dir/clips/<name>.npz`` and ``out_dir/index.json``.

    index.json: ``{"generator": ..., "seed", "n", "fps", "clips": [{"name", "kind", "split",
    "frames", "texts", "seed"}, ...]}``. Every file is written atomically. Returns the index path.
    """
    out = Path(out_dir)
    (out / "clips").mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=int(n), desc="synth", unit="clip")
    items = []
    kinds = dataset_kinds(version)
    for i in range(int(n)):
        kind = kinds[i % len(kinds)]
        cs = clip_seed(seed, i)
        clip = generate_clip(kind, cs, version)
        clip.name = f"{i:05d}-{kind}-{cs}"
        clip.actor.name = clip.reactor.name = clip.name
        save_npz(out / "clips" / f"{clip.name}.npz", clip)
        items.append({"name": clip.name, "kind": kind, "split": split_of(cs),
                      "frames": clip.num_frames, "texts": list(clip.text), "seed": cs})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    index = {"generator": "humanx_jax.data.synth", "seed": int(seed), "n": int(n), "fps": FPS,
             "kinds": list(kinds), "clips": items}
    if version != 1:
        index["version"] = int(version)
    text = json.dumps(index, indent=1)

    def _write(tmp):
        Path(tmp).write_text(text)

    return atomic_write(out / "index.json", _write)


def foot_skating_np(joints, fps: float = FPS, height=(0.12, 0.06), speed: float = 0.5) -> float:
    """NumPy twin of :func:`humanx_jax.data.ops.foot_skating` for host-side reports (the jnp
    version recompiles for every new clip length when called eagerly). Same definition: mean xy
    slide (m) per (frame, foot joint) in contact, contact = below ``height`` (ankle, foot) and
    slower than ``speed`` (backward difference; frame 0 uses the forward one).
    joints: (T, 22, 3) -> float (metres)."""
    j = np.asarray(joints, np.float32)[:, [7, 10, 8, 11]]
    vel = np.diff(j, axis=0) * fps
    vel = np.concatenate([vel[:1], vel], axis=0)
    thr = np.array([height[0], height[1], height[0], height[1]], np.float32)
    contact = (j[..., 2] < thr) & (np.linalg.norm(vel, axis=-1) < speed)
    slide = np.linalg.norm(j[1:, :, :2] - j[:-1, :, :2], axis=-1)
    c = contact[1:]
    return float(np.sum(slide * c) / max(float(c.sum()), 1.0))


def dataset_report(clips) -> dict:
    """Per-kind summary of synthetic clips (for ``humanx data check``).

    clips: Interactions (names as made by this module). Returns {kind: {"count", "mean_frames",
    "skating_mm" (mean foot slide per contact frame, both people, as ops.foot_skating),
    "lowest_foot_mm" (lowest foot joint over the clips), "min_partner_distance_m" (closest
    horizontal pelvis distance)}} plus "all" over every clip.
    """
    rows: dict[str, list] = {}
    for c in clips:
        k = kind_of(c)
        ja, jb = c.actor.joints, c.reactor.joints
        sk = 0.5 * (foot_skating_np(ja, c.fps) + foot_skating_np(jb, c.fps)) * 1000.0
        low = float(min(ja[:, [7, 8, 10, 11], 2].min(), jb[:, [7, 8, 10, 11], 2].min())) * 1000.0
        dist = float(np.linalg.norm(ja[:, 0, :2] - jb[:, 0, :2], axis=-1).min())
        for key in (k, "all"):
            rows.setdefault(key, []).append((c.num_frames, sk, low, dist))
    out = {}
    for key in [k for k in _KIND_FN if k in rows] + ["all"]:
        r = rows[key]
        a = np.array(r, np.float64)
        out[key] = {"count": len(r), "mean_frames": float(a[:, 0].mean()),
                    "skating_mm": float(a[:, 1].mean()), "lowest_foot_mm": float(a[:, 2].min()),
                    "min_partner_distance_m": float(a[:, 3].min())}
    return out


# ------------------------------------------------------------------------------------------
# Version 2: lively people and locomotion-rich kinds (issue 25), in synth_locomotion.py. It
# builds on this module, so it is imported (and its kinds registered) on first use.
# ------------------------------------------------------------------------------------------

VERSIONS = (1, 2)
_LOCO = None


def _locomotion():
    global _LOCO, FACE_TO_FACE
    if _LOCO is None:
        from humanx_jax.data import synth_locomotion as loco

        _KIND_FN.update(loco.KIND_FN)
        FACE_TO_FACE = FACE_TO_FACE | loco.FACE_TO_FACE
        _LOCO = loco
    return _LOCO


def _version(version) -> int:
    if int(version) not in VERSIONS:
        raise ValueError(f"synthetic set version {version!r}: expected one of {VERSIONS}")
    return int(version)


def dataset_kinds(version: int = 1) -> tuple[str, ...]:
    """The kinds of a dataset's clips in order (clip i: ``[i % len]``) for a set version."""
    return KINDS if _version(version) == 1 else _locomotion().kind_cycle()

"""People of the built-in synthetic set (:mod:`humanx_jax.data.synth`): the footstep planner
(:class:`_Feet`), the body solver (:class:`_Body`: pelvis from the feet, legs and arms by
two-bone IK, spine, neck and head) and the per-clip scene (:class:`_Scene`) with the helpers
the kinds share (a face-to-face approach, a point both hands reach, looking at each other).
Private to the synth modules; the public API is :mod:`humanx_jax.data.synth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d, uniform_filter1d

from humanx_jax.data.synth_poses import (_ARM, _ARM_REST, _HEAD, _LEG, _LEG_REST, _NECK, _SIGN,
                                         _SPINE1, _SPINE2, _SPINE3, _UP, _apply, _blend_about,
                                         _euler, _horizontal, _limb_rotations, _rot2, _smooth,
                                         _two_bone, _unit, _wrap)
from humanx_jax.skeleton import FPS, NUM_JOINTS, REST_POSITIONS, rest_offsets, standing_height

HEIGHT_RANGE = (1.5, 1.9)          # standing height (sole to crown), metres
REACTION_DELAY = (0.2, 0.6)        # seconds
MIN_FRAMES, MAX_FRAMES = 120, 240  # 4-8 s at 30 fps

_REST_HEIGHT = float(standing_height(REST_POSITIONS[None]))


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


# ------------------------------------------------------------------------------------------
# Scene helpers
# ------------------------------------------------------------------------------------------

class _Scene:
    """Per-clip random state shared by the kind functions: scales, delay, gaits, feet."""

    def __init__(self, rng, kind, far_reactor: bool = False):
        self.rng = rng
        self.kind = kind
        self.far_reactor = far_reactor     # set version 3: _face_prelude's reactor_walks opening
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
    and turns round as the actor comes; in set version 3 (``sc.far_reactor``) also, and most
    often, the actor steps up while the reactor walks over from 0.5-1.5 m farther off.
    Returns (feet_a, feet_r, t_ready, mode)."""
    rng = sc.rng
    if sc.far_reactor:   # set version 3
        mode = rng.choice(["static", "actor_walks", "both_walk", "reactor_turns", "reactor_walks"],
                          p=[0.15, 0.2, 0.15, 0.1, 0.4])
    else:
        mode = rng.choice(["static", "actor_walks", "both_walk", "reactor_turns"],
                          p=[0.3, 0.35, 0.15, 0.2])
    if mode == "reactor_walks":   # the actor steps up; the reactor walks over from farther off
        a = min(sc.u(0.5, 1.5), max_time * sc.gait_r.step_len / (sc.gait_r.swing + sc.gait_r.ds)
                - 0.2)
        fa = sc.feet("a", (-sc.u(0.2, 0.4), sc.u(-0.1, 0.1)), sc.u(-0.08, 0.08))
        fr = sc.feet("r", (D + a, sc.u(-0.3, 0.3)), np.pi + sc.u(-0.2, 0.2))
        t = sc.u(0.1, 0.4)
        ta = fa.walk_to(t, (0.0, 0.0), 0.0, sc.gait_a)
        tr = fr.walk_to(t + sc.delay, (D, 0.0), np.pi, sc.gait_r, face="travel")
        return fa, fr, max(ta, tr, 0.4), mode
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

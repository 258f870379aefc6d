"""Locomotion-rich kinds and the "lively" style of the built-in set (issue 25, part 4).

The first built-in set (:mod:`humanx_jax.data.synth`, ``version=1``) barely moves between its
gestures: people stand still with a few millimetres of postural sway, so its median joint speed
is about 0.02 m/s against 0.37 m/s in the CMU captures. ``version=2`` of the set (``synth.
generate_dataset(n, seed, version=2)``, config ``data.synthetic_version: 2``) adds two things,
both built here on synth's footstep planner and body solver (:mod:`~humanx_jax.data.synth_body`;
so bones stay rigid, planted feet never slide and every clip passes synth's per-kind physical
checks):

* :class:`LivelyScene`, the scene every version-2 clip is made in: weight shifts, spine and
  arm motion while standing, small shuffle steps in long pauses, and (in most kinds) one or
  both people walking off after the interaction. The liveliness draws from its own random
  stream, so the interaction itself is the one version 1 makes from the same seed.
* five locomotion-rich kinds (:data:`KINDS`): ``walk_up_greet`` (the actor walks up from
  3.5-6 m and the two bump fists), ``follow_path`` (the reactor follows the actor along a
  path with turns), ``circle`` (the two side-step round each other face to face),
  ``pass_by`` (they walk past each other; the reactor makes way), ``step_back_fast`` (the actor
  walks up and shoves; the reactor is knocked back 3-5 fast steps).

Every kind returns (actor body, reactor body, texts, info) like synth's kinds; :func:`check`
adds the new kinds' own checks to synth's.
"""

from __future__ import annotations

import math

import numpy as np

from humanx_jax.data import synth_kinds
from humanx_jax.data.synth_body import (MIN_FRAMES, _Body, _Gait, _Scene, _Step, _hand_pair,
                                        _look_at_each_other, _meet_point, _sample_gait)
from humanx_jax.data.synth_poses import (_HEAD, _NECK, _SIGN, _SPINE3, _UP, _horizontal, _ramp,
                                         _rot2, _unit, _window, _wrap)
from humanx_jax.skeleton import FPS, PARENTS

MAX_FRAMES = 360                   # 12 s: version-2 clips may walk on after the interaction
KINDS: tuple[str, ...] = ("walk_up_greet", "follow_path", "circle", "pass_by", "step_back_fast")
FACE_TO_FACE = frozenset({"walk_up_greet", "circle", "step_back_fast"})
# Kinds after which nobody walks off (a squat; a walk that already fills the clip).
_NO_EXIT = frozenset({"sit_beside", "follow_path"})
# Kinds whose people walk on in their heading instead of walking apart.
_SAME_WAY = frozenset({"walk_together", "follow"})
# Kinds in version 2's cycle: the 15 of version 1, then every locomotion kind 6 times, so 2/3
# of the clips are locomotion-rich (see kind_cycle).
LOCOMOTION_REPEAT = 6


def kind_cycle() -> tuple[str, ...]:
    """The kinds of version 2's clips in order: clip i has kind ``kind_cycle()[i % len]``."""
    return tuple(synth_kinds.KINDS) + KINDS * LOCOMOTION_REPEAT


# ------------------------------------------------------------------------------------------
# The lively scene: idle life, shuffles and exit walks
# ------------------------------------------------------------------------------------------

class LivelyScene(_Scene):
    """synth's scene with people who keep moving (see the module docstring). ``life`` is a
    random stream of its own (spawned, so the kind's stream ``rng`` is left as it was)."""

    def __init__(self, rng, kind):
        super().__init__(rng, kind)
        self.life = rng.spawn(1)[0]

    def bodies(self, fa, fr, t_end):
        t_end = _exit_walks(self, fa, fr, t_end)
        T = int(np.clip(round(t_end * FPS), MIN_FRAMES, MAX_FRAMES))
        for feet, gait, t_on in ((fa, self.gait_a, 0.6), (fr, self.gait_r, 1.6)):
            _shuffles(self.life, feet, gait, t_on, T / FPS - 0.6)
        self.T = T
        self.t = np.arange(T) / FPS
        A, B = _Body(self.sa, fa, T, self.rng), _Body(self.sr, fr, T, self.rng)
        # The reactor's idle life starts later than the actor's: the actor still moves first.
        _add_life(A, self.life, 0.0)
        _add_life(B, self.life, 1.0)
        return A, B


def _last_landing(*feet) -> float:
    return max([st.t_land for f in feet for st in f.steps] + [0.0])


def _exit_walks(sc: LivelyScene, fa, fr, t_end: float) -> float:
    """Plan walks off after the interaction (most kinds); returns the new end time (s)."""
    life = sc.life
    if sc.kind in _NO_EXIT or life.random() < 0.05:
        return t_end
    t0 = max(t_end - 0.5, _last_landing(fa, fr) + 0.2)
    ca, ya = fa.center()
    cr, yr = fr.center()
    ends = [t_end]
    if sc.kind in _SAME_WAY:
        d = np.array([math.cos(ya), math.sin(ya)]) * life.uniform(1.5, 3.0)
        ends.append(fa.walk_to(t0, ca + d, ya, sc.gait_a, face="travel"))
        ends.append(fr.walk_to(t0 + sc.delay, cr + d, yr, sc.gait_r, face="travel"))
        return max(ends) + life.uniform(0.3, 0.8)
    away = _unit(cr - ca)
    t_r = t0
    if life.random() < 0.7:   # the actor leaves first, the reactor after its delay
        d = _rot2(life.uniform(-0.9, 0.9), -away) * life.uniform(1.5, 3.0)
        ends.append(fa.walk_to(t0, ca + d, math.atan2(d[1], d[0]), sc.gait_a, face="travel"))
        t_r = t0 + sc.delay
    if life.random() < 0.95:
        d = _rot2(life.uniform(-0.9, 0.9), away) * life.uniform(2.0, 3.5)
        ends.append(fr.walk_to(t_r, cr + d, math.atan2(d[1], d[0]), sc.gait_r, face="travel"))
    return max(ends) + life.uniform(0.3, 0.8)


def _shuffles(life, feet, gait, t_on: float, t_stop: float):
    """Small out-and-back steps of one foot in the pauses (>= 1 s without a step) between
    ``t_on`` and ``t_stop`` s; each pair ends where it began, so later steps are unchanged."""
    busy = sorted((st.t_lift - st.heel - 0.15, st.t_land + 0.15) for st in feet.steps)
    gaps, cur = [], t_on
    for a, b in busy + [(t_stop, t_stop)]:
        if a - cur >= 1.0:
            gaps.append((cur, min(a, t_stop)))
        cur = max(cur, b)
    _, yaw = feet.center()
    for g0, g1 in gaps:
        if g1 - g0 < 1.0 or life.random() < 0.1:
            continue
        side = int(life.integers(0, 2))
        swing = life.uniform(0.3, 0.4)
        t1 = g0 + life.uniform(0.05, max(0.06, g1 - g0 - 1.0))
        t2 = t1 + swing + life.uniform(0.2, 0.3)
        local = np.array([life.uniform(-0.12, 0.03), _SIGN[side] * life.uniform(0.03, 0.1)])
        d = _rot2(yaw, local * feet.s)
        h = life.uniform(0.025, 0.04) * feet.s
        for ta, xy0, xy1 in ((t1, np.zeros(2), d), (t2, d, np.zeros(2))):
            # render() only uses each step's displacement: the pair nets to zero.
            feet.steps.append(_Step(side, ta, ta + swing, 0.08, xy0, xy1, 0.0, 0.0, h, 0.12))


def _add_life(body, life, t_on: float):
    """Weight shifts, breathing-size bobs, spine and arm motion, eased in from ``t_on`` s."""
    t, s = body.t, body.s
    w = _ramp(t, t_on, t_on + 1.0)

    def wave(lo, hi, f_lo=0.2, f_hi=0.55):
        return life.uniform(lo, hi) * np.sin(2 * np.pi * life.uniform(f_lo, f_hi) * t
                                             + life.uniform(0, 2 * np.pi)) * w

    body.shift[:, 0] += (wave(0.01, 0.025) + wave(0.005, 0.012, 0.6, 1.0)) * s
    body.shift[:, 1] += (wave(0.015, 0.035) + wave(0.005, 0.012, 0.6, 1.0)) * s
    body.drop += (0.5 + 0.5 * wave(0.6, 1.0, 0.3, 0.7)) * life.uniform(0.01, 0.03) * s * w
    body.spine[:, 0] += wave(0.08, 0.16, 0.3, 0.7) + wave(0.03, 0.06, 0.6, 1.2)
    body.spine[:, 1] += wave(0.03, 0.08, 0.3, 0.7)
    body.spine[:, 2] += wave(0.03, 0.07, 0.3, 0.7)
    body.arm_hang = body.arm_hang + wave(0.05, 0.1, 0.4, 0.9)
    body.head_pitch += wave(0.05, 0.12, 0.3, 0.8)


# ------------------------------------------------------------------------------------------
# Kinds (scene frame: the actor faces +X near the origin; right-handed version)
# ------------------------------------------------------------------------------------------

def _kind_walk_up_greet(sc: _Scene):
    D = sc.u(0.62, 0.72) * sc.sm
    a, phi = sc.u(3.5, 6.0), sc.u(-0.7, 0.7)
    step_in = sc.u(1.5, 3.0)
    start = -a * np.array([math.cos(phi), math.sin(phi)])
    fa = sc.feet("a", start, phi + sc.u(-0.15, 0.15))
    look = math.atan2(start[1], start[0] - (D + step_in))
    fr = sc.feet("r", (D + step_in, 0.0), look + sc.u(-0.3, 0.3))
    t1 = sc.u(0.1, 0.4)
    ta = fa.walk_to(t1, (0.0, 0.0), 0.0, sc.gait_a, face="travel")
    tr0 = t1 + sc.delay + (ta - t1) * sc.u(0.1, 0.3)   # walks to meet the actor
    tr = fr.walk_to(tr0, (D, 0.0), np.pi, sc.gait_r)
    t_ready = max(ta, tr)
    da, dr = sc.u(0.35, 0.55), sc.u(0.3, 0.5)
    ra = t_ready - sc.u(0.2, 0.5)                        # the fist comes up on the last step
    rb = max(ra + sc.delay, tr - 0.2)
    th = max(ra + da, rb + dr) + sc.u(0.0, 0.15)
    dh, hold = sc.u(0.12, 0.2), sc.u(0.1, 0.25)
    t_rel = th + dh + hold
    A, B = sc.bodies(fa, fr, t_rel + sc.u(1.0, 1.5))
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    sa, sb = A.shoulder(1), B.shoulder(1)
    z = 0.5 * (sa[:, 2] + sb[:, 2]) - sc.u(0.12, 0.22) * sc.sm
    P = _meet_point(sa, sb, A.arm_length(1), B.arm_length(1), z)
    pa, pb = _hand_pair(P, A.joints[:, 0], B.joints[:, 0], 0.05)
    ready_a = A.local_point(sa, np.array([0.2, -0.04, -0.18]) * A.s)
    ready_b = B.local_point(sb, np.array([0.2, -0.04, -0.18]) * B.s)
    hit = _window(t, th, th + dh, t_rel, t_rel + 0.2)[:, None]
    wa = _window(t, ra, ra + da, t_rel + 0.1, t_rel + sc.u(0.5, 0.8))
    wb = _window(t, rb, rb + dr, t_rel + 0.1, t_rel + sc.u(0.5, 0.8))
    A.set_arm(1, ready_a * (1 - hit) + pa * hit, wa, pole_local=(-0.3, 0.8, -0.8))
    B.set_arm(1, ready_b * (1 - hit) + pb * hit, wb, pole_local=(-0.3, 0.8, -0.8))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person walks up to the other and they bump fists.",
        "A person comes over from a few metres away and greets the other with a fist bump.",
        "Someone walks towards the other person and holds out a {hand} fist, which the other "
        "bumps.",
        "The first person approaches, the second person steps forward, and they bump fists.",
        "One person walks up to greet the other, and the two touch fists.",
        "A person strides over and offers a fist bump; the other person bumps it.",
    ]
    return A, B, texts, {"contact": (hit[:, 0] > 0.999) & (wa > 0.999) & (wb > 0.999),
                         "mode": "walk_up", "hand_pairs": [(1, 1)]}


def _kind_follow_path(sc: _Scene):
    rng = sc.rng
    gap = sc.u(1.0, 1.5)
    yaw = sc.u(-0.2, 0.2)
    fa = sc.feet("a", (0.0, 0.0), yaw)
    back = np.array([math.cos(yaw), math.sin(yaw)])
    fr = sc.feet("r", -gap * back + sc.u(-0.15, 0.15) * np.array([-back[1], back[0]]),
                 yaw + sc.u(-0.2, 0.2))
    legs, p, h = [], np.zeros(2), yaw
    for i in range(int(rng.integers(2, 4))):
        if i:
            h += float(rng.choice([-1.0, 1.0])) * sc.u(0.3, 0.8)
        p = p + sc.u(1.8, 2.6) * np.array([math.cos(h), math.sin(h)])
        legs.append((p.copy(), h))
    ga = sc.gait_a
    gr = _Gait(ga.step_len * sc.sr / sc.sa, ga.swing, ga.ds, sc.gait_r.height, sc.gait_r.heel)
    t1 = sc.u(0.2, 0.6)
    ta = t1
    for i, (p, h) in enumerate(legs):
        ta = fa.walk_to(ta, p, h, ga, face="travel", stop=i == len(legs) - 1) + ga.ds
    tr = t1 + sc.delay + sc.u(0.1, 0.4)
    t_r0 = tr
    for i, (p, h) in enumerate(legs):
        last = i == len(legs) - 1
        if last:
            p = p - gap * np.array([math.cos(h), math.sin(h)])
        tr = fr.walk_to(tr, p, h, gr, face="travel", stop=last) + gr.ds
    A, B = sc.bodies(fa, fr, max(ta, tr) + sc.u(0.5, 1.0))
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    dist = np.linalg.norm(A.joints[:, _HEAD] - B.joints[:, _NECK], axis=-1)[:, None]
    ahead = A.joints[:, _NECK] + A.fwd * dist + 0.03 * _UP
    A.look_target = ahead
    B.look_target = A.joints[:, _HEAD].copy()
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person walks along a winding path and the other follows a step behind.",
        "A person sets off walking and turns a couple of times; the other person follows.",
        "Someone leads the way, changing direction, and the other walks after them.",
        "The second person follows the first person around, keeping a little distance.",
        "One person walks and turns; the other person trails behind and turns with them.",
        "A person walks ahead and the other person follows them wherever they go.",
    ]
    contact = (t >= t_r0) & (t <= tr)
    return A, B, texts, {"contact": contact, "mode": "follow", "hand_pairs": []}


def _arc_walk(feet, gait, t, center, radius, a0, angles, delay=0.0):
    """Side-step along a circle round ``center`` (2,) facing it; angles: positions (rad)."""
    for ang in angles:
        p = center + radius * np.array([math.cos(a0 + ang), math.sin(a0 + ang)])
        t = feet.walk_to(t + delay, p, a0 + ang + np.pi, gait) + gait.ds
        delay = 0.0
    return t - gait.ds


def _kind_circle(sc: _Scene):
    rng = sc.rng
    R = sc.u(0.6, 0.95) * sc.sm
    c = np.array([R, 0.0])
    fa = sc.feet("a", (0.0, 0.0), sc.u(-0.08, 0.08))
    fr = sc.feet("r", (2 * R, 0.0), np.pi + sc.u(-0.08, 0.08))
    total = float(rng.choice([-1.0, 1.0])) * sc.u(1.4, 3.0)
    n = max(2, math.ceil(abs(total) / 0.5))
    angles = [total * (i + 1) / n for i in range(n)]
    ga = _sample_gait(rng, sc.sa, fast=True)
    gr = _sample_gait(rng, sc.sr, fast=True)
    ga.step_len = gr.step_len = 0.75 * R * abs(total) / n / 0.7 + 1e-3
    t1 = sc.u(0.3, 0.7)
    ta = _arc_walk(fa, ga, t1, c, R, np.pi, angles)
    tr = _arc_walk(fr, gr, t1, c, R, 0.0, angles, delay=sc.delay)
    A, B = sc.bodies(fa, fr, max(ta, tr) + sc.u(0.6, 1.2))
    t = sc.t
    guard = rng.random() < 0.5
    crouch = [_window(t, t1 + d - 0.3, t1 + d + 0.3, te, te + 0.6)
              for d, te in ((0.0, ta), (sc.delay, tr))]
    for body, w in zip((A, B), crouch):
        body.drop += sc.u(0.02, 0.05) * body.s * w
        body.spine[:, 1] += sc.u(0.05, 0.15) * w
    A.solve_torso()
    B.solve_torso()
    if guard:
        for body, w in zip((A, B), crouch):
            for k in (0, 1):
                loc = np.array([0.24, -_SIGN[k] * 0.1, -0.02]) * body.s
                body.set_arm(k, body.local_point(body.shoulder(k), loc), w,
                             pole_local=(-0.2, 0.6, -1.0))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people circle around each other, facing each other the whole time.",
        "One person side-steps around the other, who circles the same way to keep facing them.",
        "The two move in a circle, keeping their eyes on each other.",
        "A person starts circling and the other person circles too, like two sparring partners.",
        "They step sideways round and round each other, face to face.",
        "One person moves around the other in a circle, and the other turns and steps with them.",
    ]
    contact = (t >= t1 + sc.delay) & (t <= min(ta, tr))
    return A, B, texts, {"contact": contact, "mode": "guard" if guard else "circle",
                         "hand_pairs": []}


def _kind_pass_by(sc: _Scene):
    rng = sc.rng
    side = float(rng.choice([-1.0, 1.0]))
    off = side * sc.u(0.45, 0.7)
    extra = side * sc.u(0.1, 0.3)
    La, Lr = sc.u(3.0, 4.5), sc.u(3.0, 4.5)
    fa = sc.feet("a", (-La, 0.0), sc.u(-0.1, 0.1))
    fr = sc.feet("r", (Lr, off), np.pi + sc.u(-0.1, 0.1))
    t1 = sc.u(0.2, 0.5)
    ta = fa.walk_to(t1, (sc.u(2.0, 3.0), sc.u(-0.1, 0.1)), 0.0, sc.gait_a, face="travel")
    tr0 = t1 + sc.delay
    tr = fr.walk_to(tr0, (sc.u(0.8, 1.2), off + extra), np.pi, sc.gait_r, face="travel",
                    stop=False)
    tr = fr.walk_to(tr + sc.gait_r.ds, (-sc.u(2.0, 3.0), off + extra), np.pi, sc.gait_r,
                    face="travel")
    A, B = sc.bodies(fa, fr, max(ta, tr) + sc.u(0.4, 0.9))
    t = sc.t
    A.solve_torso()
    B.solve_torso()
    _look_at_each_other(A, B)
    d = np.linalg.norm(A.joints[:, 0, :2] - B.joints[:, 0, :2], axis=-1)
    near = (d < 2.0) & (t > tr0)
    nod = rng.random() < 0.5
    if nod and near.any():
        tn = t[near][0]
        B.head_pitch += 0.25 * _window(t, tn, tn + 0.3, tn + 0.5, tn + 0.9)
    for body, partner in ((A, B), (B, A)):
        ahead = body.joints[:, _NECK] + body.fwd * 3.0
        g = near[:, None] * (0.7 if body is B else 0.3)
        body.look_target = ahead * (1 - g) + partner.joints[:, _HEAD] * g
    A.solve_upper()
    B.solve_upper()
    texts = [
        "Two people walk past each other.",
        "One person walks towards the other, who steps a little aside and they pass.",
        "Two people walking in opposite directions pass each other and glance over.",
        "A person comes the other way and the other person makes room as they pass.",
        "The two pass each other on the way, one moving slightly out of the way.",
        "Someone walks by and the other person, coming the other way, passes them"
        + (" with a nod." if nod else "."),
    ]
    if not near.any():
        near = t > tr0
    return A, B, texts, {"contact": near, "mode": "nod" if nod else "pass", "hand_pairs": []}


def _kind_step_back_fast(sc: _Scene):
    rng = sc.rng
    D0 = sc.u(2.5, 4.5)
    Dp = sc.u(0.48, 0.56) * sc.sm
    fa = sc.feet("a", (0.0, 0.0), sc.u(-0.1, 0.1))
    fr = sc.feet("r", (D0, 0.0), np.pi + sc.u(-0.1, 0.1))
    t1 = sc.u(0.2, 0.5)
    ga = _sample_gait(rng, sc.sa)
    ta = fa.walk_to(t1, (D0 - Dp, 0.0), 0.0, ga)
    tc = ta + sc.u(0.03, 0.1)
    follow = sc.u(0.15, 0.25)
    t_react = max(tc + sc.u(0.04, 0.1), t1 + sc.delay)
    n_steps = int(rng.integers(3, 6))
    fast = _sample_gait(rng, sc.sr, fast=True)
    fast.swing, fast.ds = sc.u(0.22, 0.28), sc.u(0.03, 0.05)
    dist = sc.u(0.32, 0.45) * sc.sr * n_steps
    fast.step_len = dist / n_steps + 1e-3
    t_stop = fr.walk_to(t_react, (D0 + dist, sc.u(-0.15, 0.15) * dist),
                        np.pi + sc.u(-0.25, 0.25), fast)
    A, B = sc.bodies(fa, fr, max(t_stop, tc + follow) + sc.u(0.8, 1.4))
    t = sc.t
    jolt = _window(t, tc, tc + 0.12, tc + 0.2, t_stop + 0.4)
    B.spine[:, 1] -= sc.u(0.2, 0.35) * jolt
    B.shift[:, 0] -= sc.u(0.04, 0.07) * B.s * jolt
    lean = _window(t, ta - 0.4, tc, tc + follow, tc + follow + 0.5)
    A.spine[:, 1] += sc.u(0.12, 0.22) * lean
    A.solve_torso()
    B.solve_torso()
    bf, bl = B.chest_frame()
    chest = B.joints[:, _SPINE3] + bf * (0.09 * B.s) - _UP * (0.03 * B.s)
    w_push = _window(t, ta - 0.4, tc, tc + follow, tc + follow + sc.u(0.3, 0.5))
    for k in (0, 1):
        sh = A.shoulder(k)
        lat = np.sign(np.sum((sh - B.joints[:, _SPINE3]) * bl, -1, keepdims=True))
        A.set_arm(k, chest + bl * lat * (0.1 * B.s), w_push, pole_local=(-0.2, 0.8, -1.0))
    flail = _window(t, t_react, t_react + 0.2, t_stop, t_stop + 0.5)
    for k in (0, 1):
        loc = np.array([sc.u(0.05, 0.3), _SIGN[k] * sc.u(0.3, 0.42), sc.u(-0.2, 0.05)]) * B.s
        B.set_arm(k, B.local_point(B.shoulder(k), loc), flail * sc.u(0.7, 1.0),
                  pole_local=(-0.5, 0.5, -0.5))
    _look_at_each_other(A, B)
    A.solve_upper()
    B.solve_upper()
    texts = [
        "One person walks up and shoves the other, who is knocked back several quick steps.",
        "A person strides over and pushes the other hard; the other stumbles backwards fast.",
        "Someone comes up and pushes the other person, who staggers back a few metres.",
        "The first person shoves the second person in the chest, and the second person "
        "reels back quickly.",
        "One person approaches and pushes the other away hard; the other steps back fast to "
        "keep their balance.",
        "A person is pushed by the other and hurries backwards several steps.",
    ]
    return A, B, texts, {"contact": w_push > 0.999, "mode": f"{n_steps}_steps",
                         "hand_pairs": [], "t_react": t_react}


KIND_FN = {"walk_up_greet": _kind_walk_up_greet, "follow_path": _kind_follow_path,
           "circle": _kind_circle, "pass_by": _kind_pass_by,
           "step_back_fast": _kind_step_back_fast}
assert set(KIND_FN) == set(KINDS)


_STIFF = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 15]   # legs, spine, neck, head


def _onset(j: np.ndarray) -> int:
    moved = np.linalg.norm(j - j[:1], axis=-1).max(axis=1) > 0.06
    return int(np.argmax(moved)) if moved.any() else len(j)


def _max_turn_deg(rot: np.ndarray) -> np.ndarray:
    """Largest frame-to-frame turn (degrees) of each joint's local rotation.
    rot: (T, 22, 3, 3) global rotations -> (22,)."""
    loc = rot.copy()
    loc[:, 1:] = np.swapaxes(rot[:, list(PARENTS[1:])], -1, -2) @ rot[:, 1:]
    tr = np.einsum("tjab,tjab->tj", loc[1:], loc[:-1])
    return np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))).max(axis=0)


def check(kind: str, people, info: dict) -> str | None:
    """Version 2's checks, after synth's: the actor moves first, joint rotations stay smooth
    (< 60 degrees a frame, < 25 for legs, spine and head), plus each new kind's own.
    people: [(joints (T, 22, 3), global rotations (T, 22, 3, 3), scale)] for actor, reactor.
    None when the clip passes, else the reason."""
    ja, jb = people[0][0], people[1][0]
    if _onset(ja) >= _onset(jb):
        return "the reactor moves first"
    for _, rot, _ in people:
        turn = _max_turn_deg(rot)
        if turn.max() >= 60.0 or turn[_STIFF].max() >= 25.0:
            return f"joint {int(turn.argmax())} turns {turn.max():.0f} degrees in a frame"
    if kind not in KIND_FN:
        return None
    if kind == "walk_up_greet":
        walked = np.linalg.norm(ja[-1, 0, :2] - ja[0, 0, :2])
        if walked < 1.8:
            return f"the actor walks only {walked:.2f} m"
    if kind == "step_back_fast":
        g = np.minimum(np.linalg.norm(ja[:, 20] - jb[:, _SPINE3], axis=-1),
                       np.linalg.norm(ja[:, 21] - jb[:, _SPINE3], axis=-1))
        if g.min() > 0.18:
            return f"push does not reach the chest ({g.min():.3f})"
        v = np.linalg.norm(np.diff(jb[:, 0, :2], axis=0), axis=-1).max() * FPS
        if v < 1.0:
            return f"reactor steps back at only {v:.2f} m/s"
    if kind == "follow_path":
        c = info["contact"]
        fwd = _unit(_horizontal(np.cross(ja[:, 1] - ja[:, 2], _UP)))
        ahead = np.sum((ja[:, 0] - jb[:, 0]) * fwd, -1)
        if np.median(ahead[c]) <= 0.3:
            return "the reactor is not behind the actor"
    if kind == "circle":
        axis = ja[:, 0, :2] - jb[:, 0, :2]
        turn = abs(_wrap(math.atan2(axis[-1, 1], axis[-1, 0])
                         - math.atan2(axis[0, 1], axis[0, 0])))
        if turn < 0.9:
            return f"the pair turns only {math.degrees(turn):.0f} degrees"
    return None

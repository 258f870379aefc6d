"""The kinds of the built-in synthetic set (:mod:`humanx_jax.data.synth`) in which the two
people do not touch: wave_back, bow, walk_together, dance_mirror, dodge_punch (the punch
misses the head by more than :data:`PUNCH_CLEARANCE`), sit_beside, follow, back_away,
point_and_look. The touching kinds are in :mod:`~humanx_jax.data.synth_kinds_touch`;
:mod:`~humanx_jax.data.synth_kinds` lists them all.
"""

from __future__ import annotations

import math

import numpy as np

from humanx_jax.data.synth_body import (MAX_FRAMES, _Body, _Gait, _Scene, _face_prelude,
                                        _look_at_each_other, _sample_gait)
from humanx_jax.data.synth_poses import (_HEAD, _LEG, _NECK, _SIGN, _UP, _keys, _keys_about,
                                         _ramp, _unit, _window, _wrap)
from humanx_jax.skeleton import FPS

PUNCH_CLEARANCE = 0.10             # m, wrist to head in dodge_punch


# ------------------------------------------------------------------------------------------
# Kinds (scene frame: the actor faces +X from near the origin; right-handed version)
# Each returns (A, B, texts, info); info["contact"] is a (T,) bool of interaction frames.
# ------------------------------------------------------------------------------------------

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


KIND_FN = {
    "wave_back": _kind_wave_back, "bow": _kind_bow, "walk_together": _kind_walk_together,
    "dance_mirror": _kind_dance_mirror, "dodge_punch": _kind_dodge_punch,
    "sit_beside": _kind_sit_beside, "follow": _kind_follow, "back_away": _kind_back_away,
    "point_and_look": _kind_point_and_look,
}

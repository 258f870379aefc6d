"""The kinds of the built-in synthetic set (:mod:`humanx_jax.data.synth`) in which the two
people touch: hands meet (handshake, high_five, pull_by_hand, pass_object), arms go round the
partner's back (hug) or hands land on the chest (push). The others are in
:mod:`~humanx_jax.data.synth_kinds_apart`; :mod:`~humanx_jax.data.synth_kinds` lists them all.
"""

from __future__ import annotations

import math

import numpy as np

from humanx_jax.data.synth_body import (_Scene, _face_prelude, _hand_pair, _look_at_each_other,
                                        _meet_point, _sample_gait)
from humanx_jax.data.synth_poses import _HEAD, _SIGN, _SPINE2, _SPINE3, _UP, _ramp, _window
from humanx_jax.skeleton import FPS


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


KIND_FN = {
    "handshake": _kind_handshake, "high_five": _kind_high_five, "hug": _kind_hug,
    "push": _kind_push, "pull_by_hand": _kind_pull_by_hand, "pass_object": _kind_pass_object,
}

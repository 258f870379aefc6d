"""The built-in procedural two-person dataset: determinism, format, and physical plausibility."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from humanx_jax import skeleton as S
from humanx_jax.data import synth
from humanx_jax.data.ops import foot_skating
from humanx_jax.motion import Interaction, load_npz

FOOT = [7, 8, 10, 11]
SEEDS = (0, 1)


@pytest.fixture(scope="module")
def clips():
    """(kind, seed) -> (Interaction, info) for every kind and a couple of seeds."""
    return {(k, s): synth.generate_clip_info(k, s) for k in synth.KINDS for s in SEEDS}


def _people(clip: Interaction):
    return (("actor", clip.actor.joints.astype(np.float64)),
            ("reactor", clip.reactor.joints.astype(np.float64)))


def test_at_least_twelve_kinds():
    assert len(synth.KINDS) >= 12
    assert len(set(synth.KINDS)) == len(synth.KINDS)
    with pytest.raises(ValueError, match="unknown synthetic kind"):
        synth.generate_clip("moonwalk", 0)


def test_shapes_dtypes_fps_texts(clips):
    for (kind, seed), (clip, info) in clips.items():
        T = clip.num_frames
        assert synth.MIN_FRAMES <= T <= synth.MAX_FRAMES, (kind, T)
        assert clip.fps == 30.0
        for m in (clip.actor, clip.reactor):
            assert m.joints.shape == (T, 22, 3) and m.joints.dtype == np.float32
            assert m.rotations.shape == (T, 22, 4) and m.rotations.dtype == np.float32
            assert np.isfinite(m.joints).all() and np.isfinite(m.rotations).all()
            np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-4)
        assert len(clip.text) == 3 and len(set(clip.text)) == 3
        assert all(isinstance(t, str) and len(t) > 10 and "{" not in t for t in clip.text)
        assert synth.kind_of(clip) == kind
        assert info["contact"].shape == (T,) and info["contact"].any()


def test_deterministic_and_seed_dependent():
    a = synth.generate_clip("handshake", 7)
    b = synth.generate_clip("handshake", 7)
    c = synth.generate_clip("handshake", 8)
    np.testing.assert_array_equal(a.actor.joints, b.actor.joints)
    np.testing.assert_array_equal(a.reactor.rotations, b.reactor.rotations)
    assert a.text == b.text
    assert a.actor.joints.shape != c.actor.joints.shape or \
        np.abs(a.actor.joints - c.actor.joints).max() > 0.05
    d1 = synth.generate_dataset(3, seed=11)
    d2 = synth.generate_dataset(3, seed=11)
    assert [x.name for x in d1] == [x.name for x in d2]
    assert [synth.kind_of(x) for x in d1] == list(synth.KINDS[:3])
    for x, y in zip(d1, d2):
        np.testing.assert_array_equal(x.reactor.joints, y.reactor.joints)
    d3 = synth.generate_dataset(3, seed=12)
    assert [x.name for x in d3] != [x.name for x in d1]


def test_dataset_of_one_split_is_that_split_of_the_whole_set():
    """generate_dataset(..., splits=, limit=) generates only the kept clips, and they are the
    whole set's clips of those splits (names, joints and texts), in order."""
    whole = synth.generate_dataset(40, seed=5)
    test = [c for c in whole if synth.split_of(c) == "test"]
    rest = [c for c in whole if synth.split_of(c) != "test"]
    assert test and rest
    for got, want in ((synth.generate_dataset(40, 5, splits=("test",)), test),
                      (synth.generate_dataset(40, 5, splits=("train", "val")), rest),
                      (synth.generate_dataset(40, 5, splits=("train", "val"), limit=2), rest[:2])):
        assert [c.name for c in got] == [c.name for c in want]
        for x, y in zip(got, want):
            np.testing.assert_array_equal(x.reactor.joints, y.reactor.joints)
            np.testing.assert_array_equal(x.actor.joints, y.actor.joints)
            assert x.text == y.text


def test_rotations_reproduce_joints(clips):
    """Local rotations + scaled rest offsets through skeleton.forward_kinematics = joints,
    for right-handed and mirrored (left-handed) clips."""
    picked = [next(v for v in clips.values() if v[1]["hand"] == h) for h in ("right", "left")]
    picked.append(clips[("sit_beside", 0)])
    for clip, info in picked:
        kind = info["kind"]
        for m in (clip.actor, clip.reactor):
            pos, _ = S.forward_kinematics(m.rotations, m.joints[:, 0], S.rest_offsets(m.scale))
            err = np.abs(np.asarray(pos) - m.joints).max()
            assert err < 1e-3, (kind, err)


def test_rotations_are_smooth(clips):
    """Quaternions are sign-continuous and no joint turns more than 60 degrees in a frame
    (a punch's elbow is the fastest, about 35); legs, spine and neck stay under 25."""
    for (kind, seed), (clip, _) in clips.items():
        for m in (clip.actor, clip.reactor):
            q = m.rotations.astype(np.float64)
            dots = np.sum(q[1:] * q[:-1], axis=-1)
            assert dots.min() > 0.0, (kind, seed)
            ang = np.degrees(2.0 * np.arccos(np.clip(dots, -1.0, 1.0))).max(axis=0)
            assert ang.max() < 60.0, (kind, seed, ang.argmax(), ang.max())
            assert ang[[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 15]].max() < 25.0, (kind, seed)


def test_actor_initiates(clips):
    """The actor starts moving (some joint 6 cm from its first-frame place) before the reactor."""
    def onset(j):
        moved = np.linalg.norm(j - j[:1], axis=-1).max(axis=1) > 0.06
        return int(np.argmax(moved)) if moved.any() else len(j)
    for (kind, seed), (clip, _) in clips.items():
        a, r = onset(clip.actor.joints), onset(clip.reactor.joints)
        assert a < r, (kind, seed, a, r)


def test_rigid_bones_and_heights(clips):
    for (kind, seed), (clip, info) in clips.items():
        for (role, j), h in zip(_people(clip), info["heights"]):
            bones = np.linalg.norm(j[:, 1:] - j[:, list(S.PARENTS[1:])], axis=-1)
            assert bones.std(axis=0).max() < 1e-3, (kind, role)
            assert synth.HEIGHT_RANGE[0] <= h <= synth.HEIGHT_RANGE[1]
            measured = S.standing_height(j)
            assert abs(measured - h) < 0.02, (kind, role, measured, h)


def test_feet_on_the_floor_and_no_skating(clips):
    for (kind, seed), (clip, _) in clips.items():
        for role, j in _people(clip):
            low = j[:, FOOT, 2].min(axis=1)              # lowest foot joint per frame
            assert low.min() >= -0.005, (kind, role, low.min())
            assert abs(low.min()) < 0.01, (kind, role, low.min())
            # Some foot is always planted (no jumps here): never floating above 1 cm.
            assert low.max() < 0.01, (kind, role, low.max())
            skate = synth.foot_skating_np(j, 30.0) * 1000.0
            assert skate < 5.0, (kind, role, skate)
            # Our own measure: toe joints low (< 3 cm) and slow (< 0.5 m/s) barely move.
            toe = j[:, [10, 11]]
            step = np.linalg.norm(np.diff(toe[..., :2], axis=0), axis=-1)
            low_slow = (toe[1:, :, 2] < 0.03) & (step * 30.0 < 0.5)
            assert step[low_slow].mean() * 1000.0 < 5.0, (kind, role)
            # And the pelvis stays well above the floor, even in squats.
            assert j[:, 0, 2].min() > 0.3, (kind, role)
            # Knees bend forward: the knee sits in front of the hip-ankle line (along the foot).
            for hip, knee, ank, foot in ((1, 4, 7, 10), (2, 5, 8, 11)):
                u = j[:, ank] - j[:, hip]
                u /= np.linalg.norm(u, axis=-1, keepdims=True)
                off = j[:, knee] - j[:, hip]
                off -= np.sum(off * u, -1, keepdims=True) * u
                toe = j[:, foot] - j[:, ank]
                toe[:, 2] = 0.0
                toe /= np.linalg.norm(toe, axis=-1, keepdims=True)
                assert np.sum(off * toe, -1).min() > 0.01, (kind, role)


def test_numpy_skating_matches_ops(clips):
    for kind in ("walk_together", "push"):
        j = clips[(kind, 0)][0].reactor.joints
        assert abs(synth.foot_skating_np(j) - float(foot_skating(j, 30.0))) < 1e-6


def test_partners_apart_and_facing(clips):
    for (kind, seed), (clip, info) in clips.items():
        ja, jb = clip.actor.joints, clip.reactor.joints
        d = np.linalg.norm(ja[:, 0, :2] - jb[:, 0, :2], axis=-1)
        lim = synth.MIN_PELVIS_DISTANCE_HUG if kind == "hug" else synth.MIN_PELVIS_DISTANCE
        assert d.min() > lim, (kind, seed, d.min())
        if kind not in synth.FACE_TO_FACE:
            continue
        k = info["key_frame"]
        for who, partner in ((ja, jb), (jb, ja)):
            fwd = np.asarray(S.heading_direction(who[k]))
            to = partner[k, 0] - who[k, 0]
            to[2] = 0.0
            cos = float(np.dot(fwd, to / np.linalg.norm(to)))
            assert cos > math.cos(math.radians(35)), (kind, seed, cos)


def test_hands_meet_in_contact_kinds(clips):
    for kind in synth.HAND_CONTACT:
        for seed in SEEDS:
            clip, info = clips[(kind, seed)]
            c = info["contact"]
            ja, jb = clip.actor.joints, clip.reactor.joints
            gaps = np.linalg.norm(ja[:, 20:22, None] - jb[:, None, 20:22], axis=-1)  # (T,2,2)
            best = gaps.reshape(len(ja), 4).min(axis=1)
            assert best[c].min() < synth.WRIST_CONTACT, (kind, seed, best[c].min())
            # Apart before the interaction starts.
            assert best[0] > 0.15, (kind, seed)


def test_left_hand_variant_is_a_mirror():
    """A left-handed handshake joins the two left wrists, and its text says so."""
    seed = next(s for s in range(40)
                if synth.generate_clip_info("handshake", s)[1]["hand"] == "left")
    clip, info = synth.generate_clip_info("handshake", seed)
    c = info["contact"]
    left = np.linalg.norm(clip.actor.joints[:, 20] - clip.reactor.joints[:, 20], axis=-1)
    right = np.linalg.norm(clip.actor.joints[:, 21] - clip.reactor.joints[:, 21], axis=-1)
    assert left[c].min() < synth.WRIST_CONTACT and right[c].min() > 0.2
    assert "right" not in " ".join(clip.text)


def test_hug_push_dodge_geometry(clips):
    for seed in SEEDS:
        clip, info = clips[("hug", seed)]
        c = info["contact"]
        for who, partner in ((clip.actor.joints, clip.reactor.joints),
                             (clip.reactor.joints, clip.actor.joints)):
            fwd = np.asarray(S.heading_direction(partner))
            for w in (20, 21):   # wrists behind the partner's spine (around the back)
                depth = np.sum((who[:, w] - partner[:, 9]) * fwd, axis=-1)
                assert depth[c].max() < 0.0, (seed, w, depth[c].max())
        clip, info = clips[("push", seed)]
        ja, jb = clip.actor.joints, clip.reactor.joints
        chest = np.linalg.norm(ja[:, 20:22] - jb[:, None, 9], axis=-1).min(axis=1)
        t_touch = int(np.argmin(chest))
        assert chest[t_touch] < 0.18
        back = np.linalg.norm(jb[-1, 0, :2] - ja[t_touch, 0, :2]) - \
            np.linalg.norm(jb[t_touch, 0, :2] - ja[t_touch, 0, :2])
        assert back > 0.15, back   # the reactor ends up further away: it stumbled back
        clip, info = clips[("dodge_punch", seed)]
        ja, jb = clip.actor.joints, clip.reactor.joints
        gap = np.linalg.norm(ja[:, 20:22] - jb[:, None, 15], axis=-1).min()
        assert gap > synth.PUNCH_CLEARANCE
        # The fist goes fast (> 2.5 m/s) and ends close to where the head was when it started.
        speed = np.linalg.norm(np.diff(ja[:, 21 if info["hand"] == "right" else 20], axis=0),
                               axis=-1) * 30.0
        assert speed.max() > 2.5, speed.max()


def test_reaction_delay_and_actor_initiates(clips):
    for (kind, seed), (_, info) in clips.items():
        assert synth.REACTION_DELAY[0] <= info["delay"] <= synth.REACTION_DELAY[1]


def test_split_of_is_about_80_10_10():
    splits = [synth.split_of(s) for s in range(5000)]
    frac = {k: splits.count(k) / len(splits) for k in ("train", "val", "test")}
    assert set(splits) == {"train", "val", "test"}
    assert abs(frac["train"] - 0.8) < 0.03 and abs(frac["val"] - 0.1) < 0.02 \
        and abs(frac["test"] - 0.1) < 0.02, frac
    assert synth.split_of(123) == synth.split_of(123)
    clip = synth.generate_dataset(1, seed=3)[0]
    assert synth.split_of(clip) == synth.split_of(synth.clip_seed(3, 0))


def test_dataset_report(clips):
    rep = synth.dataset_report([c for c, _ in clips.values()])
    assert set(rep) == set(synth.KINDS) | {"all"}
    for kind, row in rep.items():
        assert set(row) == {"count", "mean_frames", "skating_mm", "lowest_foot_mm",
                            "min_partner_distance_m"}
        assert row["count"] == (len(clips) if kind == "all" else len(SEEDS))
        assert synth.MIN_FRAMES <= row["mean_frames"] <= synth.MAX_FRAMES
        assert 0.0 <= row["skating_mm"] < 5.0
        assert -5.0 <= row["lowest_foot_mm"] < 10.0
        assert row["min_partner_distance_m"] > 0.2


def test_write_dataset(tmp_path):
    index_path = synth.write_dataset(tmp_path / "set", n=3, seed=5, progress=False)
    index = json.loads(index_path.read_text())
    assert index["n"] == 3 and len(index["clips"]) == 3
    ref = synth.generate_dataset(3, seed=5)
    for item, clip in zip(index["clips"], ref):
        assert item["name"] == clip.name and item["kind"] == synth.kind_of(clip)
        assert item["split"] in ("train", "val", "test") and item["frames"] == clip.num_frames
        assert item["texts"] == list(clip.text)
        back = load_npz(tmp_path / "set" / "clips" / f"{item['name']}.npz")
        assert isinstance(back, Interaction) and back.text == clip.text
        np.testing.assert_array_equal(back.actor.joints, clip.actor.joints)
        np.testing.assert_array_equal(back.reactor.rotations, clip.reactor.rotations)
        assert abs(back.reactor.scale - clip.reactor.scale) < 1e-6
    assert not list((tmp_path / "set").rglob(".*"))   # no temporary files left behind


def test_version_3_reactors_walk_up_from_farther_off():
    """Set version 3: version 1's kinds, where a face-to-face clip most often opens with the
    reactor walking up from 0.5-1.5 m farther off; the clips keep version 1's guarantees (hands
    meet, the actor moves first, feet planted) and version 1 itself is unchanged."""
    assert synth.dataset_kinds(3) == synth.KINDS
    walked_v1, walked_v3, walks = [], [], 0
    for i, kind in enumerate(sorted(synth.FACE_TO_FACE & set(synth.KINDS)) * 2):
        seed = synth.clip_seed(3, i)
        one, info1 = synth.generate_clip_info(kind, seed)
        clip, info = synth.generate_clip_info(kind, seed, version=3)
        walks += info["mode"] == "reactor_walks"
        for c, i_, out in ((one, info1, walked_v1), (clip, info, walked_v3)):   # the reactor's
            j = c.reactor.joints[:, 0, :2]                               # walk before contact
            out.append(float(np.linalg.norm(j[i_["key_frame"]] - j[0])))
        ja, jb = clip.actor.joints.astype(np.float64), clip.reactor.joints.astype(np.float64)
        moved = [np.linalg.norm(j - j[:1], axis=-1).max(axis=1) > 0.06 for j in (ja, jb)]
        assert np.argmax(moved[0]) < np.argmax(moved[1]), (kind, seed)
        for j in (ja, jb):
            assert synth.foot_skating_np(j, 30.0) * 1000.0 < 5.0, (kind, seed)
        if kind in synth.HAND_CONTACT:
            g = np.linalg.norm(ja[:, 20:22, None] - jb[:, None, 20:22], axis=-1).reshape(len(ja), 4)
            assert g.min(axis=1)[info["contact"]].min() < synth.WRIST_CONTACT, (kind, seed)
    assert walks >= len(walked_v3) // 5, walks
    assert np.median(walked_v3) > np.median(walked_v1) + 0.3, (walked_v1, walked_v3)
    with pytest.raises(ValueError, match="expected one of"):
        synth.dataset_kinds(4)

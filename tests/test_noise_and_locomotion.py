"""Issue 25, parts 3-4: the depth-camera noise model and its training augmentation, the
engagement measures, and version 2 of the built-in set (lively people, locomotion kinds)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from humanx_jax import skeleton as S
from humanx_jax.data import noise, synth
from humanx_jax.data import synth_locomotion as loco

REPO = Path(__file__).resolve().parents[1]
FOOT = [7, 8, 10, 11]
TORSO = [0, 3, 6, 9, 12, 15]
# CMU iClone captures (../shared/data/cmu/iclone, 30 trials through loaders.load_any): the
# per-trial median joint speeds run from 0.109 m/s (002_10, wash self) to 2.948 m/s (002_03,
# run); pooled: median 0.374, p90 1.625 (benchmarks/NOTES.md, issue 25 parts 3-4).
CMU_TRIAL_MEDIANS = (0.109, 2.948)


def _speeds(j: np.ndarray) -> np.ndarray:
    return (np.linalg.norm(np.diff(j, axis=0), axis=-1) * 30.0).ravel()


# ----------------------------------------------------------------------------- noise


@pytest.fixture(scope="module")
def actor_batch():
    """(8, 190, 22, 3): one built-in actor, 8 times."""
    clip = synth.generate_clip("handshake", 3)
    return np.repeat(clip.actor.joints[None, :190], 8, axis=0)


def test_noise_statistics_and_determinism(actor_batch):
    cfg = noise.CameraNoise()
    many = np.repeat(actor_batch, 8, axis=0)            # (64, T): enough runs for the shares
    s1 = noise.corrupt(many, np.random.default_rng(5), cfg)
    s2 = noise.corrupt(many, np.random.default_rng(5), cfg)
    s3 = noise.corrupt(many, np.random.default_rng(6), cfg)
    np.testing.assert_array_equal(s1["joints"], s2["joints"])
    np.testing.assert_array_equal(s1["delivered"], s2["delivered"])
    assert not np.array_equal(np.isnan(s1["joints"]), np.isnan(s3["joints"]))
    conf = s1["confidence"]
    assert conf.shape == many.shape[:-1]
    # torso never lost; NaN exactly where the confidence is 0
    assert (conf[..., TORSO] == 1).all()
    np.testing.assert_array_equal(np.isnan(s1["joints"]).any(-1), conf == 0)
    assert abs((1 - conf[..., [20, 21]].mean()) - cfg.hands_missing) < 0.04
    assert abs((1 - conf[..., [7, 8, 10, 11]].mean()) - cfg.feet_missing) < 0.05
    assert abs((1 - s1["delivered"].mean()) - cfg.drop) < 0.02
    assert s1["delivered"][:, 0].all()
    # jitter of a few centimetres: per-coordinate std ~ cfg.jitter on the torso
    err = (s1["joints"] - many)[..., TORSO, :]
    assert 0.8 * cfg.jitter < np.std(err) < 1.2 * cfg.jitter
    for fill in ("live", "interp"):
        c = noise.CameraNoise(fill=fill)
        out = noise.noisy_actor(actor_batch, np.random.default_rng(5), c)
        assert out.shape == actor_batch.shape and out.dtype == np.float32
        assert np.isfinite(out).all()
        d = np.linalg.norm(out - actor_batch, axis=-1)
        assert 0.01 < d.mean() < 0.1, (fill, d.mean())
    # dropped frames repeat the last delivered one
    st = noise.corrupt(actor_batch, np.random.default_rng(1), noise.CameraNoise(jitter=0.0))
    full = noise.complete(st)
    b, t = np.argwhere(~st["delivered"])[0]
    np.testing.assert_array_equal(full[b, t], full[b, t - 1])


def test_live_fill_is_the_live_completer(actor_batch):
    """fill_live gives what humanx_jax.live.protocol.ActorCompleter gives frame by frame."""
    from humanx_jax.live.protocol import ActorCompleter

    st = noise.corrupt(actor_batch[0], np.random.default_rng(2),
                       noise.CameraNoise(drop=0.0, feet_missing=0.5))
    ours = noise.fill_live(st["joints"], st["confidence"])
    comp = ActorCompleter()
    theirs = np.stack([comp.complete(j, c) for j, c in zip(st["joints"], st["confidence"])])
    np.testing.assert_allclose(ours, theirs, atol=1e-4)


def test_noisy_copy_per_clip_streams(actor_batch):
    a = noise.noisy_copy(actor_batch[:3], seed=4)
    b = noise.noisy_copy(actor_batch[:2], seed=4)
    np.testing.assert_array_equal(a[:2], b)
    assert noise.camera_noise(None) is None and noise.camera_noise(False) is None
    assert noise.camera_noise(True) == noise.CameraNoise()
    assert noise.camera_noise({"jitter": 0.03}).jitter == 0.03
    with pytest.raises(ValueError):
        noise.CameraNoise(fill="zero")


def test_augmentation_in_a_tiny_planner_run(tmp_path, monkeypatch):
    """planner_train.actor_noise on: the training windows' history sees the noisy actor (a
    few cm from the clean one, finite) while targets keep the clean actor; off by default."""
    import train.planner as tp
    from humanx_jax.config import load_config, to_dict

    assert load_config("default").planner_train.actor_noise is None
    assert "actor_noise" not in to_dict(load_config("default"))["planner_train"]
    cache = tmp_path / "cache"
    shipped = REPO / "runs" / "data" / "text_minilm.npz"
    if shipped.exists():
        cache.mkdir()
        shutil.copy(shipped, cache / shipped.name)
    seen = []
    real = tp.make_group_step

    def spy(*a, **kw):
        step = real(*a, **kw)

        def wrapped(train_state, stats, reactor, actor, text, has, rng, rollout,
                    actor_obs=None):
            seen.append(None if actor_obs is None else
                        float(np.abs(np.asarray(actor_obs) - np.asarray(actor)).mean()))
            return step(train_state, stats, reactor, actor, text, has, rng, rollout,
                        actor_obs=actor_obs)

        return wrapped

    monkeypatch.setattr(tp, "make_group_step", spy)
    cfg = load_config("tiny", ["planner_train.batch=2", "planner_train.phase_steps=[6,0,0]",
                               "planner_train.warmup=1", "planner_train.actor_noise=true",
                               "data.synthetic_n=15", f"data.cache_dir={cache}"])
    out = tp.train_planner(cfg, tmp_path / "run", progress=False)
    assert out["finished"] and np.isfinite(out["metrics"]["loss"])
    assert seen and all(s is not None and 0.005 < s < 0.1 for s in seen), seen


# ----------------------------------------------------------------------------- engagement


def _standing(x, y, yaw):
    return np.asarray(S.standing_pose((x, y), yaw), np.float64)


def test_engagement_measures_on_constructed_cases():
    from eval import engagement as E

    T = 10
    actor = np.repeat(_standing(0.0, 0.0, 0.0)[None], T, 0)
    facing = np.repeat(_standing(1.0, 0.0, np.pi)[None], T, 0)
    away = np.repeat(_standing(1.0, 0.0, 0.0)[None], T, 0)
    r = np.stack([facing, away])
    a = np.stack([actor, actor])
    np.testing.assert_allclose(E.closest_approach(r, a), [1.0, 1.0], atol=1e-5)
    f = E.facing_error(r, a)
    assert f[0] < 1.0 and f[1] > 179.0, f
    # two wrists meeting: move the reactor's right wrist onto the actor's right wrist
    meet = facing.copy()
    meet[5:, 21] = actor[5:, 21] + np.array([0.05, 0.0, 0.0])
    w = E.closest_wrists(np.stack([meet, facing]), a)
    assert abs(w[0] - 0.05) < 1e-6 and w[1] > 0.5, w
    out = E.engagement(np.stack([meet, away]), a, ["handshake", "wave_back"])
    assert out["hands_meet"] == 1.0 and abs(out["wrists_m"] - 0.05) < 1e-6
    assert out["into_actor"] == 0.0
    # wrists that meet because the reactor walked into the actor do not count
    inside = np.repeat(_standing(0.1, 0.0, np.pi)[None], T, 0)
    inside[5:, 21] = actor[5:, 21]
    walked_in = E.engagement(np.stack([meet, inside]), a, ["handshake", "high_five"])
    assert walked_in["hands_meet"] == 0.5 and walked_in["into_actor"] == 0.5
    assert list(E.hands_meet(np.stack([meet, inside]), a)) == [True, False]
    assert 85.0 < out["facing_deg"] < 95.0      # mean of ~0 (handshake) and ~180 (away)
    # frames before ``start`` are not counted
    assert E.closest_wrists(np.stack([meet]), a[:1], start=0)[0] < 0.1
    late = facing.copy()
    late[:3, 21] = actor[:3, 21]
    assert E.closest_wrists(late[None], a[:1], start=3)[0] > 0.5


# ----------------------------------------------------------------------------- the set


@pytest.fixture(scope="module")
def v2_clips():
    """One version-2 clip of every kind of its cycle: kind -> (Interaction, info)."""
    kinds = list(dict.fromkeys(synth.dataset_kinds(2)))
    return {k: synth.generate_clip_info(k, synth.clip_seed(0, i), version=2)
            for i, k in enumerate(kinds)}


def test_version_1_is_unchanged():
    """The default set is the one the shipped checkpoints were trained and evaluated on."""
    want = [("00000-handshake-1926383459", 192, 11808.16, 15010.567),
            ("00001-high_five-592467769", 190, 8938.476, 11785.24),
            ("00002-wave_back-621272063", 194, 17598.555, 21925.621)]
    for c, (name, T, sa, sr) in zip(synth.generate_dataset(3, seed=11), want):
        assert (c.name, c.num_frames) == (name, T)
        assert abs(np.abs(c.actor.joints.astype(np.float64)).sum() - sa) < 0.05
        assert abs(np.abs(c.reactor.joints.astype(np.float64)).sum() - sr) < 0.05
    assert synth.dataset_kinds(1) == synth.KINDS
    with pytest.raises(ValueError, match="version"):
        synth.dataset_kinds(4)


def test_version_2_cycle_and_names():
    cycle = synth.dataset_kinds(2)
    assert set(loco.KINDS) <= set(cycle) and set(synth.KINDS) <= set(cycle)
    share = np.mean([k in loco.KINDS for k in cycle])
    assert abs(share - 2 / 3) < 1e-9
    d = synth.generate_dataset(2, seed=1, version=2)
    assert [synth.kind_of(c) for c in d] == list(cycle[:2])
    assert synth.kind_of("00020-circle-5") == "circle"


def test_new_kinds_deterministic_sane_with_text(v2_clips):
    for kind in loco.KINDS:
        clip, info = v2_clips[kind]
        again = synth.generate_clip(kind, info["seed"], version=2)
        np.testing.assert_array_equal(clip.reactor.joints, again.reactor.joints)
        assert clip.text == again.text
        assert len(set(clip.text)) == 3 and all(len(t) > 10 and "{" not in t for t in clip.text)
        assert synth.MIN_FRAMES <= clip.num_frames <= loco.MAX_FRAMES


def test_version_2_clips_pass_the_physical_checks(v2_clips):
    """synth's guarantees (tests/test_synth.py) on every version-2 kind."""
    for kind, (clip, info) in v2_clips.items():
        ja, jb = clip.actor.joints.astype(np.float64), clip.reactor.joints.astype(np.float64)
        for j, h, m in ((ja, info["heights"][0], clip.actor),
                        (jb, info["heights"][1], clip.reactor)):
            bones = np.linalg.norm(j[:, 1:] - j[:, list(S.PARENTS[1:])], axis=-1)
            assert bones.std(axis=0).max() < 1e-3, kind
            assert abs(S.standing_height(j) - h) < 0.02, kind
            low = j[:, FOOT, 2].min(axis=1)
            assert low.min() >= -0.005 and low.max() < 0.01, (kind, low.min(), low.max())
            assert synth.foot_skating_np(j) * 1000.0 < 5.0, kind
            q = m.rotations.astype(np.float64)
            ang = np.degrees(2 * np.arccos(np.clip(np.sum(q[1:] * q[:-1], -1), -1, 1)))
            assert ang.max() < 60.0, (kind, ang.max())
        d = np.linalg.norm(ja[:, 0, :2] - jb[:, 0, :2], axis=-1)
        lim = synth.MIN_PELVIS_DISTANCE_HUG if kind == "hug" else synth.MIN_PELVIS_DISTANCE
        assert d.min() > lim, (kind, d.min())

        def onset(j):
            moved = np.linalg.norm(j - j[:1], axis=-1).max(axis=1) > 0.06
            return int(np.argmax(moved)) if moved.any() else len(j)
        assert onset(ja) < onset(jb), kind
        if kind in synth.FACE_TO_FACE:
            k = info["key_frame"]
            for who, partner in ((ja, jb), (jb, ja)):
                fwd = np.asarray(S.heading_direction(who[k]))
                to = partner[k, 0] - who[k, 0]
                to[2] = 0.0
                assert np.dot(fwd, to / np.linalg.norm(to)) > math.cos(math.radians(35)), kind
    clip, info = v2_clips["walk_up_greet"]      # the fist bump: one wrist pair meets
    g = np.linalg.norm(clip.actor.joints[:, 20:22, None] - clip.reactor.joints[:, None, 20:22],
                       axis=-1).reshape(clip.num_frames, 4).min(axis=1)
    assert g[info["contact"]].min() < synth.WRIST_CONTACT
    clip, _ = v2_clips["step_back_fast"]
    v = np.linalg.norm(np.diff(clip.reactor.joints[:, 0, :2], axis=0), axis=-1).max() * 30
    assert v > 1.0, v


def test_version_2_moves_like_the_cmu_captures(v2_clips):
    """Joint speeds of one clip per kind, weighted as version 2's cycle mixes them: the median
    is within the CMU trials' range (and 10x version 1's 0.017 m/s), the tail reaches CMU's."""
    cycle = synth.dataset_kinds(2)
    v = np.concatenate([np.concatenate([_speeds(c.actor.joints), _speeds(c.reactor.joints)])
                        for k, (c, _) in v2_clips.items() for _ in range(cycle.count(k))])
    med, p90 = float(np.median(v)), float(np.percentile(v, 90))
    assert CMU_TRIAL_MEDIANS[0] <= med <= CMU_TRIAL_MEDIANS[1], med
    assert med > 0.17 and p90 > 0.8, (med, p90)

"""Windows, the span sampler, batched featurisation and statistics."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from humanx_jax import representation as rep
from humanx_jax.config import RepresentationConfig
from humanx_jax.data import windows as W
from humanx_jax.motion import Interaction, Motion, MotionFormatError
from humanx_jax.skeleton import REST_POSITIONS


def _walk(T, seed, with_rot=True):
    """A rest-pose body sliding along a random line (joints (T,22,3), identity rotations)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=2)
    d /= np.linalg.norm(d)
    t = np.arange(T, dtype=np.float32)[:, None] / 30.0
    shift = np.concatenate([rng.uniform(-2, 2, 2) + 0.8 * t * d, 0.02 * np.sin(6 * t)], -1)
    joints = REST_POSITIONS[None] + shift[:, None, :].astype(np.float32)
    rot = None
    if with_rot:
        rot = np.zeros((T, 22, 4), np.float32)
        rot[..., 0] = 1.0
    return Motion(joints, rotations=rot)


def _clips():
    lengths = [130, 61, 200, 59, 100]
    splits = ["train", "train", "val", "train", "test"]
    out = []
    for i, L in enumerate(lengths):
        out.append(Interaction(actor=_walk(L, 100 + i), reactor=_walk(L, i, with_rot=i != 2),
                               text=(f"clip {i} a", f"clip {i} b") if i != 1 else (),
                               name=f"c{i}"))
    return out, splits


@pytest.fixture(scope="module")
def dataset():
    clips, splits = _clips()
    return W.DatasetArrays.from_interactions(clips, splits=splits, kinds=lambda c: "walk")


def test_dataset_arrays_layout(dataset):
    clips, _ = _clips()
    assert dataset.num_clips == 5 and dataset.num_frames == 550
    assert dataset.offsets.tolist() == [0, 130, 191, 391, 450, 550]
    np.testing.assert_array_equal(dataset.reactor[191:391], clips[2].reactor.joints)
    np.testing.assert_array_equal(dataset.actor[450:550], clips[4].actor.joints)
    assert dataset.kinds == ["walk"] * 5 and dataset.names[3] == "c3"
    assert dataset.text_ids[1] == () and len(dataset.text_table) == 8
    assert [dataset.text_table[i] for i in dataset.text_ids[4]] == ["clip 4 a", "clip 4 b"]
    # clip 2 had no rotations: derived by IK (a rest pose -> identity local rotations)
    np.testing.assert_allclose(np.abs(dataset.reactor_rot[191:391, :, 0]), 1.0, atol=1e-5)
    assert dataset.clip_ids("train").tolist() == [0, 1, 3]
    assert dataset.clip_ids(["val", "test"]).tolist() == [2, 4]
    with pytest.raises(ValueError, match="split"):
        dataset.clip_ids("bogus")


def test_dataset_errors_name_the_clip():
    clips, _ = _clips()
    with pytest.raises(MotionFormatError, match="c2"):
        W.DatasetArrays.from_interactions(clips, derive_missing_rotations=False)
    m = _walk(70, 0)
    m.fps = 60.0
    with pytest.raises(MotionFormatError, match="fps"):
        W.DatasetArrays.from_interactions([Interaction(m, m, name="fast")])


def test_window_starts():
    c, s = W.window_starts([130, 61, 59, 60], 60, 40)
    assert c.tolist() == [0, 0, 1, 3] and s.tolist() == [0, 40, 0, 0]
    c, s = W.window_starts([10], 60, 40)
    assert len(c) == 0 and len(s) == 0
    with pytest.raises(ValueError):
        W.window_starts([100], 60, 0)


def test_sampler_spans_are_consecutive_frames_of_one_clip(dataset):
    smp = W.WindowSampler(dataset, h=20, k=40, n_windows=2, batch=3, seed=7, split="train",
                          stride=10, text_dim=5)
    assert smp.span == 100
    # train clips 0 (130) and 3 (59): only clip 0 has 100 frames, starts 0, 10, 20, 30
    assert smp.num_spans == 4 and set(smp.span_clip.tolist()) == {0}
    b = smp.batch(0)
    assert b["reactor"].shape == (3, 100, 22, 3) and b["actor"].shape == (3, 100, 22, 3)
    assert b["reactor_rot"].shape == (3, 100, 22, 4) and b["text"].shape == (3, 5)
    assert not b["text"].any()
    for i in range(3):
        c, s = int(b["clip"][i]), int(b["start"][i])
        o = dataset.offsets[c]
        np.testing.assert_array_equal(b["reactor"][i], dataset.reactor[o + s:o + s + 100])
        np.testing.assert_array_equal(b["actor"][i], dataset.actor[o + s:o + s + 100])
        assert dataset.text_table[b["text_index"][i]].startswith(f"clip {c} ")
    assert smp.window_bounds(0) == (0, 60) and smp.window_bounds(1) == (40, 100)


def test_sampler_is_deterministic_and_reshuffles(dataset):
    kw = dict(h=20, k=40, n_windows=1, batch=2, seed=3, split=None)
    a = W.WindowSampler(dataset, **kw)
    b = W.WindowSampler(dataset, **kw)
    assert a.num_spans == 2 + 1 + 4 + 1 + 1  # spans of 60 every 40 frames per clip
    for step in (0, 1, 7):
        x, y = a.batch(step), b.batch(step)
        for key in x:
            np.testing.assert_array_equal(x[key], y[key])
    # one epoch visits every span; the next epoch visits them in another order
    ep0 = [(int(c), int(s)) for bt in a.epoch(0) for c, s in zip(bt["clip"], bt["start"])]
    ep1 = [(int(c), int(s)) for bt in a.epoch(1) for c, s in zip(bt["clip"], bt["start"])]
    every = set(zip(a.span_clip.tolist(), a.span_start.tolist()))
    assert set(ep0) == every and set(ep1) == every and ep0 != ep1
    c = W.WindowSampler(dataset, **{**kw, "seed": 4})
    ep0_c = [(int(x), int(y)) for bt in c.epoch(0) for x, y in zip(bt["clip"], bt["start"])]
    assert set(ep0_c) == every and ep0_c != ep0  # another seed, another order
    it = iter(a)
    np.testing.assert_array_equal(next(it)["start"], a.batch(0)["start"])
    np.testing.assert_array_equal(next(it)["start"], a.batch(1)["start"])
    # the thread pool's batches are batch(step), in order, from any start
    pre = a.prefetch(5, workers=3)
    for step in range(5, 15):
        x, y = next(pre), a.batch(step)
        for key in x:
            np.testing.assert_array_equal(x[key], y[key])
    pre.close()


def test_sampler_text_callback_and_errors(dataset):
    table = np.arange(len(dataset.text_table) * 4, dtype=np.float32).reshape(-1, 4)

    def embed(idx):
        out = np.zeros((len(idx), 4), np.float32)
        out[idx >= 0] = table[idx[idx >= 0]]
        return out

    smp = W.WindowSampler(dataset, batch=4, split="val", text_embed=embed)
    b = smp.batch(0)
    np.testing.assert_array_equal(b["text"], table[b["text_index"]])
    with pytest.raises(ValueError, match="frames a span needs"):
        W.WindowSampler(dataset, h=20, k=40, n_windows=10, split="train")


def test_featurise_windows_matches_canonicalise(dataset):
    smp = W.WindowSampler(dataset, batch=4, split=None, seed=1)
    b = smp.batch(0)
    z, tr = W.featurise_windows(b["reactor"], b["actor"], b["reactor_rot"])
    assert z.shape == (4, 60, 443) and tr.yaw.shape == (4,)
    z1, _ = jax.jit(rep.canonicalise)(b["reactor"][1], b["actor"][1], b["reactor_rot"][1])
    assert np.abs(np.asarray(z[1]) - np.asarray(z1)).max() < 1e-5
    r2, a2 = jax.jit(rep.recover_joints)(z, tr)
    assert np.abs(np.asarray(r2) - b["reactor"]).max() < 1e-4
    assert np.abs(np.asarray(a2) - b["actor"]).max() < 1e-4


def test_stats_pooling_save_load_normalise(tmp_path):
    rng = np.random.default_rng(0)
    z = rng.normal(size=(50, 60, 443)).astype(np.float32)
    L = rep.LAYOUT
    z[..., L.local_pos] *= np.linspace(0.1, 2.0, 63, dtype=np.float32)
    z[..., L.root_height] = 0.9 + 0.05 * z[..., L.root_height]
    for g in rep.BINARY_GROUPS:
        z[..., getattr(L, g)] = (z[..., getattr(L, g)] > 0.5).astype(np.float32)
    z[..., L.actor_rot] = 0.5  # constant: hits the std floor
    st = W.compute_stats(z)
    assert st["mean"].shape == (443,) and st["std"].shape == (443,)
    flat = z.reshape(-1, 443).astype(np.float64)
    np.testing.assert_allclose(st["mean"][L.local_pos], flat[:, L.local_pos].mean(0), atol=1e-4)
    # one std per group: the mean per-feature std
    assert np.unique(st["std"][L.local_pos]).size == 1
    np.testing.assert_allclose(st["std"][L.local_pos][0], flat[:, L.local_pos].std(0).mean(),
                               rtol=1e-4)
    np.testing.assert_allclose(st["std"][L.root_height], 0.05, rtol=0.05)
    for g in rep.BINARY_GROUPS:
        assert (st["mean"][getattr(L, g)] == 0).all() and (st["std"][getattr(L, g)] == 1).all()
    assert (st["std"][L.actor_rot] == 1e-3).all()
    # streaming over chunks gives the same numbers
    st2 = W.compute_stats(iter([z[:20], z[20:]]))
    np.testing.assert_allclose(st2["std"], st["std"], rtol=1e-5)
    np.testing.assert_allclose(st2["mean"], st["mean"], atol=1e-5)
    unpooled = W.compute_stats(z, pooled=False)
    assert np.unique(unpooled["std"][L.local_pos]).size > 1
    # normalise / denormalise round trip; save/load
    zn = W.normalise(z, st)
    np.testing.assert_allclose(W.denormalise(zn, st), z, atol=1e-4)
    p = W.save_stats(tmp_path / "stats.npz", st)
    back = W.load_stats(p)
    np.testing.assert_array_equal(back["mean"], st["mean"])
    np.testing.assert_array_equal(back["std"], st["std"])
    bad = tmp_path / "bad.npz"
    np.savez(bad, mean=np.zeros(10), std=np.ones(10))
    with pytest.raises(MotionFormatError, match="bad.npz"):
        W.load_stats(bad)
    with pytest.raises(ValueError, match="non-finite"):
        W.compute_stats(np.full((2, 443), np.nan, np.float32))


def test_stats_of_real_features(dataset):
    smp = W.WindowSampler(dataset, batch=4, split=None, seed=0)
    st = W.stats_from_sampler(smp, n_batches=2)
    assert np.isfinite(st["mean"]).all() and (st["std"] >= 1e-3).all()
    b = smp.batch(0)
    z, _ = W.featurise_windows(b["reactor"], b["actor"], b["reactor_rot"])
    zn = np.asarray(W.normalise(z, st))
    assert np.isfinite(zn).all()
    # root height: the rest pose's pelvis z mean
    assert abs(float(st["mean"][rep.LAYOUT.root_height][0]) - REST_POSITIONS[0, 2]) < 0.05
    gcfg = RepresentationConfig(canonical=False)
    zg, trg = W.featurise_windows(b["reactor"], b["actor"], b["reactor_rot"], cfg=gcfg)
    assert np.abs(np.asarray(zg) - np.asarray(z)).max() > 0.1 and float(np.abs(trg.yaw).max()) == 0


def test_bench_data_smoke(capsys):
    import argparse
    import json

    from humanx_jax.bench import bench_data

    assert bench_data(argparse.Namespace(frames=1000, batch=8, json=True)) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 1 * 8 * 60 * 3 and out["windows"] == 24  # ceil(1000/60)=17 -> 3x8
    assert out["finite"] and out["frames_per_s"] > 0 and out["compile_s"] > 0

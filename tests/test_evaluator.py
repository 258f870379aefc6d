"""Text-motion evaluator: features, loss, a short CPU training run, checkpoint round trip."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from eval import evaluator as E
from humanx_jax import checkpoint as ckpt
from humanx_jax import rotations as R
from humanx_jax.data import synth
from humanx_jax.skeleton import standing_pose

TINY = dict(hidden=64, layers=3, embed_dim=256, steps=60, batch=32, window=120, lr=2e-3,
            temperature=0.1, seed=0)


@pytest.fixture(scope="module")
def encoder():
    from humanx_jax.text import TextEncoder
    try:
        return TextEncoder.load("minilm")
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"MiniLM text encoder not available: {e}")


@pytest.fixture(scope="module")
def clips():
    return synth.generate_dataset(24, seed=0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, clips, encoder):
    out = tmp_path_factory.mktemp("evaluator")
    summary = E.train_evaluator(TINY, out, clips=clips, text_encoder=encoder, log_every=20)
    return out, summary


def _rigid(j, yaw, shift):
    """Rotate (..., 3) points about +Z by ``yaw`` and translate by ``shift``."""
    return (np.asarray(R.rotate_z(np.asarray(j, np.float32), np.float32(yaw)))
            + np.asarray(shift, np.float32))


def test_window_features_canonical_and_invariant():
    T = 5
    r = np.repeat(standing_pose()[None], T, axis=0)
    a = np.repeat(standing_pose(root_xy=(1.0, 0.0), yaw=math.pi)[None], T, axis=0)
    r[:, :, 0] += 0.01 * np.arange(T)[:, None]           # reactor walks 1 cm/frame along +X
    f = np.asarray(E.window_features(r, a))
    assert f.shape == (T, E.feature_dim(True)) == (T, 264)
    # The reactor starts at the origin facing +X: canonical positions are the world ones.
    np.testing.assert_allclose(f[:, :66].reshape(T, 22, 3), r, atol=1e-5)
    vel = f[:, 66:132].reshape(T, 22, 3)
    np.testing.assert_allclose(vel[0], 0.0, atol=1e-7)
    np.testing.assert_allclose(vel[1:, :, 0], 0.01, atol=1e-5)
    np.testing.assert_allclose(f[:, 132:198].reshape(T, 22, 3), a, atol=1e-5)
    # Moving and turning the whole scene changes nothing.
    g = np.asarray(E.window_features(_rigid(r, 1.1, [3, -2, 0]), _rigid(a, 1.1, [3, -2, 0])))
    np.testing.assert_allclose(g, f, atol=1e-4)
    assert E.window_features(r, a, use_actor=False).shape == (T, 132)


def test_contrastive_loss_known_values():
    import jax.numpy as jnp
    b = 8
    same = jnp.ones((b, 4)) / 2.0
    # All embeddings equal: uniform logits -> log B whatever the targets.
    assert (float(E.contrastive_loss(same, same, jnp.arange(b), 0.1))
            == pytest.approx(math.log(b), rel=1e-5))
    eye = jnp.eye(b)
    assert float(E.contrastive_loss(eye, eye, jnp.arange(b), 0.01)) < 1e-3
    # Two rows sharing a sentence are positives of each other: aligned pairs (0, 1) duplicated.
    ids = jnp.array([0, 0, 1, 2, 3, 4, 5, 6])
    m = eye.at[1].set(eye[0])
    loss = float(E.contrastive_loss(m, m, ids, 0.01))
    assert loss == pytest.approx(math.log(2) * 2 / b, rel=1e-3)


def test_training_reduces_loss_and_retrieves(trained):
    _, s = trained
    hist = np.array(s["history"])
    assert hist[0, 0] == 1 and hist[-1, 0] == TINY["steps"]
    assert hist[0, 1] == pytest.approx(math.log(32), rel=0.1)     # starts near chance
    assert hist[-1, 1] < 0.6 * hist[0, 1]
    assert np.all(np.diff(hist[:, 1])[:2] < 0)
    top = s["train"]["r_precision"]
    assert s["train"]["windows"] >= 32
    assert top[2] > 2 * 3 / 32, top         # top-3 well above chance (3/32)
    assert top[0] <= top[1] <= top[2]


def test_checkpoint_round_trip_gives_identical_embeddings(trained, clips, encoder):
    out, s = trained
    ev = s["evaluator"]
    loaded = E.Evaluator.load(out, text_encoder=encoder)
    assert loaded.cfg == ev.cfg and loaded.cfg.hidden == TINY["hidden"]
    assert ckpt.read_meta(out)["format"] == E.FORMAT
    c = clips[:3]
    r = np.stack([x.reactor.joints[:90] for x in c])
    a = np.stack([x.actor.joints[:90] for x in c])
    m0, m1 = ev.motion_embed(r, a), loaded.motion_embed(r, a)
    assert m0.shape == (3, 256)
    np.testing.assert_array_equal(m0, m1)
    texts = [x.text[0] for x in c]
    t0, t1 = ev.text_embed(texts), loaded.text_embed(texts)
    assert t0.shape == (3, 256)
    np.testing.assert_array_equal(t0, t1)
    np.testing.assert_allclose(np.linalg.norm(m0, axis=1), 1.0, rtol=1e-5)
    # Chunked/padded batches give the rows that single windows give; rigid motion is invisible.
    np.testing.assert_allclose(loaded.motion_embed(r[1:2], a[1:2])[0], m1[1], atol=1e-5)
    moved = loaded.motion_embed(_rigid(r, -2.0, [1, 5, 0]), _rigid(a, -2.0, [1, 5, 0]))
    np.testing.assert_allclose(moved, m1, atol=1e-4)
    with pytest.raises(ValueError, match="motion_embed"):
        loaded.motion_embed(r, a[:2])


def test_reaction_quality_of_ground_truth(trained, clips):
    _, s = trained
    ev = s["evaluator"]
    # 48 windows: the first and last 120 frames of every clip.
    r = np.stack([x.reactor.joints[:120] for x in clips] + [x.reactor.joints[-120:] for x in clips])
    a = np.stack([x.actor.joints[:120] for x in clips] + [x.actor.joints[-120:] for x in clips])
    texts = [x.text[0] for x in clips] * 2
    q = E.reaction_quality(ev, r, r, a, texts)
    assert q["fid"] == pytest.approx(0.0, abs=1e-3)
    assert q["diversity"] is None and len(q["r_precision"]) == 3
    assert q["mm_dist"] == pytest.approx(q["mm_dist_gt"])
    q2 = E.reaction_quality(ev, np.roll(r, 5, axis=0), r, a, texts)
    assert q2["fid"] >= 0.0 and q2["mm_dist"] > q["mm_dist"]


def test_load_errors(tmp_path):
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint"):
        E.Evaluator.load(tmp_path / "missing")
    ckpt.save(tmp_path / "other", 1, {"w": np.zeros(3, np.float32)}, {"format": "planner"})
    with pytest.raises(ckpt.CheckpointError, match="not an evaluator"):
        E.Evaluator.load(tmp_path / "other")
    with pytest.raises(ValueError, match="unknown config keys"):
        E.EvaluatorConfig.from_dict({"hiden": 3})


def test_cmd_train_evaluator_writes_a_checkpoint(tmp_path, capsys, encoder):
    args = argparse.Namespace(out=str(tmp_path / "ev"), steps=2, seed=1, n_clips=4, batch=8,
                              window=120, hidden=32, layers=2)
    assert E.cmd_train_evaluator(args) == 0
    assert "evaluator written to" in capsys.readouterr().out
    meta = ckpt.read_meta(tmp_path / "ev")
    assert meta["config"]["steps"] == 2 and meta["config"]["hidden"] == 32
    ev = E.Evaluator.load(tmp_path / "ev", text_encoder=encoder)
    assert ev.text_embed(["two people shake hands"]).shape == (1, 256)

"""The results table's baselines (humanx_jax/baselines.py, train/baselines.py): their losses on
cases with known answers, a few training steps that lower the loss, Orbax round trip, and finite
reactor windows of the right shape through the same online sweep as the planner."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from humanx_jax import baselines as B
from humanx_jax import representation as rep
from humanx_jax.config import load_config
from humanx_jax.planner import losses
from humanx_jax.planner.model import normalise
from planner_utils import pair_batch

H, K = 20, 40


def _cfg(kind, extra=()):
    return load_config("tiny", [f"baseline.kind={kind}", "planner_train.phase_steps=[40,0,0]",
                                "planner_train.warmup=1", "planner_train.lr=2e-3", *extra])


def _stats(z):
    from humanx_jax.data.windows import compute_stats

    s = compute_stats(np.asarray(z))
    return {k: jnp.asarray(v) for k, v in s.items()}


@pytest.fixture(scope="module")
def windows():
    """Ground-truth windows of h+k frames: joints, features, statistics."""
    r, a = pair_batch(4, H + K, seed=3)
    z, _ = rep.canonicalise(r, a)
    return {"reactor": r, "actor": a, "z": np.asarray(z), "stats": _stats(z),
            "text": np.random.default_rng(0).normal(size=(4, 384)).astype(np.float32) * 0.05,
            "has": np.ones(4, np.float32)}


def test_reactor_losses_known_answers(windows):
    z = jnp.asarray(windows["z"])
    cfg = load_config("tiny")
    hist, fut = z[:, :H], z[:, H:]
    # Continuity holds on real data: the junction displacement is the frame's velocity.
    assert float(B.reactor_prefix_loss(hist, fut, cfg.representation)) < 1e-8
    # A 10 cm jump forward at the junction (root velocity of the first predicted frame + 0.1 m;
    # every joint follows the root, the velocity features are unchanged): 0.1^2 per joint.
    jumped = fut.at[:, 0, rep.LAYOUT.root_vel.start].add(0.1)
    loss = float(B.reactor_prefix_loss(hist, jumped, cfg.representation))
    assert loss == pytest.approx(0.01, rel=0.05)
    # The reactor term of the planner's foot loss: equal when the actor's feet do not move.
    still = fut.at[:, :, rep.LAYOUT.actor_vel].set(0.0)
    assert float(B.reactor_foot_loss(still, fut)) == pytest.approx(
        float(losses.foot_loss(still, fut)), rel=1e-6)
    no_vel = fut.at[:, :, rep.LAYOUT.local_vel].set(0.0)
    assert float(B.reactor_foot_loss(no_vel, fut)) == 0.0


def test_camdm_reads_only_the_reactor_slots(windows):
    model = B.make_model(_cfg("camdm"))
    params = model.init(jax.random.PRNGKey(0))
    # perturb the zero-initialised output layers so the network is not constant
    params = jax.tree_util.tree_map(
        lambda p: p + 0.02 * jax.random.normal(jax.random.PRNGKey(1), p.shape), params)
    zn = normalise(jnp.asarray(windows["z"]), windows["stats"])
    hist = model.history_tokens(zn[:, :H])
    x = jnp.pad(zn[:, H:, :B.X_DIM], ((0, 0), (0, 0), (0, B.COND_DIM - B.X_DIM)))
    noise = jax.random.normal(jax.random.PRNGKey(2), x.shape)
    t = jnp.full((4,), 3, jnp.int32)
    apply = jax.jit(model.apply)
    a = apply(params, x, hist, t, jnp.asarray(windows["text"]), jnp.ones(4))
    b = apply(params, x.at[..., B.X_DIM:].set(noise[..., B.X_DIM:]), hist, t,
              jnp.asarray(windows["text"]), jnp.ones(4))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(jnp.abs(a[..., B.X_DIM:]).max()) == 0.0 and float(jnp.abs(a).max()) > 0.0


@pytest.fixture(scope="module")
def trained(windows):
    """Each baseline after 40 AdamW steps on one fixed batch (the real training step)."""
    from train.baselines import make_train_step
    from train.planner import make_optimizer

    out = {}
    for kind in B.KINDS:
        cfg = _cfg(kind)
        model = B.make_model(cfg)
        tx = make_optimizer(cfg)
        params = model.init(jax.random.PRNGKey(0))
        state = {"params": params, "ema": params, "opt_state": tx.init(params),
                 "step": jnp.int32(0)}
        step = make_train_step(model, tx, cfg)
        hist = []
        for i in range(40):
            state, m = step(state, windows["stats"], windows["reactor"], windows["actor"],
                            windows["text"], windows["has"], jax.random.PRNGKey(i))
            hist.append(float(m["loss"]))
        out[kind] = (cfg, model, state, hist)
    return out


@pytest.mark.parametrize("kind", B.KINDS)
def test_training_steps_lower_the_loss(trained, kind):
    _, _, state, hist = trained[kind]
    assert int(state["step"]) == 40 and all(np.isfinite(hist))
    first, last = np.mean(hist[:5]), np.mean(hist[-5:])
    assert last < 0.7 * first, (kind, first, last)


@pytest.mark.parametrize("kind", B.KINDS)
def test_windows_through_the_sweep(trained, windows, kind):
    from eval.sweep import batched_react, warmup_poses

    _, model, state, _ = trained[kind]
    params, stats = state["params"], windows["stats"]
    T = H + 2 * K + 5           # three windows, the last one cropped
    r, a = pair_batch(4, T, seed=11)
    text, has = windows["text"], np.array([1.0, 1.0, 1.0, 0.0], np.float32)
    reactor, sec = batched_react(model, params, stats, a, text, has, seed=0)
    assert reactor.shape == (4, T, 22, 3) and np.isfinite(reactor).all() and sec > 0
    np.testing.assert_allclose(reactor[:, :H], np.repeat(warmup_poses(a)[:, None], H, 1))
    # After training on ground-truth windows, a window planned from a ground-truth history
    # stays near the ground truth (the recovered pelvis within 0.5 m of it).
    out = model.sample_window_jit(params, stats, jnp.asarray(windows["reactor"][:, :H]),
                                  jnp.asarray(windows["actor"][:, :H]),
                                  jnp.asarray(windows["text"]), jnp.asarray(windows["has"]),
                                  jax.random.PRNGKey(0))
    assert out["reactor"].shape == (4, K, 22, 3) and out["reactor_rot"].shape == (4, K, 22, 4)
    assert "actor" not in out
    err = np.linalg.norm(np.asarray(out["reactor"])[:, :, 0] - windows["reactor"][:, H:, 0],
                         axis=-1)
    assert err.mean() < 0.5
    again, _ = batched_react(model, params, stats, a, text, has, seed=1)
    if kind == "interformer":   # deterministic: the seed does not matter
        np.testing.assert_allclose(again, reactor, atol=1e-5)
    else:                       # diffusion: another seed samples another reaction
        assert np.abs(again[:, H:] - reactor[:, H:]).max() > 1e-4


@pytest.mark.slow
def test_train_baseline_checkpoint_and_load(tmp_path):
    """train_baseline end to end on a few built-in clips: Orbax checkpoint, metrics, resume,
    load_baseline and eval.sweep.load_model find it by its kind."""
    from eval.sweep import load_model
    from humanx_jax import checkpoint as ckpt
    from train.baselines import load_baseline, train_baseline

    cfg = load_config("tiny", ["baseline.kind=interformer", "planner_train.phase_steps=[4,0,0]",
                               "planner_train.log_every=2", "planner_train.val_every=4",
                               "planner_train.ckpt_every=4", "data.synthetic_n=12",
                               f"data.cache_dir={tmp_path / 'cache'}"])
    s = train_baseline(cfg, tmp_path / "run", progress=False)
    assert s["finished"] and s["step"] == 4 and ckpt.latest_step(tmp_path / "run/checkpoints") == 4
    with pytest.raises(FileExistsError):
        train_baseline(cfg, tmp_path / "run", progress=False)
    more = load_config("tiny", ["baseline.kind=interformer", "planner_train.phase_steps=[6,0,0]",
                                "planner_train.log_every=2", "planner_train.val_every=6",
                                "planner_train.ckpt_every=6", "data.synthetic_n=12",
                                f"data.cache_dir={tmp_path / 'cache'}"])
    s2 = train_baseline(more, tmp_path / "run", resume=True, progress=False)
    assert s2["step"] == 6
    model, params, stats, meta = load_baseline(tmp_path / "run/checkpoints")
    assert meta["kind"] == "interformer" and isinstance(model, B.InterFormerStyle)
    assert stats["mean"].shape == (443,)
    assert type(load_model(tmp_path / "run/checkpoints")[0]) is B.InterFormerStyle
    # Resuming another kind's run is refused before anything is built.
    wrong = load_config("tiny", ["baseline.kind=camdm", "planner_train.phase_steps=[8,0,0]",
                                 "data.synthetic_n=12", f"data.cache_dir={tmp_path / 'cache'}"])
    with pytest.raises(ckpt.CheckpointError):
        train_baseline(wrong, tmp_path / "run", resume=True, progress=False)
    with pytest.raises(ValueError, match="not a baseline"):
        B.make_model(load_config("tiny"))

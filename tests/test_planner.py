"""Planner pieces: denoiser, diffusion sampler and guidance, loss terms, the scheduled step."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from humanx_jax import representation as rep
from humanx_jax.config import DenoiserConfig, load_config
from humanx_jax.planner import diffusion
from humanx_jax.planner.denoiser import Denoiser, init_denoiser, param_count
from humanx_jax.planner.losses import foot_loss, inter_loss, planner_loss, prefix_loss
from humanx_jax.planner.model import Planner
from planner_utils import pair_batch

L = rep.LAYOUT


def test_denoiser_shapes_and_sizes():
    m = Denoiser(DenoiserConfig(layers=1, hidden=32, heads=2), rep.FEATURE_DIM, 20, 40)
    p = init_denoiser(m, jax.random.PRNGKey(0), 384)
    out = m.apply({"params": p}, jnp.ones((3, 40, 443)), jnp.ones((3, 20, 443)),
                  jnp.array([0, 3, 7]), jnp.ones((3, 384)), jnp.array([1.0, 0.0, 1.0]))
    assert out.shape == (3, 40, 443) and out.dtype == jnp.float32
    # adaLN-Zero: the output projection starts at zero, so the first prediction is the mean.
    assert float(jnp.abs(out).max()) == 0.0
    paper = load_config("paper").denoiser
    assert (paper.layers, paper.hidden) == (8, 512)
    big = Denoiser(paper, rep.FEATURE_DIM, 20, 40)
    n = param_count(jax.eval_shape(lambda: init_denoiser(big, jax.random.PRNGKey(0), 384)))
    assert 30e6 < n < 50e6


def test_text_mask_selects_null_embedding():
    cfg = DenoiserConfig(layers=1, hidden=32, heads=2)
    m = Denoiser(cfg, rep.FEATURE_DIM, 4, 6)
    p = init_denoiser(m, jax.random.PRNGKey(0), 8)
    # Perturb every zero-initialised kernel so the output depends on the inputs.
    p = jax.tree_util.tree_map(
        lambda x: x + 0.05 * jax.random.normal(jax.random.PRNGKey(1), x.shape), p)
    z, h, t = jnp.ones((2, 6, 443)), jnp.ones((2, 4, 443)), jnp.array([1, 1])
    txt = jax.random.normal(jax.random.PRNGKey(2), (2, 8))
    off = m.apply({"params": p}, z, h, t, txt, jnp.zeros(2))
    off2 = m.apply({"params": p}, z, h, t, txt * 3.0, jnp.zeros(2))
    on = m.apply({"params": p}, z, h, t, txt, jnp.ones(2))
    np.testing.assert_allclose(off, off2, atol=1e-5)  # masked text is ignored
    assert float(jnp.abs(on - off).max()) > 1e-4


def test_schedule_and_forward_diffusion():
    s = diffusion.make_schedule(8)
    ac = np.asarray(s.alphas_cumprod)
    assert ac.shape == (8,) and np.all(np.diff(ac) < 0) and 0 < ac[-1] < 0.05
    z0 = jnp.ones((2, 3, 4))
    noise = jnp.zeros_like(z0)
    zt = diffusion.q_sample(s, z0, jnp.array([0, 7]), noise)
    np.testing.assert_allclose(zt[0], np.sqrt(ac[0]), rtol=1e-6)
    np.testing.assert_allclose(zt[1], np.sqrt(ac[7]), rtol=1e-6)
    with pytest.raises(ValueError):
        diffusion.make_schedule(4, "quadratic")


def test_sampler_with_oracle_denoiser_returns_its_x0():
    s = diffusion.make_schedule(8)
    target = jax.random.normal(jax.random.PRNGKey(3), (2, 5, 7))

    def oracle(params, z_t, hist, t, text, mask):
        return jnp.concatenate([target, target])[: z_t.shape[0]] * 0 + jnp.tile(target, (2, 1, 1))

    out = diffusion.sample(oracle, None, s, jnp.zeros((2, 4, 7)), jnp.zeros((2, 3)),
                           jnp.ones(2), jax.random.PRNGKey(0), 5, guidance=5.0)
    np.testing.assert_allclose(out, target, atol=1e-5)


def test_guidance_combines_branches():
    s = diffusion.make_schedule(2)

    def fake(params, z_t, hist, t, text, mask):  # cond branch -> 1, uncond -> 0
        return jnp.broadcast_to(mask[:, None, None], z_t.shape)

    x0 = diffusion.guided_x0(fake, None, jnp.zeros((3, 2, 1)), jnp.zeros((3, 1, 1)),
                             jnp.zeros(3, jnp.int32), jnp.zeros((3, 2)), jnp.array([1.0, 1.0, 0.0]),
                             5.0)
    np.testing.assert_allclose(x0[:, 0, 0], [5.0, 5.0, 0.0])
    del s


def _window(seed=0):
    r, a = pair_batch(2, 60, seed)
    z, _ = rep.canonicalise(r, a)
    return np.asarray(z)


def test_prefix_loss_zero_on_real_data_positive_on_jump():
    z = _window()
    rcfg = load_config("default").representation
    assert float(prefix_loss(z[:, :20], z[:, 20:], rcfg)) < 1e-8
    jump = z.copy()
    jump[:, 20:, L.local_pos] += 0.05  # every joint teleports 5 cm at the junction
    assert float(prefix_loss(z[:, :20], jump[:, 20:], rcfg)) > 1e-4


def test_foot_loss_zero_when_contact_feet_still():
    z = _window()
    pred = z.copy()
    pred[..., L.local_vel] = 0.0
    pred[..., L.actor_vel] = 0.0
    target = z.copy()
    target[..., L.foot_contact] = 1.0
    target[..., L.actor_contact] = 1.0
    assert float(foot_loss(pred, target)) == 0.0
    pred[..., L.local_vel] = 0.01  # feet sliding 0.3 m/s while in contact
    assert float(foot_loss(pred, target)) > 0.1


def test_inter_loss_masked_by_field():
    rcfg = load_config("default").representation
    z = _window()
    target = z.copy()
    target[..., L.field] = 0.0
    assert float(inter_loss(z, target, rcfg)) == 0.0
    target[..., L.field] = 1.0
    assert float(inter_loss(z, target, rcfg)) > 0.1  # people ~1 m apart


def test_planner_loss_terms_finite():
    cfg = load_config("tiny")
    z = jnp.asarray(_window())
    stats = {"mean": z.reshape(-1, 443).mean(0), "std": z.reshape(-1, 443).std(0) + 1e-2}
    zn = (z - stats["mean"]) / stats["std"]
    total, terms = planner_loss(zn[:, 20:], zn[:, 20:], zn[:, :20], stats, cfg.loss,
                                cfg.representation)
    assert float(terms["simple"]) == 0.0 and float(terms["prefix"]) < 1e-8
    assert np.isfinite(float(total))


def test_scheduled_group_step_learns_and_rolls_out():
    from train.planner import gt_probability, make_group_step, make_optimizer

    cfg = load_config("tiny", ["planner_train.lr=3e-3", "planner_train.warmup=1"])
    pl = Planner(cfg)
    tx = make_optimizer(cfg)
    r, a = pair_batch(4, 20 + 3 * 40, seed=5)
    z, _ = rep.canonicalise(r[:, :60], a[:, :60])
    flat = z.reshape(-1, 443)
    stats = {"mean": flat.mean(0), "std": flat.std(0) + 1e-2}
    params = pl.init(jax.random.PRNGKey(0))
    st = {"params": params, "ema": params, "opt_state": tx.init(params), "step": jnp.int32(0)}
    step = make_group_step(pl, tx, cfg)
    text, has = jnp.ones((4, 384)), jnp.ones(4)
    losses = []
    for i in range(8):
        st, m = step(st, stats, r, a, text, has, jax.random.PRNGKey(i), rollout=False)
        losses.append(float(m["simple"]))
    assert int(st["step"]) == 24
    assert losses[-1] < 0.8 * losses[0]
    assert float(m["rollout_frac"]) == 0.0
    # Rollout phase: past phase 1 + phase 2 the history is always the model's own sample.
    st["step"] = jnp.int32(sum(cfg.planner_train.phase_steps))
    assert float(gt_probability(st["step"], cfg.planner_train.phase_steps)) == 0.0
    st, m = step(st, stats, r, a, text, has, jax.random.PRNGKey(99), rollout=True)
    # windows 1 and 2 of 3 take the rollout history (the last window's rollout is not needed)
    assert abs(float(m["rollout_frac"]) - 2 / 3) < 1e-6
    assert all(np.isfinite(float(v)) for v in m.values())


def test_gt_probability_phases():
    from train.planner import gt_probability

    ph = (10, 20, 5)
    assert float(gt_probability(0, ph)) == 1.0
    assert float(gt_probability(9, ph)) == 1.0
    assert abs(float(gt_probability(20, ph)) - 0.5) < 1e-6
    assert float(gt_probability(30, ph)) == 0.0
    assert float(gt_probability(34, ph)) == 0.0

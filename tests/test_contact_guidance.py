"""Interaction-field contact guidance (issue 25, part 3; humanx_jax/planner/contact.py): the
guidance pass on a real built-in handshake, and the shipped planner's window with it on."""

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax import representation as rep
from humanx_jax import skeleton as S
from humanx_jax.config import Config, DiffusionConfig, load_config, to_dict
from humanx_jax.data import synth
from humanx_jax.planner import contact

L = rep.LAYOUT
H, K = 20, 40


def _handshake_window(seed: int = 3):
    """A built-in handshake's window (h + k frames) whose reactor is moved 0.4 m back along the
    line between the two, from the frame its wrists are closest to the actor's.
    -> (hist (1, h, D), fut (1, k, D)) denormalised features in the window's canonical frame."""
    clip = synth.generate_clip("handshake", seed)
    r, a = clip.reactor.joints, clip.actor.joints
    d = np.linalg.norm(r[:, [20, 21], None] - a[:, None, [20, 21]], axis=-1).min((1, 2))
    n = int(np.clip(np.argmin(d), H, len(r) - K))
    r, a = r[n - H:n + K].copy(), a[n - H:n + K]
    away = r[0, 0, :2] - a[0, 0, :2]
    r[..., :2] += 0.4 * away / np.linalg.norm(away)
    z, _ = rep.canonicalise(jnp.asarray(r)[None], jnp.asarray(a)[None])
    return z[:, :H], z[:, H:]


def _cfg(step: float) -> Config:
    return Config(diffusion=DiffusionConfig(contact_guidance=step))


def _wrist_gap(hist, fut):
    """Closest reactor-wrist to last-observed-actor-wrist distance over the window (m)."""
    r, _ = rep.recover_joints(jnp.concatenate([hist, fut], 1))
    _, a = rep.recover_joints(hist)
    d = jnp.linalg.norm(r[:, H:, [20, 21], None] - a[:, -1, None, None, [20, 21]], axis=-1)
    return float(d.min())


def test_guide_pulls_the_wrists_in_where_the_field_says_contact_and_only_there():
    hist, fut = _handshake_window()
    stats = {"mean": jnp.zeros(rep.FEATURE_DIM), "std": jnp.ones(rep.FEATURE_DIM)}
    ww = np.zeros((6, 6), np.float32)
    ww[4:, 4:] = 1.0                           # the plan predicts wrist-to-wrist contact ...
    on = fut.at[..., L.field].set(jnp.asarray(ww.reshape(-1)))
    off = fut.at[..., L.field].set(0.0)        # ... or none
    def guide(f, hist, stats, cfg):
        return jax.jit(lambda f, hist: contact.guide(f, hist, stats, cfg))(f, hist)

    before = _wrist_gap(hist, on)
    assert before > 0.3
    pulled = guide(on, hist, stats, _cfg(0.05))
    after = _wrist_gap(hist, pulled)
    assert after < 0.5 * before and after < 0.2, (before, after)
    # Only the reactor block moves: the actor features and the predicted field are untouched.
    np.testing.assert_array_equal(np.asarray(pulled[..., L.actor]), np.asarray(on[..., L.actor]))
    np.testing.assert_array_equal(np.asarray(pulled[..., L.field]), np.asarray(on[..., L.field]))
    assert bool(jnp.all(jnp.isfinite(pulled)))
    # No predicted contact, or guidance off: the window is returned as it came.
    np.testing.assert_array_equal(np.asarray(guide(off, hist, stats, _cfg(0.05))), np.asarray(off))
    np.testing.assert_array_equal(np.asarray(contact.guide(on, hist, stats, _cfg(0.0))),
                                  np.asarray(on))
    # The root held (diffusion.contact_root 0): the root velocity features stay as they were,
    # and the arms still reach, if not as far.
    held_cfg = Config(diffusion=DiffusionConfig(contact_guidance=0.05, contact_root=0.0))
    held = guide(on, hist, stats, held_cfg)
    np.testing.assert_array_equal(np.asarray(held[..., L.root_vel]),
                                  np.asarray(on[..., L.root_vel]))
    assert after < _wrist_gap(hist, held) < before - 0.1
    assert np.abs(np.asarray(pulled[..., L.root_vel] - on[..., L.root_vel])).max() > 1e-4
    # Forward kinematics of the guided rotations reaches too (what a tracker follows).
    w = contact.field_weights(on, 0.3)
    _, a = rep.recover_joints(hist)
    target = jnp.broadcast_to(a[:, -1:, jnp.array(S.CONTACT_JOINTS)], (1, K, 6, 3))
    assert (float(contact.contact_loss(pulled, hist, w, target, _cfg(0.05)))
            < 0.25 * float(contact.contact_loss(on, hist, w, target, _cfg(0.05))))


def test_gate_and_config_fields():
    f = jnp.zeros((1, 2, rep.FEATURE_DIM)).at[0, 0, L.field].set(
        jnp.arange(36, dtype=jnp.float32) / 35.0)
    w = np.asarray(contact.field_weights(f, 0.5))
    assert w.shape == (1, 2, 6, 6) and w[0, 1].sum() == 0
    assert w[0, 0, :4].sum() == 0                     # pelvis, head and ankle rows never pull
    assert w[0, 0, 4:].sum() == int((np.arange(24, 36) / 35.0 >= 0.5).sum())
    # Off by default, and a default config's dict (so every hashed checkpoint key) has no trace
    # of the new fields.
    cfg = load_config("default")
    assert cfg.diffusion.contact_guidance == 0
    assert not any(k.startswith("contact") for k in to_dict(cfg)["diffusion"])
    on = load_config("default", ["diffusion.contact_guidance=0.05"])
    assert to_dict(on)["diffusion"]["contact_guidance"] == 0.05
    import pytest

    with pytest.raises(ValueError, match="contact_guidance"):
        load_config("default", ["diffusion.contact_guidance=-1"])
    with pytest.raises(ValueError, match="contact_root"):
        load_config("default", ["diffusion.contact_root=-0.5"])


def test_shipped_planner_window_reaches_the_actor_with_guidance():
    """The shipped planner on a built-in handshake whose reactor waits 1.2 m away, through the
    whole guided chain: with every wrist pair gated in, its planned wrists end nearer the actor's
    observed wrists than without; with none gated in, the plan is the unguided one; and its
    contact guidance is off unless asked for."""
    from eval import sweep
    from humanx_jax.checkpoint import default_planner_path

    planner, params, stats, _ = sweep.load_model(default_planner_path())
    assert planner.cfg.diffusion.contact_guidance == 0
    guided = planner.with_contact_guidance(0.05, gate=-1.0)     # every wrist pair pulls
    never = planner.with_contact_guidance(0.05, gate=2.0)       # none does
    clip = synth.generate_clip("handshake", 3)
    a = clip.actor.joints
    d = np.linalg.norm(clip.reactor.joints[:, [20, 21], None] - a[:, None, [20, 21]],
                       axis=-1).min((1, 2))
    n = int(np.clip(np.argmin(d), H, len(a) - K))
    actor = a[n - H:n][None]
    reactor = sweep.warmup_poses(a[None, n - H:n], 1.2)[:, None].repeat(H, 1)
    text = sweep.prompt_embeddings(planner, [clip.text[0]], sweep.prompt_texts(planner,
                                                                               [clip.text[0]]))
    args = (params, stats, jnp.asarray(reactor), jnp.asarray(actor, jnp.float32),
            jnp.asarray(text), jnp.ones((1,)), jax.random.PRNGKey(0))
    gaps, plans = [], []
    for p in (planner, guided, never):
        out = jax.jit(p.sample_window)(*args)
        r = np.asarray(out["reactor"][0])
        assert np.isfinite(r).all() and r.shape == (K, 22, 3)
        plans.append(r)
        gaps.append(np.linalg.norm(r[:, [20, 21], None] - actor[0, -1, None, [20, 21]],
                                   axis=-1).min())
    assert gaps[1] < gaps[0] - 0.1, gaps
    np.testing.assert_allclose(plans[2], plans[0], atol=1e-5)


def test_distilled_sampler_guides_its_last_call():
    """A one-step student's only call is its last: guidance applies there (tiny preset, random
    weights, every wrist pair gated in), and the guided window differs from the plain one only
    in the reactor block. With the untrained network's all-zero output (no rotation to
    differentiate) the window passes unguided instead of as NaN."""
    from humanx_jax.planner.model import Planner

    planner = Planner(load_config("tiny", ["diffusion.sampler=distilled",
                                           "diffusion.student_steps=1"]))
    zero = planner.init(jax.random.PRNGKey(0))
    params = jax.tree_util.tree_map(
        lambda x: x + 0.05 * jax.random.normal(jax.random.PRNGKey(1), x.shape), zero)
    stats = {"mean": jnp.zeros(rep.FEATURE_DIM), "std": jnp.ones(rep.FEATURE_DIM)}
    hist, _ = _handshake_window()
    hist = hist[:, -planner.h:]
    text, has = jnp.ones((1, 384)), jnp.ones((1,))
    guided_planner = planner.with_contact_guidance(0.05, gate=-1.0)

    def both(p):
        return [np.asarray(pl.sample_normalised(p, hist, text, has, jax.random.PRNGKey(1),
                                                stats=stats)) for pl in (planner, guided_planner)]

    plain, guided = both(params)
    diff = np.abs(guided - plain)
    assert np.isfinite(guided).all() and diff[..., L.reactor].max() > 1e-3
    assert diff[..., L.actor].max() == 0 and diff[..., L.field].max() == 0
    plain, guided = both(zero)
    np.testing.assert_array_equal(guided, plain)


def test_react_and_serve_take_the_contact_guidance_flag(tmp_path):
    """``humanx react --contact-guidance STEP`` (and ``serve``, ``eval``): the flag reaches the
    planner the main job loads, and a handshake's reaction changes with it (0 is the shipped,
    unguided one)."""
    from humanx_jax.cli import build_parser, main
    from humanx_jax.motion import Motion, load_npz, save_npz
    from humanx_jax.planner.checkpoint import load_online_planner

    online, _ = load_online_planner(contact_guidance=0.08)
    assert online.planner.cfg.diffusion.contact_guidance == 0.08
    assert load_online_planner()[0].planner.cfg.diffusion.contact_guidance == 0
    for cmd in (["serve"], ["eval"]):
        assert build_parser().parse_args(cmd + ["--contact-guidance", "0.08"]).contact_guidance \
            == 0.08
    # --contact-root: the root held (0) or a share of the step; with it the loaders get a dict
    from humanx_jax.config import contact_setting

    def setting(*flags):
        return contact_setting(build_parser().parse_args(["serve", *flags]))

    assert setting() is None and setting("--contact-guidance", "0.08") == 0.08
    assert setting("--contact-root", "0") == {"root": 0.0}
    both = setting("--contact-guidance", "0.08", "--contact-root", "0")
    assert both == {"guidance": 0.08, "root": 0.0}
    all3 = setting("--contact-guidance", "0.08", "--contact-root", "0", "--contact-iters", "20")
    d = load_online_planner(contact_guidance=all3)[0].planner.cfg.diffusion
    assert (d.contact_guidance, d.contact_root, d.contact_iters) == (0.08, 0.0, 20)
    clip = synth.generate_clip("handshake", 3)
    actor = tmp_path / "actor.npz"
    save_npz(actor, Motion(clip.actor.joints[:70], name="actor"))
    wrists = []
    for step in ("0", "0.08"):
        out = tmp_path / f"r{step}.npz"
        assert main(["react", "--actor", str(actor), "--out", str(out), "--no-physics",
                     "--text", clip.text[0], "--contact-guidance", step]) == 0
        r = load_npz(out).reactor.joints
        assert np.isfinite(r).all() and r.shape == (70, 22, 3)
        wrists.append(r[:, [20, 21]])
    assert np.abs(wrists[1] - wrists[0]).max() > 1e-3

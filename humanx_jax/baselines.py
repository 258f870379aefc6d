"""The results table's baselines, built from the planner's own pieces (issue 5).

Both predict the **reactor alone**, window by window, on the same reactor-centric windows as the
planner (h history frames, k future frames, :mod:`humanx_jax.representation`), with the same text
embeddings, and plug into the same online sweep (``eval.sweep.batched_react``) through the
planner's interface: ``h``, ``k``, ``cfg`` and ``sample_window(params, stats, reactor_hist,
actor_hist, text, has_text, rng)``.

**Token layout.** Each frame is a ``COND_DIM = 407`` vector: the reactor features x (263) and the
actor features y (144) of the representation, without the interaction field I. The h history
tokens carry both people (the actor's observed history is the condition); the k future tokens
carry the reactor only -- their actor slots are zero on the way into the network and on the way
out (the actor's future is neither given nor predicted). Statistics are the planner's 443-feature
statistics (the first 407 entries are used).

* :class:`CAMDMStyle` -- CAMDM (Chen et al. 2024) adapted as the paper did: a conditional
  auto-regressive motion diffusion model over the reactor, with the actor as a condition.
  The project's DiT denoiser (:class:`humanx_jax.planner.denoiser.Denoiser`) and DDPM
  (:mod:`humanx_jax.planner.diffusion`: same schedule, same classifier-free guidance, same fused
  sampler) over the layout above. Trained with L_simple on the reactor plus the reactor's foot and
  prefix terms (:func:`camdm_loss`): no interaction field, no actor prediction, no L_inter.
* :class:`InterFormerStyle` -- InterFormer (Chopin et al. 2023) as a deterministic transformer
  regressor: the same transformer body with the future tokens fed as zeros and the diffusion step
  fixed at 0, so it maps (actor history, reactor history, text) to the next k reactor frames in
  one pass; MSE training (:func:`regression_loss`), no noise, no guidance. (InterFormer's
  separate spatial attention is not reproduced: attention here is over frames, as in the planner.)

Reactor recovery: the predicted reactor features are denormalised, padded with zeros for the
actor and field slots (which ``representation.recover`` does not read for the reactor) and
recovered after the canonicalised history, exactly as the planner recovers its windows.

Everything is pure and jit-compiled once per batch size (``sample_window_jit`` has the model as a
static argument; models hash by identity).
"""

from __future__ import annotations

import dataclasses
from functools import cached_property, partial
from typing import ClassVar

import jax
import jax.numpy as jnp

from humanx_jax import representation as rep
from humanx_jax import rotations as R
from humanx_jax.config import Config, RepresentationConfig
from humanx_jax.planner import diffusion
from humanx_jax.planner.denoiser import Denoiser, init_denoiser
from humanx_jax.planner.model import HIST_CLIP, normalise
from humanx_jax.skeleton import FOOT_JOINTS, FPS, NUM_JOINTS

L = rep.LAYOUT
X_DIM = rep.REACTOR_DIM                      # 263 reactor features
COND_DIM = rep.REACTOR_DIM + rep.ACTOR_DIM   # 407: reactor x + actor y (no interaction field)
KINDS = ("camdm", "interformer")


def reactor_slots(z):
    """Zero the actor slots of future tokens. z: (..., COND_DIM) -> (..., COND_DIM)."""
    return jnp.concatenate([z[..., :X_DIM], jnp.zeros_like(z[..., X_DIM:])], axis=-1)


def full_features(x):
    """Reactor features padded to the representation's size. x: (..., 263) -> (..., 443), the
    actor and field slots zero (``representation.recover`` ignores them for the reactor)."""
    pad = jnp.zeros((*x.shape[:-1], rep.FEATURE_DIM - X_DIM), x.dtype)
    return jnp.concatenate([x, pad], axis=-1)


# ----------------------------------------------------------------------------- losses


def reactor_foot_loss(pred, target):
    """Squared foot-joint speed (m/s) of the reactor where the ground truth is in contact.

    pred, target: (B, k, >=263) denormalised reactor features. -> scalar. (The planner's
    ``losses.foot_loss`` without the actor term.)
    """
    fidx = jnp.array(FOOT_JOINTS)
    v = pred[..., L.local_vel].reshape(*pred.shape[:-1], NUM_JOINTS, 3)[..., fidx, :] * FPS
    contact = target[..., L.foot_contact]
    return jnp.mean(jnp.sum((v * contact[..., None]) ** 2, -1))


def reactor_prefix_loss(history, pred, rcfg: RepresentationConfig):
    """Continuity of the reactor at the history/prediction junction (squared m per frame).

    history: (B, h, 443) denormalised history features; pred: (B, k, >=263) denormalised reactor
    features. The displacement of every reactor joint from the last history frame to the first
    predicted frame must equal the predicted velocity of that frame. -> scalar. (The planner's
    ``losses.prefix_loss`` without the actor term.)
    """
    h = history.shape[1]
    z = jnp.concatenate([history[..., :X_DIM], pred[..., :X_DIM]], axis=1)
    z = full_features(z)
    r, _ = rep.recover_joints(z, cfg=rcfg)
    _, yaw = rep.recover_root(z, cfg=rcfg)
    psi = yaw[:, h - 1] if rcfg.canonical else jnp.zeros_like(yaw[:, h - 1])
    disp = R.rotate_z(r[:, h] - r[:, h - 1], -psi[:, None])
    vel = pred[:, 0, L.local_vel].reshape(-1, NUM_JOINTS, 3)
    return jnp.mean(jnp.sum((disp - vel) ** 2, -1))


def camdm_loss(pred_n, target_n, history_n, stats, cfg: Config):
    """CAMDM-style objective: L_simple + foot * L_foot + prefix * L_prefix, reactor only.

    pred_n, target_n: (B, k, 263) normalised reactor features; history_n: (B, h, 443) normalised
    history (unclipped); stats: {"mean", "std"} (443,). Weights from ``cfg.loss`` (``inter`` is
    not used: the baseline has no interaction term). Returns (total, {"simple", "foot",
    "prefix"}).
    """
    simple = jnp.mean((pred_n - target_n) ** 2)
    mean, std = stats["mean"][:X_DIM], stats["std"][:X_DIM]
    pred = pred_n * std + mean
    target = target_n * std + mean
    history = history_n * stats["std"] + stats["mean"]
    terms = {"simple": simple, "foot": reactor_foot_loss(pred, target),
             "prefix": reactor_prefix_loss(history, pred, cfg.representation)}
    total = simple + cfg.loss.foot * terms["foot"] + cfg.loss.prefix * terms["prefix"]
    return total, terms


def regression_loss(pred_n, target_n):
    """InterFormer-style objective: MSE of normalised reactor features. (B, k, 263) each.
    Returns (total, {"simple"})."""
    simple = jnp.mean((pred_n - target_n) ** 2)
    return simple, {"simple": simple}


# ----------------------------------------------------------------------------- models


@dataclasses.dataclass(frozen=True, eq=False)
class _ReactorModel:
    """Shared pieces: the transformer over COND_DIM tokens, featurisation and recovery."""

    cfg: Config
    kind: ClassVar[str] = ""

    def __post_init__(self):
        _ = self.module  # build statics outside any trace

    @property
    def h(self) -> int:
        return self.cfg.representation.history

    @property
    def k(self) -> int:
        return self.cfg.representation.future

    @cached_property
    def module(self) -> Denoiser:
        return Denoiser(self.cfg.denoiser, COND_DIM, self.h, self.k)

    def init(self, rng):
        """Initial parameters (a pytree); one jit-compiled init."""
        return jax.jit(lambda key: init_denoiser(self.module, key, self.cfg.denoiser.text_dim))(rng)

    def featurise(self, reactor, actor, reactor_rot=None):
        """As :meth:`Planner.featurise`: reactor, actor (B, T, 22, 3) -> (z (B, T, 443),
        transform)."""
        return rep.canonicalise(reactor, actor, reactor_rot, self.cfg.representation)

    @staticmethod
    def history_tokens(z_hist_n):
        """(B, h, 443) normalised history features -> (B, h, COND_DIM) clipped tokens."""
        return jnp.clip(z_hist_n[..., :COND_DIM], -HIST_CLIP, HIST_CLIP)

    def predict_normalised(self, params, hist_tokens, text, has_text, rng, guidance=None):
        """(B, h, COND_DIM) history tokens -> (B, k, 263) normalised reactor features."""
        raise NotImplementedError

    def sample_window(self, params, stats, reactor_hist, actor_hist, text, has_text, rng,
                      reactor_rot_hist=None, guidance=None):
        """Predict the reactor's next k frames (the planner's interface, reactor only).

        reactor_hist, actor_hist: (B, h, 22, 3) world joints of the last h frames;
        reactor_rot_hist: optional (B, h, 22, 4); text: (B, E); has_text: (B,) 1/0; rng: key.
        Returns dict(reactor (B, k, 22, 3), reactor_rot (B, k, 22, 4)) in world coordinates and
        z (B, h+k, 443): the history features followed by the predicted reactor features (actor and
        field slots of the future zero). There is no predicted actor.
        """
        z_hist, transform = self.featurise(reactor_hist, actor_hist, reactor_rot_hist)
        tokens = self.history_tokens(normalise(z_hist, stats))
        fut_n = self.predict_normalised(params, tokens, text, has_text, rng, guidance)
        fut = fut_n * stats["std"][:X_DIM] + stats["mean"][:X_DIM]
        z_full = jnp.concatenate([z_hist, full_features(fut)], axis=1)
        r, _, q = rep.recover(z_full, transform, cfg=self.cfg.representation)
        return {"reactor": r[:, self.h:], "reactor_rot": q[:, self.h:], "z": z_full}

    @partial(jax.jit, static_argnums=0)
    def sample_window_jit(self, params, stats, reactor_hist, actor_hist, text, has_text, rng):
        return self.sample_window(params, stats, reactor_hist, actor_hist, text, has_text, rng)


@dataclasses.dataclass(frozen=True, eq=False)
class CAMDMStyle(_ReactorModel):
    """Auto-regressive diffusion of the reactor alone, conditioned on both people's history."""

    kind: ClassVar[str] = "camdm"

    def __post_init__(self):
        _ = self.module, self.schedule

    @cached_property
    def schedule(self) -> diffusion.Schedule:
        return diffusion.make_schedule(self.cfg.diffusion.steps, self.cfg.diffusion.beta_schedule)

    def apply(self, params, z_t, history, t, text, text_mask):
        """Denoiser forward over the baseline layout.

        z_t: (B, k, COND_DIM) noisy future (only the reactor slots are read); history:
        (B, h, COND_DIM); t: (B,) int; text: (B, E); text_mask: (B,). Returns (B, k, COND_DIM)
        predicted clean future with zero actor slots.
        """
        out = self.module.apply({"params": params}, reactor_slots(z_t), history, t, text,
                                text_mask)
        return reactor_slots(out)

    def predict_normalised(self, params, hist_tokens, text, has_text, rng, guidance=None):
        g = self.cfg.diffusion.guidance if guidance is None else guidance
        z = diffusion.sample(self.apply, params, self.schedule, hist_tokens, text, has_text, rng,
                             self.k, g, self.cfg.diffusion.unroll)
        return z[..., :X_DIM]


@dataclasses.dataclass(frozen=True, eq=False)
class InterFormerStyle(_ReactorModel):
    """Deterministic transformer regressor: (actor + reactor history, text) -> next k reactor
    frames."""

    kind: ClassVar[str] = "interformer"

    def apply(self, params, history, text, text_mask):
        """history: (B, h, COND_DIM); text: (B, E); text_mask: (B,) -> (B, k, 263)."""
        b = history.shape[0]
        queries = jnp.zeros((b, self.k, COND_DIM), jnp.float32)
        out = self.module.apply({"params": params}, queries, history,
                                jnp.zeros((b,), jnp.int32), text, text_mask)
        return out[..., :X_DIM]

    def predict_normalised(self, params, hist_tokens, text, has_text, rng, guidance=None):
        del rng, guidance  # deterministic, no classifier-free guidance
        return self.apply(params, hist_tokens, text, has_text)


def make_model(cfg: Config) -> _ReactorModel:
    """The baseline of ``cfg.baseline.kind`` (camdm | interformer)."""
    kind = cfg.baseline.kind
    if kind == "camdm":
        return CAMDMStyle(cfg)
    if kind == "interformer":
        return InterFormerStyle(cfg)
    raise ValueError(f"baseline.kind {kind!r} is not a baseline (one of {list(KINDS)}); the "
                     "planner trains with `humanx train planner`")


def load_baseline(directory, step=None, use_ema: bool = True):
    """(model, params, stats, meta) from a baseline checkpoint folder."""
    from humanx_jax import checkpoint as ckpt
    from humanx_jax.config import from_dict

    meta = ckpt.read_meta(directory, step)
    if meta.get("kind") not in KINDS:
        raise ckpt.CheckpointError(f"{directory}: not a baseline checkpoint (kind="
                                   f"{meta.get('kind')})")
    if meta.get("cond_dim") != COND_DIM or meta.get("feature_dim") != rep.FEATURE_DIM:
        raise ckpt.CheckpointError(f"{directory}: feature sizes {meta.get('cond_dim')}/"
                                   f"{meta.get('feature_dim')} do not match this code's "
                                   f"{COND_DIM}/{rep.FEATURE_DIM}")
    model = make_model(from_dict(meta["config"]))
    state, meta, _ = ckpt.restore(directory, step=step)
    params = state["ema"] if use_ema else state["params"]
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
    stats = {key: jnp.asarray(v, jnp.float32) for key, v in state["stats"].items()}
    return model, params, stats, meta

"""The planner as one object of static pieces: denoiser module, diffusion schedule, feature layout.

``Planner.sample_window`` is Algorithm 1's inner step for a batch: canonicalise the interaction
history, run the guided reverse chain, recover both people's next k frames in world
coordinates. Everything is pure and jit-compiled once per batch size.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property, partial

import jax
import jax.numpy as jnp

from humanx_jax import representation as rep
from humanx_jax.config import Config
from humanx_jax.planner import diffusion
from humanx_jax.planner.denoiser import Denoiser, init_denoiser


HIST_CLIP = 10.0  # normalised history features are clipped to +-HIST_CLIP (robust to bad rollouts)


def normalise(z, stats):
    """z: (..., D); stats: {"mean": (D,), "std": (D,)}."""
    return (z - stats["mean"]) / stats["std"]


def denormalise(z, stats):
    return z * stats["std"] + stats["mean"]


@dataclasses.dataclass(frozen=True, eq=False)
class Planner:
    cfg: Config

    def __post_init__(self):
        # Build the static pieces now, outside any jit trace (a cached value created while
        # tracing would leak a tracer).
        _ = self.module, self.schedule

    @property
    def h(self) -> int:
        return self.cfg.representation.history

    @property
    def k(self) -> int:
        return self.cfg.representation.future

    @cached_property
    def module(self) -> Denoiser:
        return Denoiser(self.cfg.denoiser, rep.FEATURE_DIM, self.h, self.k)

    @cached_property
    def schedule(self) -> diffusion.Schedule:
        return diffusion.make_schedule(self.cfg.diffusion.steps, self.cfg.diffusion.beta_schedule)

    def init(self, rng):
        return init_denoiser(self.module, rng, self.cfg.denoiser.text_dim)

    def apply(self, params, z_t, history, t, text, text_mask):
        """Denoiser forward. Shapes as :class:`Denoiser`."""
        return self.module.apply({"params": params}, z_t, history, t, text, text_mask)

    def featurise(self, reactor, actor, reactor_rot=None):
        """Canonicalised features of windows. reactor, actor: (B, T, 22, 3); reactor_rot:
        (B, T, 22, 4) or None (derived from positions). Returns (z (B, T, D), transform) with
        transform = rep.Transform(origin_xy (B, 2), yaw (B,))."""
        return rep.canonicalise(reactor, actor, reactor_rot, self.cfg.representation)

    def sample_normalised(self, params, history_n, text, has_text, rng, guidance=None):
        """Guided reverse chain. history_n: (B, h, D) normalised -> (B, k, D) normalised."""
        g = self.cfg.diffusion.guidance if guidance is None else guidance
        return diffusion.sample(self.apply, params, self.schedule, history_n, text, has_text, rng,
                                self.k, g, self.cfg.diffusion.unroll)

    def sample_window(self, params, stats, reactor_hist, actor_hist, text, has_text, rng,
                      reactor_rot_hist=None, guidance=None):
        """Plan the next k frames of both people.

        reactor_hist, actor_hist: (B, h, 22, 3) world joints of the last h frames;
        reactor_rot_hist: optional (B, h, 22, 4); text: (B, E) embeddings; has_text: (B,).
        Returns dict with reactor (B, k, 22, 3), actor (B, k, 22, 3), reactor_rot (B, k, 22, 4),
        all in world coordinates, and z (B, h+k, D) the denormalised full window features.
        """
        z_hist, transform = self.featurise(reactor_hist, actor_hist, reactor_rot_hist)
        hist_n = jnp.clip(normalise(z_hist, stats), -HIST_CLIP, HIST_CLIP)
        fut_n = self.sample_normalised(params, hist_n, text, has_text, rng, guidance)
        z_full = jnp.concatenate([z_hist, denormalise(fut_n, stats)], axis=1)
        r, a, q = rep.recover(z_full, transform, cfg=self.cfg.representation)
        return {"reactor": r[:, self.h:], "actor": a[:, self.h:], "reactor_rot": q[:, self.h:],
                "z": z_full}

    @partial(jax.jit, static_argnums=0)
    def sample_window_jit(self, params, stats, reactor_hist, actor_hist, text, has_text, rng):
        return self.sample_window(params, stats, reactor_hist, actor_hist, text, has_text, rng)

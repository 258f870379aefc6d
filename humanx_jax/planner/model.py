"""The planner as one object of static pieces: denoiser module, diffusion schedule, feature layout.

``Planner.sample_window`` is Algorithm 1's inner step for a batch: canonicalise the interaction
history, run the guided reverse chain, recover both people's next k frames in world
coordinates. Everything is pure and jit-compiled once per batch size. The config's
``diffusion.sampler`` chooses the chain (the guided T-step DDPM one, or a distilled student's
few steps), so every user of a loaded planner (online planner, react, serve, the interaction
step, sweeps) samples the way its checkpoint's config says.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property, partial

import jax
import jax.numpy as jnp

from humanx_jax import representation as rep
from humanx_jax.config import Config
from humanx_jax.planner import contact, diffusion, distill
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

    @property
    def sampler_name(self) -> str:
        """``ddpm-T`` (guided chain, each call a 2B batch) or ``distilled-N`` (batch B)."""
        d = self.cfg.diffusion
        return f"distilled-{d.student_steps}" if d.sampler == "distilled" else f"ddpm-{d.steps}"

    @property
    def network_calls(self) -> int:
        """Sequential denoiser evaluations per window (see :attr:`sampler_name`)."""
        d = self.cfg.diffusion
        return d.student_steps if d.sampler == "distilled" else d.steps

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

    def sample_normalised(self, params, history_n, text, has_text, rng, guidance=None,
                          stats=None):
        """Guided reverse chain. history_n: (B, h, D) normalised -> (B, k, D) normalised.

        ``diffusion.sampler`` picks the chain: ``ddpm``, the T-step guided DDPM chain, or
        ``distilled``, a distilled student's ``diffusion.student_steps`` network calls with the
        guidance folded in (``planner.distill``; ``guidance`` may only repeat the folded w).
        With ``diffusion.contact_guidance`` > 0 the predictions of the chain's last
        ``diffusion.contact_steps`` noise levels go through ``planner.contact.guide`` (it needs
        ``stats``, the feature normalisation)."""
        d = self.cfg.diffusion
        refine = None
        if d.contact_guidance > 0:
            if stats is None:
                raise ValueError("contact guidance needs the feature stats")
            refine = partial(self._contact, history_n=history_n, stats=stats)
        if d.sampler == "distilled":
            distill.folded_guidance(d.guidance, guidance)
            return distill.sample_ddim(self.apply, params, self.schedule, history_n, text,
                                       has_text, rng, self.k, d.student_steps, d.unroll, refine)
        g = self.cfg.diffusion.guidance if guidance is None else guidance
        return diffusion.sample(self.apply, params, self.schedule, history_n, text, has_text, rng,
                                self.k, g, self.cfg.diffusion.unroll, refine)

    def _contact(self, x0, t, history_n, stats):
        """Contact guidance on the predictions of the last ``diffusion.contact_steps`` levels
        (network calls, for a distilled sampler: its last call is always guided)."""
        return jax.lax.cond(t < self.cfg.diffusion.contact_steps,
                            lambda x: contact.guide(x, history_n, stats, self.cfg),
                            lambda x: x, x0)

    def with_contact_guidance(self, step: float, **fields) -> "Planner":
        """This planner with contact guidance of step size ``step`` (0: off); ``fields``:
        other ``diffusion.contact_*`` settings (``iters``, ``gate``, ``steps``, ``root``)."""
        extra = {f"contact_{k}": v for k, v in fields.items()}
        diff = dataclasses.replace(self.cfg.diffusion, contact_guidance=float(step), **extra)
        return Planner(dataclasses.replace(self.cfg, diffusion=diff))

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
        fut_n = self.sample_normalised(params, hist_n, text, has_text, rng, guidance, stats)
        z_full = jnp.concatenate([z_hist, denormalise(fut_n, stats)], axis=1)
        r, a, q = rep.recover(z_full, transform, cfg=self.cfg.representation)
        return {"reactor": r[:, self.h:], "actor": a[:, self.h:], "reactor_rot": q[:, self.h:],
                "z": z_full}

    @partial(jax.jit, static_argnums=0)
    def sample_window_jit(self, params, stats, reactor_hist, actor_hist, text, has_text, rng):
        return self.sample_window(params, stats, reactor_hist, actor_hist, text, has_text, rng)

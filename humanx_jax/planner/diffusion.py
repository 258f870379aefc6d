"""DDPM with few steps (T=8 by default) for an x0-predicting denoiser, and the fused sampler.

The sampler runs the whole reverse chain inside one ``lax.fori_loop``; classifier-free guidance
evaluates the conditional and unconditional branches as one batch of 2B:
``x0 = G(., empty) + w * (G(., c) - G(., empty))``.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp


class Schedule(NamedTuple):
    """Per-step constants, each (T,) float32. Index t = 0 is the least noisy step."""

    betas: jax.Array
    alphas_cumprod: jax.Array
    alphas_cumprod_prev: jax.Array
    post_coef_x0: jax.Array
    post_coef_zt: jax.Array
    post_var: jax.Array


def make_schedule(steps: int, kind: str = "cosine") -> Schedule:
    """Noise schedule for ``steps`` diffusion steps (``cosine`` as Nichol & Dhariwal, or
    ``linear``)."""
    if steps < 1:
        raise ValueError(f"diffusion steps must be >= 1, got {steps}")
    if kind == "cosine":
        s = 0.008

        def f(u):
            return math.cos((u / steps + s) / (1 + s) * math.pi / 2) ** 2

        betas = [min(1 - f(i + 1) / f(i), 0.999) for i in range(steps)]
    elif kind == "linear":
        scale = 1000.0 / steps
        lo, hi = scale * 1e-4, scale * 0.02
        betas = [lo + (hi - lo) * i / max(steps - 1, 1) for i in range(steps)]
    else:
        raise ValueError(f"unknown beta schedule {kind!r}; use cosine or linear")
    betas = jnp.asarray(betas, jnp.float32)
    ac = jnp.cumprod(1.0 - betas)
    ac_prev = jnp.concatenate([jnp.ones((1,), jnp.float32), ac[:-1]])
    post_var = betas * (1.0 - ac_prev) / (1.0 - ac)
    coef_x0 = betas * jnp.sqrt(ac_prev) / (1.0 - ac)
    coef_zt = (1.0 - ac_prev) * jnp.sqrt(1.0 - betas) / (1.0 - ac)
    return Schedule(betas, ac, ac_prev, coef_x0, coef_zt, post_var)


def q_sample(sched: Schedule, z0, t, noise):
    """Forward diffusion. z0, noise: (B, ...); t: (B,) int -> z_t (B, ...)."""
    shape = (-1,) + (1,) * (z0.ndim - 1)
    a = sched.alphas_cumprod[t].reshape(shape)
    return jnp.sqrt(a) * z0 + jnp.sqrt(1.0 - a) * noise


# apply(params, z_t, history, t, text, text_mask) -> z0_hat
DenoiseFn = Callable[..., jax.Array]


def guided_x0(apply: DenoiseFn, params, z_t, history, t, text, has_text, guidance):
    """Classifier-free guided prediction, both branches in one batch.

    z_t: (B, k, D); history: (B, h, D); t: (B,) int; text: (B, E); has_text: (B,) 1/0 whether a
    prompt is given (0: both branches are unconditional, so guidance has no effect).
    """
    b = z_t.shape[0]
    mask = jnp.concatenate([has_text.astype(jnp.float32), jnp.zeros((b,), jnp.float32)])
    out = apply(params, jnp.concatenate([z_t, z_t]), jnp.concatenate([history, history]),
                jnp.concatenate([t, t]), jnp.concatenate([text, text]), mask)
    cond, uncond = out[:b], out[b:]
    return uncond + guidance * (cond - uncond)


def sample(apply: DenoiseFn, params, sched: Schedule, history, text, has_text, rng,
           future: int, guidance: float = 5.0, unroll: bool = False, refine=None):
    """Full reverse chain from pure noise to a clean window.

    history: (B, h, D) normalised clean history; text: (B, E); has_text: (B,); refine: optional
    ``(x0 (B, future, D), t) -> x0`` applied to every guided prediction of step t (int32 scalar;
    0 is the last step) before it is used (the planner's contact guidance, ``planner.contact``).
    Returns z0 (B, future, D). Pure and jit-able (``future`` and ``unroll`` must be static);
    ``unroll`` lays the T steps out flat, which lets XLA schedule across steps (faster at small
    batch on a GPU, longer to compile).
    """
    b, _, d = history.shape
    steps = sched.betas.shape[0]
    rng, k0 = jax.random.split(rng)
    z = jax.random.normal(k0, (b, future, d), jnp.float32)

    def body(i, carry):
        z, rng = carry
        t = steps - 1 - i
        tt = jnp.full((b,), t, jnp.int32)
        x0 = guided_x0(apply, params, z, history, tt, text, has_text, guidance)
        if refine is not None:
            x0 = refine(x0, t)
        mean = sched.post_coef_x0[t] * x0 + sched.post_coef_zt[t] * z
        rng, kn = jax.random.split(rng)
        noise = jax.random.normal(kn, z.shape, z.dtype)
        z = jnp.where(t > 0, mean + jnp.sqrt(sched.post_var[t]) * noise, x0)
        return z, rng

    z, _ = jax.lax.fori_loop(0, steps, body, (z, rng), unroll=steps if unroll else 1)
    return z

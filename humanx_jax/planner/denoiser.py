"""The DiT-style denoiser G(z_t^i, z^{i-1}, t, c) -> z_0^i (predicts the clean window, not noise).

Tokens are frames: the h clean history frames and the k noisy future frames are projected to the
hidden size, get a learned position embedding and a learned "history / future" type embedding, and
run through transformer blocks with adaLN-Zero modulation by the condition vector
(diffusion-step embedding + projected text embedding). The k future tokens are read out.
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from humanx_jax.config import DenoiserConfig


def timestep_embedding(t, dim: int, max_period: float = 10_000.0):
    """Sinusoidal embedding of (possibly fractional) steps. t: (B,) -> (B, dim)."""
    half = dim // 2
    freqs = jnp.exp(-math.log(max_period) * jnp.arange(half, dtype=jnp.float32) / half)
    args = t.astype(jnp.float32)[:, None] * freqs[None]
    return jnp.concatenate([jnp.cos(args), jnp.sin(args)], axis=-1)


def _modulate(x, shift, scale):
    return x * (1.0 + scale[:, None, :]) + shift[:, None, :]


class DiTBlock(nn.Module):
    hidden: int
    heads: int
    mlp_ratio: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, cond):
        """x: (B, L, hidden); cond: (B, hidden) -> (B, L, hidden)."""
        mod = nn.Dense(6 * self.hidden, kernel_init=nn.initializers.zeros, dtype=self.dtype,
                       name="adaLN")(nn.silu(cond))
        s1, sc1, g1, s2, sc2, g2 = jnp.split(mod, 6, axis=-1)
        h = _modulate(nn.LayerNorm(use_scale=False, use_bias=False, dtype=self.dtype)(x), s1, sc1)
        h = nn.MultiHeadDotProductAttention(num_heads=self.heads, dtype=self.dtype,
                                            name="attn")(h, h)
        x = x + g1[:, None, :] * h
        h = _modulate(nn.LayerNorm(use_scale=False, use_bias=False, dtype=self.dtype)(x), s2, sc2)
        h = nn.Dense(int(self.hidden * self.mlp_ratio), dtype=self.dtype, name="mlp_in")(h)
        h = nn.Dense(self.hidden, dtype=self.dtype, name="mlp_out")(nn.gelu(h))
        return x + g2[:, None, :] * h


class Denoiser(nn.Module):
    """G(z_t, history, t, text, text_mask) -> z0_hat.

    Shapes: z_t (B, k, D) noisy future window (normalised features); history (B, h, D) clean
    normalised history; t (B,) int diffusion step in [0, T); text (B, E) text embedding;
    text_mask (B,) 1.0 keeps the text, 0.0 drops it (the unconditional branch of CFG).
    Returns (B, k, D) float32.
    """

    cfg: DenoiserConfig
    feature_dim: int
    history: int
    future: int

    @nn.compact
    def __call__(self, z_t, history, t, text, text_mask):
        cfg = self.cfg
        dtype = jnp.bfloat16 if cfg.dtype == "bfloat16" else jnp.float32
        hidden = cfg.hidden
        length = self.history + self.future
        x = jnp.concatenate([history, z_t], axis=1).astype(dtype)
        x = nn.Dense(hidden, dtype=dtype, name="in_proj")(x)
        pos = self.param("pos_emb", nn.initializers.normal(0.02), (length, hidden))
        kind = self.param("type_emb", nn.initializers.normal(0.02), (2, hidden))
        types = jnp.concatenate([jnp.zeros(self.history, jnp.int32),
                                 jnp.ones(self.future, jnp.int32)])
        x = x + (pos + kind[types]).astype(dtype)[None]

        temb = timestep_embedding(t, hidden)
        temb = nn.Dense(hidden, dtype=dtype, name="t_mlp1")(temb)
        temb = nn.Dense(hidden, dtype=dtype, name="t_mlp2")(nn.silu(temb))
        null = self.param("null_text", nn.initializers.normal(0.02), (hidden,))
        txt = nn.Dense(hidden, dtype=dtype, name="text_proj")(text.astype(dtype))
        m = text_mask.astype(dtype)[:, None]
        txt = m * txt + (1.0 - m) * null.astype(dtype)[None]
        cond = temb + txt

        for i in range(cfg.layers):
            x = DiTBlock(hidden, cfg.heads, cfg.mlp_ratio, dtype, name=f"block{i}")(x, cond)

        mod = nn.Dense(2 * hidden, kernel_init=nn.initializers.zeros, dtype=dtype,
                       name="final_adaLN")(nn.silu(cond))
        shift, scale = jnp.split(mod, 2, axis=-1)
        x = _modulate(nn.LayerNorm(use_scale=False, use_bias=False, dtype=dtype)(x), shift, scale)
        out = nn.Dense(self.feature_dim, kernel_init=nn.initializers.zeros, dtype=dtype,
                       name="out_proj")(x[:, self.history:])
        return out.astype(jnp.float32)


def init_denoiser(model: Denoiser, rng, text_dim: int):
    """Initial parameters (a pytree) for ``model``."""
    b = 1
    z = jnp.zeros((b, model.future, model.feature_dim), jnp.float32)
    hist = jnp.zeros((b, model.history, model.feature_dim), jnp.float32)
    return model.init(rng, z, hist, jnp.zeros((b,), jnp.int32), jnp.zeros((b, text_dim)),
                      jnp.ones((b,)))["params"]


def param_count(params) -> int:
    return int(sum(x.size for x in jax.tree_util.tree_leaves(params)))

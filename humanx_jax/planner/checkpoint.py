"""Loading a planner checkpoint, beside the planner (as ``policy.load_tracker`` is beside the
policy): no training loop, optimiser or data windows are imported.

    planner, params, stats, meta = load_planner(directory)       # the pure pieces
    online, meta = load_online_planner()                          # Algorithm 1, shipped planner
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

from humanx_jax import checkpoint as ckpt
from humanx_jax import representation as rep
from humanx_jax.planner.model import Planner


def load_planner(directory, step=None, use_ema: bool = True,
                 contact_guidance: float | dict | None = None):
    """(planner, params, stats, meta) from a planner checkpoint folder (training or shipped).

    params: the EMA weights when the checkpoint has them and ``use_ema`` (as float32); stats:
    the feature normalisation {"mean", "std"} (FEATURE_DIM,) float32; meta: its metadata.
    contact_guidance: None keeps the checkpoint's ``diffusion.contact_guidance``; a number sets
    it (``planner.contact``; 0 turns it off); a dict sets ``diffusion.contact_*`` fields by their
    short names ({"guidance": 0.08, "root": 0.0}; see ``config.contact_setting``)."""
    from humanx_jax.config import from_dict

    meta = ckpt.read_meta(directory, step)
    if meta.get("kind") != "planner":
        raise ckpt.CheckpointError(
            f"{directory}: not a planner checkpoint (kind={meta.get('kind')})")
    if meta.get("feature_dim") != rep.FEATURE_DIM:
        raise ckpt.CheckpointError(
            f"{directory}: feature size {meta.get('feature_dim')} does not match this code's "
            f"{rep.FEATURE_DIM}")
    cfg = from_dict(meta["config"])
    planner = Planner(cfg)
    if contact_guidance is not None:
        spec = (dict(contact_guidance) if isinstance(contact_guidance, dict)
                else {"guidance": contact_guidance})
        planner = planner.with_contact_guidance(
            spec.pop("guidance", cfg.diffusion.contact_guidance), **spec)
    state, meta, _ = ckpt.restore(directory, step=step)
    params = state["ema"] if use_ema and "ema" in state else state["params"]
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
    stats = {k: jnp.asarray(v, jnp.float32) for k, v in state["stats"].items()}
    return planner, params, stats, meta


def prompt_embedder(planner: Planner):
    """The planner's frozen text encoder: prompt (str or None) -> (E,) embedding
    (``TextEncoder.embed``); checked against the planner's text size."""
    from humanx_jax.text import TextEncoder

    enc = TextEncoder.load(planner.cfg.text.encoder, max_length=planner.cfg.text.max_length)
    if enc.dim != planner.cfg.denoiser.text_dim:
        raise ValueError(f"text encoder dim {enc.dim} != the planner's "
                         f"{planner.cfg.denoiser.text_dim}")
    return enc.embed


def load_online_planner(checkpoint=None, seed: int = 0,
                        contact_guidance: float | dict | None = None):
    """(OnlinePlanner, meta) from a checkpoint folder (default: the shipped planner);
    ``contact_guidance``: as in :func:`load_planner` (None: the checkpoint's)."""
    from humanx_jax.planner.online import OnlinePlanner

    path = Path(checkpoint) if checkpoint else ckpt.default_planner_path()
    planner, params, stats, meta = load_planner(path, contact_guidance=contact_guidance)
    return OnlinePlanner(planner, params, stats, prompt_embedder(planner), seed=seed), meta

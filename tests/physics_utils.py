"""Tiny real planners and random real trackers for the interaction / physics tests.

* :func:`tiny_planner`: a real :class:`Planner` of ``configs/tiny.yaml`` (optionally with a short
  history/future), freshly initialised. Its denoiser's output layer is zero-initialised, so the
  guided sampler's x0 is exactly 0 and every plan is ``denormalise(0) = stats["mean"]``; with
  :func:`standing_stats` that mean is the feature vector of a still standing pair, so every plan
  is "keep standing where you are" -- a hand-computable planner. ``perturb`` adds noise to the
  output layer for plans that move.
* :func:`save_planner`: the same as a planner checkpoint folder (Orbax, ``load_planner`` reads it).
* :func:`random_tracker`: a real Brax PPO network pair with random weights saved with
  ``humanx_jax.policy.save_tracker``; ``zero_policy`` zeroes the policy's last layer, so the
  deterministic action is tanh(0) = 0 and the humanoid's PD controllers hold the reference.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from envs import motion_lib as ML
from envs import tracking as T
from humanx_jax import policy as P
from humanx_jax import skeleton as S
from humanx_jax.config import load_config
from humanx_jax.planner.model import Planner

OPT0 = {"xla_backend_optimization_level": "0"}


def standing_pair(frames: int, gap: float = S.WARMUP_DISTANCE):
    """Reactor standing at the origin facing +X (the humanoid's standing pose, soles on z=0) and
    an actor standing ``gap`` m in front facing it. -> (reactor, actor (frames, 22, 3),
    reactor local rotations (frames, 22, 4))."""
    r = ML.standing_motion(frames)
    a = ML.standing_motion(frames, root_xy=(gap, 0.0), yaw=np.pi)
    return r.joints, a.joints, r.rotations


def standing_stats(planner: Planner) -> dict:
    """Feature statistics whose mean is a still standing pair (std 1)."""
    n = planner.h + planner.k
    r, a, q = standing_pair(n)
    z, _ = planner.featurise(jnp.asarray(r)[None], jnp.asarray(a)[None], jnp.asarray(q)[None])
    mean = jnp.asarray(z[0, 1], jnp.float32)
    return {"mean": mean, "std": jnp.ones_like(mean)}


def tiny_planner(history: int = 4, future: int = 8, seed: int = 0, perturb: float = 0.0):
    """(planner, params, stats) of configs/tiny.yaml with h=history, k=future."""
    cfg = load_config("tiny", [f"representation.history={history}",
                               f"representation.future={future}"])
    planner = Planner(cfg)
    params = planner.init(jax.random.PRNGKey(seed))
    if perturb:
        leaves, tree = jax.tree_util.tree_flatten(params)
        keys = jax.random.split(jax.random.PRNGKey(seed + 1), len(leaves))
        leaves = [x + perturb * jax.random.normal(kk, x.shape, x.dtype)
                  for x, kk in zip(leaves, keys)]
        params = jax.tree_util.tree_unflatten(tree, leaves)
    return planner, params, standing_stats(planner)


def save_planner(directory, planner: Planner, params, stats):
    """Write a planner checkpoint that ``train.planner.load_planner`` reads."""
    from humanx_jax import checkpoint as ckpt
    from humanx_jax import representation as rep
    from humanx_jax.config import to_dict

    meta = {"version": 1, "kind": "planner", "config": to_dict(planner.cfg),
            "feature_dim": rep.FEATURE_DIM, "text_encoder": planner.cfg.text.encoder,
            "text_dim": planner.cfg.denoiser.text_dim}
    state = {"params": params, "ema": params,
             "stats": {k: np.asarray(v) for k, v in stats.items()}}
    return ckpt.save(directory, 0, state, meta, max_to_keep=1)


def tracker_params(hidden=(32, 32), zero_policy: bool = False, seed: int = 0,
                   output_scale: float = 1.0):
    """(networks, params) of a random tracker; the policy's output layer is multiplied by
    ``output_scale`` (0 with ``zero_policy``: a zero policy output)."""
    nets = P.make_networks(T.OBS_SIZE, 63, hidden, hidden)
    params = P.init_params(nets, T.OBS_SIZE, jax.random.PRNGKey(seed))
    scale = 0.0 if zero_policy else float(output_scale)
    if scale != 1.0:
        norm, pol, val = params
        last = sorted(pol["params"])[-1]
        pol = {"params": {**pol["params"], last: jax.tree_util.tree_map(
            lambda x: scale * x, pol["params"][last])}}
        params = (norm, pol, val)
    return nets, params


def random_tracker(directory, hidden=(32, 32), zero_policy: bool = False, seed: int = 0,
                   env: T.EnvConfig = T.EnvConfig()):
    """Save a random tracker checkpoint (real Brax networks, real Orbax). -> its folder."""
    _, params = tracker_params(hidden, zero_policy, seed)
    meta = {"obs_size": T.OBS_SIZE, "action_size": 63, "policy_hidden": list(hidden),
            "value_hidden": list(hidden), "normalize": True, "env": dataclasses.asdict(env),
            "config": {"note": "random tracker for tests"}}
    P.save_tracker(directory, 0, params, meta)
    return directory

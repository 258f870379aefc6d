"""The tracker's policy: Brax PPO networks, a pure deterministic ``act``, and its checkpoints.

The networks are Brax's (``brax.training.agents.ppo.networks.make_ppo_networks``: tanh-squashed
Gaussian policy MLP and a value MLP, observations normalised by Brax's running statistics), so
what ``train/tracker.py`` trains with Brax PPO is what the interaction step runs.

Parameters are the tuple Brax uses, ``(normalizer_params, policy_params, value_params)``.
A tracker checkpoint (training folder or shipped export) is a :mod:`humanx_jax.checkpoint` folder
whose ``state`` holds ``{"normalizer": ..., "policy": ..., "value": ...}`` and whose ``meta`` has
``kind="tracker"``, ``obs_size``, ``action_size``, ``policy_hidden``, ``value_hidden``,
``env`` (the ``envs.tracking.EnvConfig`` fields it was trained with) and ``config``.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks

from humanx_jax import checkpoint as ckpt


def make_networks(obs_size: int, action_size: int, policy_hidden=(512, 256, 128),
                  value_hidden=(512, 256, 128), normalize: bool = True,
                  distribution: str = "tanh_normal", init_noise_std: float = 1.0):
    """Brax PPO networks for the tracker. -> ``ppo_networks.PPONetworks``.

    distribution: ``tanh_normal`` (Brax's default: the network outputs mean and std) or
    ``normal`` (a learned per-action std starting at ``init_noise_std``, as PHC's small fixed
    std; the env clips actions to [-1, 1])."""
    pre = running_statistics.normalize if normalize else (lambda x, _: x)
    return network_factory(policy_hidden, value_hidden, distribution, init_noise_std)(
        obs_size, action_size, preprocess_observations_fn=pre)


def network_factory(policy_hidden, value_hidden, distribution: str = "tanh_normal",
                    init_noise_std: float = 1.0):
    """``network_factory`` argument for ``brax.training.agents.ppo.train``."""
    if distribution not in ("tanh_normal", "normal"):
        raise ValueError(f"tracker distribution {distribution!r}: expected tanh_normal or normal")
    # "normal": the mean head starts at zero, so the initial policy's mean action is 0 -- PD on
    # the reference's own targets, the controller the residual policy refines -- and exploration
    # is the learned std alone (Brax's default init gives random means of O(1) per action).
    extra = (dict(mean_kernel_init_fn=lambda: jax.nn.initializers.zeros)
             if distribution == "normal" else {})
    return functools.partial(ppo_networks.make_ppo_networks,
                             policy_hidden_layer_sizes=tuple(policy_hidden),
                             value_hidden_layer_sizes=tuple(value_hidden),
                             distribution_type=distribution, init_noise_std=float(init_noise_std),
                             **extra)


@dataclasses.dataclass(frozen=True)
class Tracker:
    """A loaded tracker: networks, parameters and what it was trained with."""

    networks: object            # ppo_networks.PPONetworks
    params: tuple               # (normalizer_params, policy_params, value_params)
    meta: dict

    @property
    def env_config(self) -> dict:
        """The env settings it was trained with, less the training-only pelvis assist
        (``root_assist`` reads 0: no tracker runs assisted outside its training)."""
        env = dict(self.meta.get("env", {}))
        if "root_assist" in env:
            env["root_assist"] = 0.0
        return env

    def act(self, params, obs):
        """Deterministic action (the tanh of the Gaussian's mean).

        params: (normalizer, policy, value) as ``self.params``; obs: (..., obs_size) float32.
        -> (..., action_size) in [-1, 1]. Pure; jit/vmap freely.
        """
        return act(self.networks, params, obs)


def act(networks, params, obs):
    """Deterministic policy action. obs: (..., obs_size) -> (..., action_size) in [-1, 1]."""
    normalizer, policy, _ = params
    logits = networks.policy_network.apply(normalizer, policy, obs)
    return networks.parametric_action_distribution.mode(logits)


def init_params(networks, obs_size: int, rng):
    """Fresh (normalizer, policy, value) parameters. rng: a PRNG key."""
    from brax.training.acme import specs

    k1, k2 = jax.random.split(rng)
    norm = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
    return (norm, networks.policy_network.init(k1), networks.value_network.init(k2))


def normalizer_to_dict(norm) -> dict:
    """Brax ``RunningStatisticsState`` as a plain dict of arrays (for Orbax)."""
    return {"mean": norm.mean, "std": norm.std, "summed_variance": norm.summed_variance,
            "count_hi": jnp.asarray(norm.count.hi), "count_lo": jnp.asarray(norm.count.lo)}


def normalizer_from_dict(d: dict, like):
    """Inverse of :func:`normalizer_to_dict`; ``like`` supplies the static fields."""
    count = type(like.count)(hi=jnp.asarray(d["count_hi"], like.count.hi.dtype),
                             lo=jnp.asarray(d["count_lo"], like.count.lo.dtype))
    return like.replace(mean=jnp.asarray(d["mean"]), std=jnp.asarray(d["std"]),
                        summed_variance=jnp.asarray(d["summed_variance"]), count=count)


def save_tracker(directory, step: int, params, meta: dict, max_to_keep: int | None = 1) -> Path:
    """Write params ``(normalizer, policy, value)`` and ``meta`` (kind is set to "tracker")."""
    normalizer, policy, value = params
    state = {"normalizer": normalizer_to_dict(normalizer), "policy": policy, "value": value}
    return ckpt.save(directory, int(step), state, dict(meta, kind="tracker"),
                     max_to_keep=max_to_keep)


def save_with_env(src, dst, **env) -> Path:
    """Copy the tracker checkpoint ``src`` (its newest step) to ``dst`` with its env settings
    changed by ``env`` (``envs.tracking.EnvConfig`` fields that act at run time, e.g.
    ``ctrl_smoothing``); the networks are unchanged and the meta records what changed under
    ``env_changed``. How the shipped tracker got its PD-target smoothing (benchmarks/NOTES.md)."""
    trk = load_tracker(src)
    meta = dict(trk.meta)
    meta["env"] = {**meta.get("env", {}), **env}
    meta["env_changed"] = {**meta.get("env_changed", {}), **env}
    return save_tracker(dst, int(meta.get("env_steps", 0)), trk.params, meta)


def load_tracker(directory, step: int | None = None) -> Tracker:
    """A :class:`Tracker` from a tracker checkpoint folder (training ``policy/`` or shipped)."""
    directory = Path(directory)
    meta = ckpt.read_meta(directory, step)
    if meta.get("kind") != "tracker":
        raise ckpt.CheckpointError(
            f"{directory}: not a tracker checkpoint (kind={meta.get('kind')})")
    nets = make_networks(int(meta["obs_size"]), int(meta["action_size"]), meta["policy_hidden"],
                         meta["value_hidden"], bool(meta.get("normalize", True)),
                         meta.get("distribution", "tanh_normal"),
                         float(meta.get("init_noise_std", 1.0)))
    fresh = init_params(nets, int(meta["obs_size"]), jax.random.PRNGKey(0))
    target = {"normalizer": normalizer_to_dict(fresh[0]), "policy": fresh[1], "value": fresh[2]}
    state, meta, _ = ckpt.restore(directory, target=target, step=step)
    params = (normalizer_from_dict(state["normalizer"], fresh[0]), state["policy"], state["value"])
    return Tracker(nets, params, meta)

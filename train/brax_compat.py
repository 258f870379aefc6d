"""Compatibility between brax 0.14.2 and current JAX (0.10+): the one place for such shims.

Why: brax 0.14.2's training loops (``brax.training.agents.ppo.train``, also apg/sac and
``brax.training.pmap.bcast_local_devices``) place the training state on the local devices with
``jax.device_put_replicated(tree, devices)`` before ``jax.pmap``-ing the training epoch. JAX
removed ``jax.device_put_replicated`` in v0.10.0 (it is now only a deprecation stub that raises
``AttributeError``), so PPO fails at start-up. Every other JAX API that brax 0.14.2's training
code uses still exists in JAX 0.10.2 (checked attribute by attribute); this module shims the one
that is gone, and its sibling ``jax.device_put_sharded`` (same removal, same recipe).

Semantics kept from JAX's own implementation (``jax._src.api.device_put_replicated``): every
leaf ``x`` of shape S becomes an array of shape ``(len(devices),) + S`` made of copies of ``x``
stacked along a new leading axis, sharded over ``devices`` along that axis (one copy per
device, ``NamedSharding(Mesh(devices, (axis,)), P(axis))``) -- the layout ``jax.pmap``
expects for its mapped inputs, and what brax's ``_unpmap`` reads back
(``x.addressable_shards[0].data.squeeze(0)``).

Call :func:`apply` explicitly from training code before calling brax; it is idempotent and
does nothing when JAX still has the functions. Nothing here patches at import time.

The second gap is in brax itself: ``ppo.train`` builds its Adam state inside (``optimizer.init``)
and neither accepts one nor returns it, so a resumed run used to restart Adam from zero moments.
:func:`ppo_optimizer_state` closes it for the duration of one ``ppo.train`` call, through the one
host-level function brax's training loop passes the whole training state through, every epoch:
``_strip_weak_type`` (called on the state before and after each pmapped training epoch).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

# The mesh axis is named like brax's own pmap axis (``_PMAP_AXIS_NAME = 'i'`` in its ppo, sac and
# apg trainers): a pmap output is sharded over a mesh named after the pmap's axis, and jit keys
# its cache on input shardings, so arrays placed here under another name made every later call
# that mixes them with pmap outputs compile again (seen on the CPU: Brax's evaluator recompiled
# at every evaluation and training epochs more than once; the ~63-s evaluations on an H100 stayed
# after this fix, so they have another cause -- benchmarks/NOTES.md).
_REPLICATED_AXIS = "i"
_SHARDED_AXIS = "i"


def _has(name: str) -> bool:
    # jax/__init__ raises AttributeError from its deprecation __getattr__ for removed names.
    try:
        getattr(jax, name)
    except AttributeError:
        return False
    return True


def _check_devices(devices, fn: str) -> list:
    if not isinstance(devices, Sequence) or isinstance(devices, str) or len(devices) == 0:
        raise ValueError(f"train/brax_compat.py: `devices` argument to {fn} must be a "
                         f"non-empty sequence of jax devices, got {devices!r}")
    return list(devices)


def device_put_replicated(x: Any, devices: Sequence[Any]) -> Any:
    """Replicates a pytree onto ``devices`` along a new leading axis (pmap layout).

    x: a pytree of arrays / scalars, each leaf of shape S.
    devices: non-empty sequence of jax devices (e.g. ``jax.local_devices()[:n]``).
    Returns the same pytree with each leaf of shape ``(len(devices),) + S``, slice ``i`` on
    ``devices[i]``.
    """
    devs = _check_devices(devices, "device_put_replicated")
    sharding = NamedSharding(Mesh(np.array(devs), (_REPLICATED_AXIS,)),
                             PartitionSpec(_REPLICATED_AXIS))

    def put(leaf):
        leaf = jnp.asarray(leaf)
        stacked = jnp.broadcast_to(leaf[None], (len(devs),) + leaf.shape)
        return jax.device_put(stacked, sharding)

    return jax.tree_util.tree_map(put, x)


def device_put_sharded(shards: Sequence[Any], devices: Sequence[Any]) -> Any:
    """Stacks a sequence of same-structure pytrees, shard ``i`` placed on ``devices[i]``.

    shards: sequence of pytrees (len == len(devices)) whose matching leaves have equal shape S.
    Returns one pytree with leaves of shape ``(len(devices),) + S``.
    """
    devs = _check_devices(devices, "device_put_sharded")
    if not isinstance(shards, Sequence) or len(shards) != len(devs):
        raise ValueError(f"train/brax_compat.py: device_put_sharded needs one shard per device "
                         f"({len(devs)}), got {type(shards).__name__} of length "
                         f"{len(shards) if isinstance(shards, Sequence) else '?'}")
    sharding = NamedSharding(Mesh(np.array(devs), (_SHARDED_AXIS,)), PartitionSpec(_SHARDED_AXIS))

    def put(*leaves):
        arrs = [jnp.asarray(a) for a in leaves]
        if any(a.shape != arrs[0].shape or a.dtype != arrs[0].dtype for a in arrs):
            raise ValueError("train/brax_compat.py: device_put_sharded shards must have the "
                             f"same shape and dtype, got {[(a.shape, a.dtype) for a in arrs]}")
        return jax.device_put(jnp.stack(arrs), sharding)

    return jax.tree_util.tree_map(put, *shards)


def apply() -> list[str]:
    """Installs the shims on the ``jax`` module where JAX lacks them. Idempotent.

    Returns the names installed by this call ([] when nothing was missing or already applied).
    """
    installed = []
    for name, fn in (("device_put_replicated", device_put_replicated),
                     ("device_put_sharded", device_put_sharded)):
        if not _has(name):
            setattr(jax, name, fn)
            installed.append(name)
    from brax.training import acting

    if not getattr(acting.Evaluator.run_evaluation, "_humanx_one_device", False):
        acting.Evaluator.run_evaluation = _evaluate_on_one_device(acting.Evaluator.run_evaluation)
        installed.append("acting.Evaluator.run_evaluation")
    return installed


def _evaluate_on_one_device(run_evaluation):
    """Brax's ``Evaluator.run_evaluation`` with its inputs on one device, committed.

    Why: the evaluator's first state comes from a plain ``jit(reset)`` (one device) while the
    policy parameters are shard 0 of the pmapped training state (a one-device ``NamedSharding``
    on the pmap's mesh; at the first evaluation, before any epoch, with some leaves still weak-
    typed); the evaluation's output state, the next evaluation's input, takes the parameters'
    sharding, and jit keys its cache on input shardings and weak types -- so every training run
    compiled its evaluation twice (16 s at XLA optimisation level 0 for the H1 tracker on the
    CPU). Both placed on the evaluator's device as ``SingleDeviceSharding``, the parameters'
    weak types dropped (as brax's ``_strip_weak_type`` does before each epoch): every call
    alike, one compile."""
    import functools

    from jax.sharding import SingleDeviceSharding

    @functools.wraps(run_evaluation)
    def wrapped(self, policy_params, *args, **kwargs):
        dev = SingleDeviceSharding(next(iter(
            jax.tree_util.tree_leaves(self._eval_state_to_donate)[0].devices())))
        self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, dev)
        params = jax.tree_util.tree_map(lambda x: jax.device_put(jnp.astype(x, x.dtype), dev),
                                        policy_params)
        return run_evaluation(self, params, *args, **kwargs)

    wrapped._humanx_one_device = True
    return wrapped


class PPOOptimizerState:
    """Handle yielded by :func:`ppo_optimizer_state`.

    ``restored``: whether the starting state went in; ``latest()``: the newest finished epoch's
    optimiser state as host arrays (``jax.tree_util.tree_leaves`` order; the first device's copy),
    or None before the first epoch ends.
    """

    def __init__(self, start):
        self.start = None if start is None else [np.asarray(x) for x in start]
        self.restored = False
        self._latest = None

    def latest(self) -> list[np.ndarray] | None:
        # read between epochs only (in progress_fn / policy_params_fn): the next epoch donates
        # these buffers
        if self._latest is None:
            return None
        return [np.asarray(x.addressable_shards[0].data.squeeze(0))
                for x in jax.tree_util.tree_leaves(self._latest)]

    def _swap_in(self, opt_state):
        """The replicated optimiser state with ``start``'s values, or the given one (and a
        warning) when ``start`` does not fit it (another optimiser or network).

        opt_state: brax's replicated optimiser state, each leaf (n_devices,) + S; ``start``'s
        matching arrays must have shape S and the same dtype."""
        cur = jax.tree_util.tree_leaves(opt_state)
        want = [(tuple(x.shape[1:]), np.dtype(x.dtype)) for x in cur]
        got = [(tuple(x.shape), np.dtype(x.dtype)) for x in self.start]
        if want != got:
            first = next((i for i, (w, g) in enumerate(zip(want, got)) if w != g),
                         min(len(want), len(got)))
            warnings.warn("train/brax_compat.py: the saved PPO optimiser state does not fit this "
                          f"run's ({len(got)} vs {len(want)} arrays; first difference at array "
                          f"{first}); Adam starts from zero moments", stacklevel=3)
            return opt_state
        new = [jax.device_put(np.broadcast_to(v[None], c.shape), c.sharding)
               for v, c in zip(self.start, cur)]
        self.restored = True
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(opt_state), new)


@contextlib.contextmanager
def ppo_optimizer_state(start: Sequence[Any] | None = None) -> Iterator[PPOOptimizerState]:
    """Inside: ``brax.training.agents.ppo.train`` starts from the optimiser state ``start`` and
    the yielded :class:`PPOOptimizerState` sees each epoch's state.

    start: None (brax's own fresh Adam state) or the ``latest()`` of an earlier run with the same
    optimiser and networks -- a list of arrays whose shapes and dtypes match the fresh state's
    leaves (else a warning, and the fresh state). Works for any number of local devices.
    """
    from brax.training.agents.ppo import train as ppo

    handle = PPOOptimizerState(start)
    orig = ppo._strip_weak_type

    def strip(tree):
        out = orig(tree)
        if not (isinstance(out, tuple) and out and isinstance(out[0], ppo.TrainingState)):
            return out
        ts = out[0]
        if len(out) == 2 and handle.start is not None:     # into the first epoch: swap in
            out = (ts.replace(optimizer_state=handle._swap_in(ts.optimizer_state)),) + out[1:]
            handle.start = None
        elif len(out) == 3:                                 # out of an epoch
            handle._latest = ts.optimizer_state
        return out

    ppo._strip_weak_type = strip
    try:
        yield handle
    finally:
        ppo._strip_weak_type = orig

"""train/brax_compat.py: the JAX shim for brax 0.14.2, and real Brax PPO runs on a tiny env."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from train import brax_compat

REPO = Path(__file__).resolve().parents[1]


def _point_env():
    """A pure-JAX brax Env (brax imported lazily, inside the tests)."""
    from brax.envs import base

    class PointMassEnv(base.Env):
        """2-D point mass; action = velocity in [-1, 1]^2 (dt 0.1); reward = -distance to the
        target (obs: position and target, each in [-1, 1]^2)."""

        def reset(self, rng):
            k1, k2 = jax.random.split(rng)
            pos = jax.random.uniform(k1, (2,), minval=-1.0, maxval=1.0)
            tgt = jax.random.uniform(k2, (2,), minval=-1.0, maxval=1.0)
            obs = jnp.concatenate([pos, tgt])
            zero = jnp.zeros(())
            return base.State(pipeline_state=obs, obs=obs, reward=zero, done=zero,
                              metrics={"dist": jnp.linalg.norm(pos - tgt)}, info={})

        def step(self, state, action):
            pos, tgt = state.obs[:2], state.obs[2:]
            pos = jnp.clip(pos + 0.1 * jnp.clip(action, -1.0, 1.0), -2.0, 2.0)
            dist = jnp.linalg.norm(pos - tgt)
            obs = jnp.concatenate([pos, tgt])
            return state.replace(pipeline_state=obs, obs=obs, reward=-dist,
                                 metrics={**state.metrics, "dist": dist})

        @property
        def observation_size(self):
            return 4

        @property
        def action_size(self):
            return 2

        @property
        def backend(self):
            return "jax"

    return PointMassEnv()


def test_shim_replicates_like_pmap_expects():
    brax_compat.apply()
    assert brax_compat.apply() == []  # idempotent: second call installs nothing
    assert jax.device_put_replicated is brax_compat.device_put_replicated
    devs = jax.local_devices()
    tree = {"a": jnp.arange(6.0).reshape(2, 3), "b": (np.int32(7), jnp.ones((), jnp.uint32))}
    out = jax.device_put_replicated(tree, devs)
    n = len(devs)
    assert out["a"].shape == (n, 2, 3) and out["b"][0].shape == (n,)
    assert out["b"][0].dtype == jnp.int32 and out["b"][1].dtype == jnp.uint32
    np.testing.assert_array_equal(np.asarray(out["a"][0]), np.arange(6.0).reshape(2, 3))
    # one copy per device, each (1, ...) as brax's _unpmap reads it
    shards = out["a"].addressable_shards
    assert len(shards) == n and {s.device for s in shards} == set(devs)
    np.testing.assert_array_equal(np.asarray(shards[0].data.squeeze(0)), np.asarray(tree["a"]))
    # pmap consumes it
    summed = jax.pmap(lambda t: t["a"].sum() + t["b"][0])(out)
    np.testing.assert_allclose(np.asarray(summed), np.full(n, 15.0 + 7))
    # sharded sibling
    s = jax.device_put_sharded([jnp.full((3,), float(i)) for i in range(n)], devs)
    assert s.shape == (n, 3)
    np.testing.assert_array_equal(np.asarray(s[:, 0]), np.arange(n, dtype=np.float32))
    with pytest.raises(ValueError, match="brax_compat"):
        jax.device_put_replicated(tree, [])
    with pytest.raises(ValueError, match="one shard per device"):
        jax.device_put_sharded([jnp.ones(2)] * (n + 1), devs)


PPO_KW = dict(num_timesteps=12_000, num_evals=4, episode_length=20, num_envs=16,
              batch_size=16, num_minibatches=4, unroll_length=10, num_updates_per_batch=2,
              learning_rate=3e-3, entropy_cost=1e-3, discounting=0.9, num_eval_envs=32,
              reward_scaling=1.0, normalize_observations=False, seed=0)


def _run_ppo(**overrides):
    brax_compat.apply()
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    rewards = []
    net = functools.partial(ppo_networks.make_ppo_networks,
                            policy_hidden_layer_sizes=(32, 32),
                            value_hidden_layer_sizes=(32, 32))
    kw = dict(PPO_KW, **overrides)
    make_policy, params, metrics = ppo.train(
        environment=_point_env(), network_factory=net,
        progress_fn=lambda step, m: rewards.append((step, float(m["eval/episode_reward"]))),
        **kw)
    return make_policy, params, rewards


def test_ppo_reward_rises_on_point_mass(monkeypatch):
    from brax.training import acting

    evaluators = []
    init = acting.Evaluator.__init__
    monkeypatch.setattr(acting.Evaluator, "__init__",
                        lambda self, *a, **k: (evaluators.append(self), init(self, *a, **k))[1])
    with brax_compat.ppo_optimizer_state() as opt:
        make_policy, params, rewards = _run_ppo()
    assert not opt.restored
    # the evaluation compiled once for its 4 calls (the first call's inputs used to differ from
    # the later ones in sharding and weak types: a second compile in every training run)
    assert len(evaluators) == 1 and evaluators[0]._generate_eval_unroll._cache_size() == 1
    # Adam's counter = the number of updates: 3 epochs x ceil(12000 / (3 * 640)) training steps
    # x (4 minibatches x 2 updates per batch)
    assert int(opt.latest()[0]) == 3 * 7 * 8
    steps = [s for s, _ in rewards]
    r = [v for _, v in rewards]
    assert len(rewards) == PPO_KW["num_evals"] and steps[0] == 0 and steps[-1] >= 10_000
    assert np.all(np.isfinite(r))
    # measured (seed 0): -24.6 at step 0 (random policy), -10.1 after 13k env steps
    assert r[-1] > r[0] + 6.0, rewards
    # the returned params make a working policy
    policy = make_policy(params, deterministic=True)
    obs = jnp.array([0.5, 0.5, -0.5, -0.5])
    act, _ = policy(obs, jax.random.PRNGKey(0))
    assert act.shape == (2,)
    assert float(act[0]) < 0 and float(act[1]) < 0, act  # heads towards the target


def test_ppo_resume_carries_adams_state():
    """A resumed run (restore_params + the first run's optimiser state) continues Adam's update
    counter, so the saved state went in (the moments travel in the same tree); a state that does
    not fit the run's optimiser is refused with a warning."""
    with brax_compat.ppo_optimizer_state() as opt:
        _, params, _ = _run_ppo(num_timesteps=1000, num_evals=2)     # 1 epoch of 2 x 8 updates
    first = opt.latest()
    assert int(first[0]) == 16 and first[1].shape == (32,)
    with brax_compat.ppo_optimizer_state(first) as opt2:
        _, params2, rewards = _run_ppo(num_timesteps=1000, num_evals=2, restore_params=params)
    assert opt2.restored and int(opt2.latest()[0]) == 32
    assert all(np.isfinite(v) for _, v in rewards)
    # brax's ppo.train is itself again outside the context
    from brax.training.agents.ppo import train as ppo
    assert ppo._strip_weak_type.__module__ == ppo.__name__

    bad = brax_compat.PPOOptimizerState(first[:-1])
    replicated = jax.device_put_replicated(first, jax.local_devices()[:1])
    with pytest.warns(UserWarning, match="does not fit"):
        assert bad._swap_in(replicated) is replicated
    assert not bad.restored


def test_adaptive_kl_schedule_lowers_the_lr_and_resumes_from_it():
    """tracker.lr_schedule=adaptive_kl goes to Brax's schedule through train.tracker.ppo_kwargs;
    with a desired KL far below any update's, the lr falls by 1.5x per minibatch update to the
    lower bound, and a resumed run starts from the saved lr (kept in Adam's state)."""
    import dataclasses

    from humanx_jax.config import TrackerConfig
    from train.tracker import ppo_kwargs

    tc = dataclasses.replace(TrackerConfig(), learning_rate=3e-3, lr_schedule="adaptive_kl",
                             desired_kl=1e-9, lr_bounds=(1e-4, 1e-2), num_envs=16,
                             batch_size=16, num_minibatches=4)
    kw = {k: v for k, v in ppo_kwargs(tc, 20).items()
          if k.startswith("learning_rate") or k == "desired_kl"}
    assert kw["learning_rate_schedule"] == "ADAPTIVE_KL" and kw["desired_kl"] == 1e-9

    def lr_of(state):
        """inject_hyperparams(adam) keeps its hyperparameters as float scalars, by name: b1, b2,
        eps, eps_root, learning_rate."""
        floats = [float(x) for x in state
                  if np.ndim(x) == 0 and np.issubdtype(np.asarray(x).dtype, np.floating)]
        assert len(floats) == 5 and floats[:4] == pytest.approx([0.9, 0.999, 1e-8, 0.0]), floats
        return floats[4]

    with brax_compat.ppo_optimizer_state() as opt:
        _, params, _ = _run_ppo(num_timesteps=1000, num_evals=2, **kw)
    first = opt.latest()
    # 16 updates of lr / 1.5 from 3e-3 reach the bound 1e-4 after 9 of them
    assert lr_of(first) == pytest.approx(1e-4, rel=1e-5)
    # resumed with a desired KL far above any update's: x 1.5 per update from the saved 1e-4
    # (16 updates: 0.0657), not from this run's learning_rate 1e-3 (which would give 0.657)
    grow = dict(kw, learning_rate=1e-3, desired_kl=1e9, learning_rate_schedule_min_lr=1e-6,
                learning_rate_schedule_max_lr=1.0)
    with brax_compat.ppo_optimizer_state(first) as opt2:
        _, _, rewards = _run_ppo(num_timesteps=1000, num_evals=2, restore_params=params, **grow)
    assert opt2.restored and lr_of(opt2.latest()) == pytest.approx(1e-4 * 1.5 ** 16, rel=1e-4)
    assert all(np.isfinite(v) for _, v in rewards)
    with pytest.raises(ValueError, match="lr_schedule"):
        ppo_kwargs(dataclasses.replace(tc, lr_schedule="cosine"), 20)
    with pytest.raises(ValueError, match="lr_bounds"):
        ppo_kwargs(dataclasses.replace(tc, learning_rate=0.1), 20)


def test_ppo_two_local_devices_subprocess():
    """The multi-device (pmap over 2 local devices) path, in a fresh process."""
    code = textwrap.dedent("""
        import jax, numpy as np
        assert jax.local_device_count() == 2, jax.local_devices()
        from tests.test_brax_compat import _run_ppo
        from train.brax_compat import ppo_optimizer_state
        kw = dict(num_timesteps=2000, num_evals=2, num_eval_envs=8)
        with ppo_optimizer_state() as opt:
            _, params, rewards = _run_ppo(**kw)
        assert all(np.isfinite(v) for _, v in rewards) and rewards[-1][0] >= 1000, rewards
        # Adam's state out of and back into the 2-device (pmap) layout
        first = opt.latest()
        with ppo_optimizer_state(first) as opt2:
            _run_ppo(restore_params=params, **kw)
        assert opt2.restored and int(opt2.latest()[0]) == 2 * int(first[0]) > 0
        print("OK", rewards)
    """)
    env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} "
               "--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO))
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "OK" in res.stdout

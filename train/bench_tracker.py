"""``humanx bench env`` and ``humanx bench train``: tracker environment and PPO throughput.

bench env: for each number of parallel envs, control steps per second (one control step = 4 MJX
physics substeps at 120 Hz) of (a) physics only (fixed controls, ``mjx.step`` x 4, vmapped) and
(b) the full tracking env step (reference look-up, observation, reward, termination) with policy
inference (the config's policy network, random weights: the cost does not depend on them), both
as a ``lax.scan`` of ``--steps`` control steps in one jit. Compile times are reported separately.

bench train: Brax PPO on the tracking env with the config's settings for ``--epochs`` epochs;
compile time (start to the end of the first epoch minus one steady epoch; no evaluation runs)
and env steps/s end to end as Brax measures them (``training/sps`` of the last epoch).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from humanx_jax.config import load_config


def _bench_libraries(cfg):
    """A small library of built-in clips (timing does not depend on the clips); retargeted
    onto the H1 with ``tracker.robot=h1``."""
    from envs import motion_lib as ML
    from humanx_jax.data import synth

    clips = synth.generate_dataset(min(cfg.tracker.synthetic_clips, 60), cfg.data.synthetic_seed)
    if cfg.tracker.robot == "h1":
        from envs import h1_tracking as HT

        return HT.from_interactions(clips)
    return ML.from_interactions(clips)


def bench_env(cfg, envs=(4096, 16384), steps: int = 100) -> list[dict]:
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from humanx_jax import policy as P
    from train.tracker import env_config, env_kind

    tc = cfg.tracker
    env = env_kind(tc)[0](_bench_libraries(cfg), env_config(cfg))
    nets = P.make_networks(env.observation_size, env.action_size, tc.policy_hidden, tc.value_hidden,
                           True, tc.distribution, tc.init_noise_std)
    params = P.init_params(nets, env.observation_size, jax.random.PRNGKey(0))
    rows = []
    for n in envs:
        keys = jax.random.split(jax.random.PRNGKey(1), n)
        state = jax.jit(jax.vmap(env.reset))(keys)
        jax.block_until_ready(state.obs)

        @jax.jit
        def physics(data):
            def body(d, _):
                d = jax.lax.fori_loop(0, env.cfg.substeps,
                                      lambda _, x: jax.vmap(mjx.step, (None, 0))(env.mx, x), d)
                return d, ()
            return jax.lax.scan(body, data, (), length=steps)[0]

        @jax.jit
        def with_policy(s):
            def body(s, _):
                a = P.act(nets, params, s.obs)
                return jax.vmap(env.step)(s, a), ()
            return jax.lax.scan(body, s, (), length=steps)[0]

        row = {"envs": int(n), "steps": int(steps), "device": str(jax.devices()[0].device_kind)}
        for name, fn, arg in (("physics", physics, state.pipeline_state),
                              ("env_policy", with_policy, state)):
            t0 = time.time()
            lowered = fn.lower(arg).compile()
            row[f"{name}_compile_s"] = round(time.time() - t0, 2)
            out = lowered(arg)
            jax.block_until_ready(out)          # warm run
            t0 = time.time()
            out = lowered(arg)
            jax.block_until_ready(out)
            dt = time.time() - t0
            row[f"{name}_steps_per_s"] = round(n * steps / dt, 1)
            finite = jnp.all(jnp.isfinite((out.qpos if name == "physics"
                                           else out.pipeline_state.qpos)))
            row[f"{name}_finite"] = bool(finite)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def bench_train(cfg, epochs: int = 2) -> dict:
    import jax

    from train import brax_compat

    brax_compat.apply()
    from brax.training.agents.ppo import train as ppo

    from train.tracker import env_config, env_kind, ppo_kwargs, steps_per_epoch

    tc = cfg.tracker
    ecfg = env_config(cfg)
    env = env_kind(tc)[0](_bench_libraries(cfg), ecfg)
    epoch = max(steps_per_epoch(tc),
                int(round(tc.epoch_steps / steps_per_epoch(tc))) * steps_per_epoch(tc))
    t0 = time.time()
    seen = []
    kw = ppo_kwargs(tc, ecfg.episode_length)
    kw["run_evals"] = False
    ppo.train(environment=env, num_timesteps=epoch * epochs, num_evals=epochs + 1, seed=0,
              progress_fn=lambda s, m: seen.append((s, time.time(), dict(m))), **kw)
    sps = [float(m["training/sps"]) for _, _, m in seen if "training/sps" in m]
    # the first epoch's time includes the compile: subtract one steady epoch from it
    first_s = seen[0][1] - t0
    compile_s = first_s - (epoch / sps[-1] if len(sps) > 1 else 0.0)
    row = {"num_envs": tc.num_envs,
           "devices": jax.local_device_count() if not tc.devices else tc.devices,
           "device": str(jax.devices()[0].device_kind), "epoch_env_steps": epoch, "epochs": epochs,
           "first_epoch_s": round(first_s, 1), "compile_s": round(compile_s, 1),
           # the first epoch also compiles the training step; the later ones are steady state
           "sps_per_epoch": [round(x, 1) for x in sps],
           "sps_steady": round(sps[-1], 1) if sps else None,
           "total_s": round(time.time() - t0, 1)}
    print(json.dumps(row), flush=True)
    return row


def cmd_bench_env(args):
    cfg = load_config(args.config, args.set)
    rows = bench_env(cfg, tuple(args.envs), args.steps)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def cmd_bench_train(args):
    cfg = load_config(args.config, args.set)
    row = bench_train(cfg, args.epochs)
    if args.json:
        Path(args.json).write_text(json.dumps(row, indent=1))
    return 0

"""``humanx bench planner``: latency of one guided window and throughput in generated frames/s.

A window is the whole online step: canonicalise the h-frame history of both people, run the
T-step guided reverse chain (conditional + unconditional branches as one batch), recover the k
frames of both people in world coordinates. Weights are random (timing does not depend on them);
inputs are random smooth motions, never zeros. A config whose ``diffusion.sampler`` is
``distilled`` times the distilled student's window (``student_steps`` calls of batch B, no CFG
batch). ``--config a,b`` times several presets in one run (e.g. ``default,default-onestep``), and
each ``--variant KEY=VALUE,...`` adds rows of every preset with those overrides (e.g. the
contact guidance on), so that the ratios come from one run.
"""

from __future__ import annotations

import json
import time

import jax
import jax.numpy as jnp
import numpy as np


def _motions(batch: int, frames: int, seed: int = 0):
    from humanx_jax import rotations as R
    from humanx_jax import skeleton as S

    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    aa = 0.3 * np.sin(t[None, :, None, None] * rng.uniform(0.5, 2, (batch, 1, 22, 3))
                      + rng.uniform(0, 6, (batch, 1, 22, 3)))
    aa[:, :, 0] = 0.0
    q = R.axis_angle_to_quat(jnp.asarray(aa, jnp.float32))
    root = np.stack([0.5 * t, 0.0 * t, 0.95 + 0.0 * t], -1)[None].repeat(batch, 0)
    p, _ = S.forward_kinematics(q, root.astype(np.float32), S.rest_offsets())
    return np.asarray(p)


def time_fn(fn, args_list, repeats: int):
    """Median/p90 seconds of ``fn(*args)`` cycling through ``args_list`` (blocks on results)."""
    times = []
    for i in range(repeats):
        args = args_list[i % len(args_list)]
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    times = np.asarray(times)
    return float(np.median(times)), float(np.percentile(times, 90))


def bench_planner_config(cfg, batches=(1, 1024), repeats: int = 50, dtype: str | None = None):
    """Rows of {batch, dtype, compile_s, median_ms, p90_ms, frames_per_s} for one config."""
    import dataclasses

    from humanx_jax import representation as rep
    from humanx_jax.planner.model import Planner

    if dtype:
        cfg = dataclasses.replace(cfg, denoiser=dataclasses.replace(cfg.denoiser, dtype=dtype))
    planner = Planner(cfg)
    params = planner.init(jax.random.PRNGKey(0))
    # Perturb the zero-initialised projections so the network computes something real.
    params = jax.tree_util.tree_map(
        lambda x: x + 0.02 * jax.random.normal(jax.random.PRNGKey(1), x.shape, x.dtype), params)
    stats = {"mean": jnp.zeros(rep.FEATURE_DIM), "std": jnp.ones(rep.FEATURE_DIM)}
    fn = jax.jit(planner.sample_window)
    rows = []
    for b in batches:
        inputs = []
        for s in range(3):  # rotate among input sets so repeated runs do not hit one buffer
            r = _motions(b, planner.h, seed=s)
            a = _motions(b, planner.h, seed=100 + s) + np.array([1.0, 0.0, 0.0], np.float32)
            text = jax.random.normal(jax.random.PRNGKey(s), (b, cfg.denoiser.text_dim))
            inputs.append((params, stats, jnp.asarray(r), jnp.asarray(a), text, jnp.ones(b),
                           jax.random.PRNGKey(s)))
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*inputs[0]))
        compile_s = time.perf_counter() - t0
        reps = repeats if b <= 64 else max(5, repeats // 5)
        med, p90 = time_fn(fn, inputs, reps)
        rows.append({"config": cfg.name, "sampler": planner.sampler_name,
                     "network_calls": planner.network_calls, "batch": b,
                     "dtype": cfg.denoiser.dtype,
                     "compile_s": compile_s, "median_ms": med * 1000, "p90_ms": p90 * 1000,
                     "frames_per_s": b * planner.k / med, "repeats": reps,
                     "device": jax.devices()[0].device_kind})
    return rows


def bench_planner(args):
    from humanx_jax.config import load_config

    rows = []
    variants = [""] + list(getattr(args, "variant", None) or [])
    for name in [c for c in args.config.split(",") if c]:
        for v in variants:
            cfg = load_config(name, list(args.set or []) + [x for x in v.split(",") if x])
            for r in bench_planner_config(cfg, tuple(args.batch), args.repeats, args.dtype):
                rows.append(dict(r, variant=v))
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        wc = max([8] + [len(r["config"]) for r in rows])
        print(f"{'config':{wc}} {'sampler':11} {'batch':>6} {'dtype':9} {'compile s':>9} "
              f"{'median ms':>10} {'p90 ms':>8} {'frames/s':>10}  device  variant")
        for r in rows:
            print(f"{r['config']:{wc}} {r['sampler']:11} {r['batch']:6d} {r['dtype']:9} "
                  f"{r['compile_s']:9.1f} {r['median_ms']:10.2f} {r['p90_ms']:8.2f} "
                  f"{r['frames_per_s']:10.0f}  {r['device']}  {r['variant'] or '-'}")
    return 0

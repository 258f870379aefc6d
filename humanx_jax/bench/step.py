"""``humanx bench step``: one live interaction on this machine through the jit-compiled
:meth:`InteractionSystem.step` (planner + tracker + MJX physics, batch 1), frame by frame as a
live loop calls it.

For each ``replan_every``: compile (timed), then ``--frames`` frames of the built-in example
actor (looped), each call timed to completion (``block_until_ready``). Frames split into those
without a replan (policy + physics only) and those with one (plus a planner window); the replan
time is the median difference. Frames of the warm-up (before h actor frames, no plan) are left
out. Bar (issue 4): 30 Hz sustained and p99 < 33 ms on frames without a replan, on the 2-core CPU.
In the live server the planner runs in its own thread, so a replan frame's cost there is spread
over the plan horizon; here, in one thread, "sustained" is the mean over all timed frames.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

BAR_MS = 1000.0 / 30.0


def _stats(ms) -> dict:
    ms = np.asarray(ms, np.float64)
    if ms.size == 0:
        return {"n": 0}
    return {"n": int(ms.size), "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)), "mean_ms": float(ms.mean()),
            "max_ms": float(ms.max())}


def _random_tracker(config: str = "default"):
    """A tracker of the config's network sizes with random weights (timing only)."""
    import dataclasses

    import jax

    from envs import tracking as T
    from humanx_jax import policy as P
    from humanx_jax.config import load_config

    tc = load_config(config).tracker
    nets = P.make_networks(T.OBS_SIZE, 63, tc.policy_hidden, tc.value_hidden)
    params = P.init_params(nets, T.OBS_SIZE, jax.random.PRNGKey(0))
    env = dataclasses.asdict(T.EnvConfig(**tc.env))
    meta = {"obs_size": T.OBS_SIZE, "action_size": 63, "policy_hidden": list(tc.policy_hidden),
            "value_hidden": list(tc.value_hidden), "env": env}
    return P.Tracker(nets, params, meta)


def bench_step(replan_every=(10, 20, 40), frames: int = 300, checkpoint=None, tracker=None,
               random_tracker: bool = False, kind: str = "handshake", progress=print) -> dict:
    """Time the interaction step. -> dict of figures (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    from humanx_jax.interaction import InteractionSystem, tracker_physics
    from humanx_jax.policy import load_tracker
    from humanx_jax.checkpoint import default_planner_path, default_tracker_path
    from humanx_jax.data.synth import generate_clip
    from humanx_jax.planner.checkpoint import load_planner

    ppath = Path(checkpoint) if checkpoint else default_planner_path()
    planner, p_params, stats, _ = load_planner(ppath)
    if random_tracker:
        trk, tname = _random_tracker(), "random weights, default config size"
    else:
        tpath = Path(tracker) if tracker else default_tracker_path()
        if not tpath.exists():
            raise FileNotFoundError(
                f"no tracker checkpoint at {tpath}: pass --tracker PATH, or --random-tracker to "
                "time with random weights of the default size")
        trk, tname = load_tracker(tpath), str(tpath)
    phys = tracker_physics(trk)
    clip = generate_clip(kind, 7).actor.joints
    reps = -(-(frames + planner.h) // len(clip))
    actor = jnp.asarray(np.concatenate([clip] * reps)[: frames + planner.h], jnp.float32)
    text = jnp.zeros((planner.cfg.denoiser.text_dim,), jnp.float32)
    has = jnp.float32(0.0)
    result = {"planner": str(ppath), "tracker": tname, "frames": frames,
              "device": str(jax.devices()[0]),
              "policy_hidden": list(trk.meta.get("policy_hidden", [])), "h": planner.h,
              "k": planner.k, "runs": []}
    for every in replan_every:
        system = InteractionSystem(planner, phys, replan_every=int(every))
        params = system.params(p_params, stats, trk.params)
        state = system.init_jit(actor[0], jax.random.PRNGKey(0))
        t0 = time.perf_counter()
        state, out = system.step_jit(params, state, actor[0], text, has)
        jax.block_until_ready(out)
        compile_s = time.perf_counter() - t0
        no_plan, with_plan = [], []
        t_all = time.perf_counter()
        for n in range(1, frames + planner.h):
            t1 = time.perf_counter()
            state, out = system.step_jit(params, state, actor[n], text, has)
            jax.block_until_ready(out["reactor"])
            ms = 1000.0 * (time.perf_counter() - t1)
            if n < planner.h:
                continue
            (with_plan if bool(out["replanned"]) else no_plan).append(ms)
        total = time.perf_counter() - t_all
        timed = no_plan + with_plan
        run = {"replan_every": int(every), "compile_s": compile_s,
               "without_replan": _stats(no_plan), "with_replan": _stats(with_plan),
               "replan_ms": (float(np.median(with_plan) - np.median(no_plan))
                             if with_plan and no_plan else None),
               "sustained_hz": float(len(timed) / max(sum(timed) / 1000.0, 1e-9)),
               "wall_s": total, "events": int(state.events), "retraces": system.traces - 1}
        run["bar_p99_without_replan_met"] = bool(run["without_replan"].get("p99_ms", 1e9) < BAR_MS)
        run["bar_30hz_met"] = bool(run["sustained_hz"] >= 30.0)
        result["runs"].append(run)
        if progress:
            w, p = run["without_replan"], run["with_replan"]
            nan = float("nan")
            progress(f"replan_every {every}: compile {compile_s:.1f} s; without replan p50 "
                     f"{w.get('p50_ms', nan):.1f} / p99 {w.get('p99_ms', nan):.1f} ms; "
                     f"with replan p50 {p.get('p50_ms', nan):.1f} ms; replan "
                     f"{run['replan_ms'] or nan:.1f} ms; sustained "
                     f"{run['sustained_hz']:.1f} Hz")
    return result


def cmd_bench_step(args):
    res = bench_step(tuple(args.replan_every), args.frames, args.checkpoint, args.tracker,
                     getattr(args, "random_tracker", False))
    text = json.dumps(res, indent=2)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text)
        print(f"wrote {args.json}")
    else:
        print(text)
    return 0

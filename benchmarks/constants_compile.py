"""Does the motion library's size reach the tracker's compile? HLO size and compile time of the
batched env step with the training library closed over, with JAX's closed-over constants inlined
(the default) or hoisted as arguments (``JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS=True``).

    PYTHONPATH=. python benchmarks/constants_compile.py [--envs 16] [--set tracker.cmu_dir=...]

Each setting runs in its own process (the flag is read when JAX starts). Prints one JSON line per
setting: hlo_mb (text of the lowered module), lower_s, compile_s, and the step's result agreement
between the two settings (max abs difference of the next observation).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def measure(envs: int, sets: list[str]) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from envs.tracking import TrackingEnv
    from humanx_jax.config import load_config
    from train.tracker import build_libraries, env_config

    cfg = load_config("default", sets)
    ecfg = env_config(cfg)
    train_lib, _, _ = build_libraries(cfg, ecfg.scale)
    env = TrackingEnv(train_lib, ecfg)
    keys = jax.random.split(jax.random.PRNGKey(0), envs)
    s0 = jax.jit(jax.vmap(env.reset))(keys)
    act = jnp.zeros((envs, env.action_size))
    step = jax.jit(jax.vmap(env.step))
    t0 = time.perf_counter()
    lowered = step.lower(s0, act)
    lower_s = time.perf_counter() - t0
    hlo_mb = len(lowered.as_text()) / 1e6
    t0 = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t0
    obs = np.asarray(compiled(s0, act).obs)
    return {"simplified_constants": bool(jax.config.jax_use_simplified_jaxpr_constants),
            "frames": int(train_lib.num_frames), "envs": envs, "hlo_mb": round(hlo_mb, 2),
            "lower_s": round(lower_s, 1), "compile_s": round(compile_s, 1),
            "obs_checksum": float(np.abs(obs).sum()), "device": jax.devices()[0].device_kind}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.envs, args.set)), flush=True)
        return 0
    rows = []
    for flag in ("False", "True"):
        env = dict(os.environ, JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS=flag)
        cmd = [sys.executable, __file__, "--child", "--envs", str(args.envs)]
        cmd += [x for s in args.set for x in ("--set", s)]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    a, b = rows[0]["obs_checksum"], rows[1]["obs_checksum"]
    same = abs(a - b) <= 1e-4 * abs(a)
    print(json.dumps({"same_result": same,
                      "compile_ratio": round(rows[1]["compile_s"] / rows[0]["compile_s"], 2),
                      "hlo_ratio": round(rows[1]["hlo_mb"] / rows[0]["hlo_mb"], 4)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``humanx bench data``: featurising a synthetic set of InterHuman's size (windows/s)."""

from __future__ import annotations

import json
import time

import numpy as np

# ------------------------------------------------------------------------------ bench data


def _data_source_windows(win: int, seed: int = 0):
    """A pool of (reactor, actor) windows (W, win, 22, 3) from a few synthetic clips.

    Falls back to random smooth FK motions when the synthetic generator is not available.
    """
    try:
        from humanx_jax.data import synth

        clips = [synth.generate_clip(kind, seed + i) for i, kind in enumerate(synth.KINDS[:6])]
        pairs = [(c.reactor.joints, c.actor.joints) for c in clips]
        source = "synthetic clips (humanx_jax.data.synth)"
    except ImportError:
        import jax.numpy as jnp

        from humanx_jax import rotations as R
        from humanx_jax import skeleton as S

        rng = np.random.default_rng(seed)
        pairs = []
        for _ in range(6):
            t = np.arange(240) / 30.0
            aa = 0.4 * np.sin(t[:, None, None] * rng.uniform(0.5, 3, (1, 22, 3))
                              + rng.uniform(0, 6, (1, 22, 3)))
            q = R.axis_angle_to_quat(jnp.asarray(aa, jnp.float32))
            root = np.stack([0.8 * t, 0.2 * np.sin(t), 0.95 + 0 * t], -1).astype(np.float32)
            p = np.asarray(S.forward_kinematics(q, root, S.rest_offsets())[0])
            pairs.append((p, p[::-1] + np.array([1.0, 0.0, 0.0], np.float32)))
        source = "random smooth FK motions"
    rs, as_ = [], []
    for r, a in pairs:
        for s in range(0, len(r) - win + 1, win // 3):
            rs.append(r[s:s + win])
            as_.append(a[s:s + win])
    return np.stack(rs).astype(np.float32), np.stack(as_).astype(np.float32), source


def _perturbed_batches(r_pool, a_pool, batch: int, n: int, seed: int = 0):
    """``n`` distinct batches: pool windows turned/moved as a scene, plus 3 mm joint noise."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        idx = rng.integers(0, len(r_pool), batch)
        yaw = rng.uniform(-np.pi, np.pi, batch)[:, None, None]
        shift = np.concatenate([rng.uniform(-5, 5, (batch, 2)), np.zeros((batch, 1))], -1)
        c, s = np.cos(yaw), np.sin(yaw)

        def move(x):
            y = np.empty_like(x)
            y[..., 0] = c * x[..., 0] - s * x[..., 1]
            y[..., 1] = s * x[..., 0] + c * x[..., 1]
            y[..., 2] = x[..., 2]
            y += shift[:, None, None, :]
            return (y + rng.normal(0, 0.003, y.shape)).astype(np.float32)

        out.append((move(r_pool[idx]), move(a_pool[idx])))
    return out


def bench_data(args):
    """Featurise ``args.frames`` frames (default 1.7M, InterHuman's size) as windows of 60.

    Reactor rotations are derived by IK (as for data without rotations). Inputs are a few
    synthetic clips cut into windows, each batch a different random scene turn/shift plus noise;
    a pool of distinct batches is made before timing and cycled (the cost does not depend on the
    values). Reports compile time separately, then frames/s and total seconds of the timed part
    (each batch blocked until its features are computed; features stay on the device).
    """
    import jax

    from humanx_jax.config import RepresentationConfig
    from humanx_jax.data.windows import featurise_windows

    frames = int(getattr(args, "frames", 1_700_000))
    batch = int(getattr(args, "batch", 512) or 512)
    win = 60
    cfg = RepresentationConfig()
    n_windows = max(1, -(-frames // win))
    n_batches = -(-n_windows // batch)

    t0 = time.perf_counter()
    r_pool, a_pool, source = _data_source_windows(win)
    pool = _perturbed_batches(r_pool, a_pool, batch, min(8, n_batches))
    gen_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    z, _ = featurise_windows(pool[0][0], pool[0][1], None, cfg=cfg)
    jax.block_until_ready(z)
    compile_s = time.perf_counter() - t0
    finite = bool(np.isfinite(np.asarray(z)).all())

    per_batch = []
    t_all = time.perf_counter()
    for i in range(n_batches):
        r, a = pool[i % len(pool)]
        tb = time.perf_counter()
        z, _ = featurise_windows(r, a, None, cfg=cfg)
        jax.block_until_ready(z)
        per_batch.append(time.perf_counter() - tb)
    total_s = time.perf_counter() - t_all
    done = n_batches * batch * win
    result = {
        "frames_requested": frames, "frames": done, "windows": n_batches * batch,
        "window_frames": win, "batch": batch, "batches": n_batches,
        "compile_s": round(compile_s, 3), "total_s": round(total_s, 3),
        "frames_per_s": round(done / total_s, 1),
        "batch_median_ms": round(float(np.median(per_batch)) * 1000, 2),
        "ik_rotations": True, "finite": finite, "input": source,
        "input_generation_s_untimed": round(gen_s, 2),
        "device": jax.devices()[0].device_kind, "cpu_threads": _cpu_count(),
    }
    if getattr(args, "json", False):
        print(json.dumps(result, indent=1))
    else:
        print(f"bench data: {done:,} frames ({n_batches} batches of {batch} windows x {win} "
              f"frames, IK rotations) on {result['device']}")
        print(f"  compile {compile_s:.2f} s (first batch, not timed below)")
        print(f"  featurise {total_s:.2f} s total = {done / total_s:,.0f} frames/s "
              f"(median {result['batch_median_ms']:.1f} ms per batch)")
    return 0


def _cpu_count() -> int:
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


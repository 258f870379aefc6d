"""Validation loss of a planner checkpoint computed in float32 and in bfloat16.

The planner bar allows bf16 where the validation loss stays within 1% of fp32. Usage:

    python3 benchmarks/bf16_val_check.py [CHECKPOINT] [--batches 4]

Default checkpoint: the shipped planner. Data: the built-in set's validation split.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import numpy as np


def main():
    from humanx_jax.data import synth
    from humanx_jax.planner.model import Planner
    from humanx_jax.react import default_planner_path
    from train.planner import embed_texts, load_planner, make_eval_fn, make_sampler

    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint", nargs="?", default=None)
    ap.add_argument("--batches", type=int, default=4)
    args = ap.parse_args()
    planner, params, stats, _ = load_planner(args.checkpoint or default_planner_path())
    cfg = planner.cfg
    clips = synth.generate_dataset(cfg.data.synthetic_n, cfg.data.synthetic_seed)
    val = [c for c in clips if synth.split_of(c) == "val"]
    index, table = embed_texts(val, cfg.text.encoder, cfg.text.max_length)
    sampler = make_sampler(val, index, table, planner.h, planner.k, 1, 64, seed=123)
    results = {}
    for dtype in ("float32", "bfloat16"):
        c = dataclasses.replace(cfg, denoiser=dataclasses.replace(cfg.denoiser, dtype=dtype))
        ev = make_eval_fn(Planner(c), c)
        rows = []
        for i in range(args.batches):
            b = sampler.batch(i)
            has = (b["text_index"] >= 0).astype(np.float32)
            m = ev(params, stats, b["reactor"], b["actor"], b["text"], has, jax.random.PRNGKey(i))
            rows.append({k: float(v) for k, v in m.items()})
        results[dtype] = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    f32, b16 = results["float32"], results["bfloat16"]
    for k in ("loss", "simple", "sample_mpjpe_mm"):
        print(f"{k:16s} fp32 {f32[k]:.5f}  bf16 {b16[k]:.5f}  "
              f"({100 * (b16[k] / f32[k] - 1):+.2f}%)")


if __name__ == "__main__":
    main()

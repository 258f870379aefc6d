"""``humanx eval``: a whole test split through the planner, many interactions at once, with the
paper's metrics (kinematic planner output; the physics rows come with the tracker).

All test interactions are cropped to one length and planned together: each planner window is one
jit-compiled batched call (``Planner.sample_window``), so the sweep is a handful of large calls
per seed on any device. Every metric is computed for ``seeds`` planner seeds and reported as the
mean with a 95% interval, next to a ground-truth row.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def batched_react(planner, params, stats, actors, text, has_text, seed: int):
    """Algorithm 1 for a batch of equally long actor sequences.

    actors: (B, T, 22, 3) world joints; text: (B, E); has_text: (B,).
    Returns (reactor (B, T, 22, 3), seconds per planner window call).
    """
    from humanx_jax.planner.online import warmup_pose

    h, k = planner.h, planner.k
    B, T = actors.shape[:2]
    fn = jax.jit(planner.sample_window)
    reactor = np.zeros_like(actors)
    reactor[:, :h] = np.stack([warmup_pose(a[0]) for a in actors])[:, None]
    times = []
    for i, n in enumerate(range(h, T, k)):
        rng = jax.random.fold_in(jax.random.PRNGKey(seed), i)
        t0 = time.perf_counter()
        out = fn(params, stats, jnp.asarray(reactor[:, n - h:n]), jnp.asarray(actors[:, n - h:n]),
                 jnp.asarray(text), jnp.asarray(has_text), rng)
        r = np.asarray(out["reactor"])
        times.append(time.perf_counter() - t0)
        take = min(k, T - n)
        reactor[:, n:n + take] = r[:, :take]
    return reactor, float(np.median(times[1:] if len(times) > 1 else times))


def _metrics(ev, reactor, gt_reactor, actor, texts, gt_cd_stats, iv_every: int, seed: int):
    from eval import metrics as M
    from eval.evaluator import reaction_quality

    q = reaction_quality(ev, reactor, gt_reactor, actor, texts, seed=seed)
    out = {"fid": q["fid"], "mm_dist": q["mm_dist"]}
    if q.get("diversity") is not None:
        out["diversity"] = q["diversity"]
    if "r_precision" in q:
        out.update({f"r_precision_top{i + 1}": v for i, v in enumerate(q["r_precision"])})
    out["penetration_mm"] = float(M.penetration(reactor).mean())
    out["floating_mm"] = float(M.floating(reactor).mean())
    out["skating_mm"] = float(M.skating(reactor).mean())
    iv = M.interpenetration_volume(jnp.asarray(reactor[:, ::iv_every]),
                                   jnp.asarray(actor[:, ::iv_every]))
    out["iv_cm3"] = float(jnp.max(iv, axis=-1).mean())
    cd = M.cross_distance_features(reactor, actor)
    out["fid_cd"] = float(M.fid_cd(cd, gt_cd_stats["feats"]))
    out["div_cd"] = float(M.div_cd(cd, gt_cd_stats["stats"]))
    return out


def run_sweep(checkpoint=None, evaluator=None, n_clips: int = 2400, data_seed: int = 0,
              frames: int = 120, seeds: int = 20, iv_every: int = 10, max_clips=None,
              progress: bool = True) -> dict:
    """Evaluate the planner on the built-in test split. Returns {"rows", "config", "seconds"}."""
    from tqdm.auto import tqdm

    from eval import metrics as M
    from eval.evaluator import Evaluator
    from humanx_jax.data import synth
    from humanx_jax.react import ASSETS, default_planner_path
    from humanx_jax.text import TextEncoder
    from train.planner import load_planner

    t_start = time.time()
    planner, params, stats, _ = load_planner(checkpoint or default_planner_path())
    ev = Evaluator.load(evaluator or ASSETS / "evaluator")
    clips = [c for c in synth.generate_dataset(n_clips, data_seed)
             if synth.split_of(c) == "test" and c.num_frames >= frames]
    if max_clips:
        clips = clips[:max_clips]
    if not clips:
        raise ValueError(f"no test clip of at least {frames} frames")
    actor = np.stack([c.actor.joints[:frames] for c in clips])
    gt = np.stack([c.reactor.joints[:frames] for c in clips])
    texts = [c.text[0] if c.text else "" for c in clips]
    enc = TextEncoder.load(planner.cfg.text.encoder, max_length=planner.cfg.text.max_length)
    text = np.stack([enc.embed(t) for t in texts])
    has = np.array([1.0 if t else 0.0 for t in texts], np.float32)
    gt_cd = M.cross_distance_features(gt, actor)
    gt_cd_stats = {"feats": gt_cd, "stats": M.feature_stats(gt_cd)}

    per_seed, lat = [], []
    gt_rows = []
    for s in tqdm(range(seeds), desc="eval seeds", disable=not progress):
        reactor, sec = batched_react(planner, params, stats, actor, text, has, seed=s)
        lat.append(sec)
        per_seed.append(_metrics(ev, reactor, gt, actor, texts, gt_cd_stats, iv_every, s))
        gt_rows.append(_metrics(ev, gt, gt, actor, texts, gt_cd_stats, iv_every, s))
    single = _latency_batch1(planner, params, stats, actor, text, has)

    def summarise(rows):
        out = {}
        for key in rows[0]:
            mean, half = M.mean_and_interval(jnp.asarray([r[key] for r in rows]))
            out[key] = {"mean": float(mean), "ci95": float(half)}
        return out

    ours = summarise(per_seed)
    ours["window_latency_ms_batch1"] = {"mean": single * 1000, "ci95": 0.0}
    ours[f"window_latency_ms_batch{len(clips)}"] = {"mean": float(np.median(lat)) * 1000,
                                                    "ci95": 0.0}
    return {"rows": {"ground truth": summarise(gt_rows), "ours (kinematic)": ours},
            "config": {"clips": len(clips), "frames": frames, "seeds": seeds, "n_clips": n_clips,
                       "data_seed": data_seed, "iv_every": iv_every,
                       "device": jax.devices()[0].device_kind,
                       "planner": str(checkpoint or default_planner_path())},
            "seconds": time.time() - t_start}


def _latency_batch1(planner, params, stats, actor, text, has, repeats: int = 20):
    fn = jax.jit(planner.sample_window)
    h = planner.h
    args = (params, stats, jnp.asarray(actor[:1, :h]) + jnp.array([1.0, 0.0, 0.0]),
            jnp.asarray(actor[:1, :h]), jnp.asarray(text[:1]), jnp.asarray(has[:1]))
    jax.block_until_ready(fn(*args, jax.random.PRNGKey(0)))
    ts = []
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args, jax.random.PRNGKey(i)))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


COLUMNS = [("Reaction", ["fid", "diversity", "mm_dist", "r_precision_top1", "r_precision_top2",
                         "r_precision_top3"]),
           ("Physics", ["penetration_mm", "floating_mm", "skating_mm"]),
           ("Interaction", ["iv_cm3", "fid_cd", "div_cd"]),
           ("Latency", ["window_latency_ms_batch1"])]


def markdown_table(result: dict) -> str:
    keys = [k for _, ks in COLUMNS for k in ks]
    head = "| method | " + " | ".join(f"{g}: {k}" for g, ks in COLUMNS for k in ks) + " |"
    lines = [head, "|" + " --- |" * (len(keys) + 1)]
    for name, row in result["rows"].items():
        cells = []
        for k in keys:
            v = row.get(k)
            cells.append("-" if v is None else f"{v['mean']:.3g} ± {v['ci95']:.2g}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cmd_eval(args):
    result = run_sweep(args.checkpoint, args.evaluator, args.n_clips, args.data_seed,
                       args.frames, args.seeds, args.iv_every, args.max_clips)
    table = markdown_table(result)
    print(table)
    print(json.dumps(result["config"]), f"({result['seconds']:.0f} s)")
    if args.json:
        from humanx_jax.motion import atomic_write

        atomic_write(args.json, lambda tmp: Path(tmp).write_text(json.dumps(result, indent=1)))
    if args.report:
        out = Path(args.report)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.md").write_text(
            f"# Evaluation on the built-in test split\n\n{table}\n\n```\n"
            f"{json.dumps(result['config'], indent=1)}\n```\n")
    return 0

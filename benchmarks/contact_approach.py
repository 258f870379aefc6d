"""Why offered hands are missed: each contact clip of the engagement split, reactor against ground
truth (issue 25, part 3).

For every contact-kind clip of ``python -m eval.engagement``'s split (the same clips, warm-up and
batched planner), one line: the pelvis distance where the planned frames start, its minimum, and
the closest wrists, for the ground-truth reactor and for the planner's, and the planner's pelvis
distance at the frame where the ground truth's hands meet. A clip whose planned pelvis stays far
never walked up; one that comes as close as the truth but keeps its wrists apart did not reach;
"met" is ``eval.engagement.hands_meet`` (wrists within 0.15 m, pelvises at least 0.3 m apart).

    PYTHONPATH=. python benchmarks/contact_approach.py [--checkpoint C] [--contact-guidance 0.08
        --contact-root 0 --contact-iters 20] [--noisy] [--seed 0] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main(argv=None) -> int:
    from eval import engagement as E
    from eval import sweep
    from humanx_jax import skeleton as S
    from humanx_jax.checkpoint import default_planner_path
    from humanx_jax.data import noise
    from humanx_jax.config import add_contact_guidance_args, contact_setting

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--max-clips", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noisy", action="store_true", help="plan from the noisy copy of the actor")
    add_contact_guidance_args(p)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)

    planner, params, stats, _ = sweep.load_model(a.checkpoint or default_planner_path(),
                                                 contact_setting(a))
    test = E.load_split(2400, 0, 150, a.max_clips, 1, None)
    actor, gt, kinds = test["actor"], test["reactor"], test["kinds"]
    inp = noise.noisy_copy(actor, 0, noise.CameraNoise()) if a.noisy else actor
    text = sweep.prompt_embeddings(planner, test["texts"],
                                   sweep.prompt_texts(planner, test["texts"]))
    has = np.array([1.0 if t else 0.0 for t in test["texts"]], np.float32)
    warm = sweep.warmup_poses(inp, S.warmup_distance(planner.cfg))
    reactor, _ = sweep.batched_react(planner, params, stats, inp, text, has, seed=a.seed,
                                     warmup=warm)
    h = planner.h
    pg, pr = E.pelvis_gaps(gt, actor, h), E.pelvis_gaps(reactor, actor, h)
    wg, wr = E.wrist_gaps(gt, actor, h), E.wrist_gaps(reactor, actor, h)
    met = E.hands_meet(reactor, actor, h)
    rows = []
    for i, kind in enumerate(kinds):
        if kind not in E.CONTACT_KINDS:
            continue
        meet = int(np.argmin(wg[i]))
        rows.append({"clip": i, "kind": kind,
                     "gt_start_m": float(pg[i, 0]), "gt_closest_m": float(pg[i].min()),
                     "gt_wrists_m": float(wg[i].min()),
                     "start_m": float(pr[i, 0]), "closest_m": float(pr[i].min()),
                     "wrists_m": float(wr[i].min()), "at_gt_meet_m": float(pr[i, meet]),
                     "met": bool(met[i])})
    print(f"{'clip':>4} {'kind':12} {'truth: start':>12} {'closest':>7} {'wrists':>6} | "
          f"{'plan: start':>11} {'closest':>7} {'wrists':>6} {'at truth meet':>13}")
    for r in rows:
        print(f"{r['clip']:4d} {r['kind']:12} {r['gt_start_m']:12.2f} {r['gt_closest_m']:7.2f} "
              f"{r['gt_wrists_m']:6.2f} | {r['start_m']:11.2f} {r['closest_m']:7.2f} "
              f"{r['wrists_m']:6.2f} {r['at_gt_meet_m']:13.2f}")
    far = [r for r in rows if r["closest_m"] > r["gt_closest_m"] + 0.2]
    near_apart = [r for r in rows if r not in far and not r["met"]]
    into = [r for r in rows if r["closest_m"] < E.APART]
    summary = {"clips": len(rows), "met": sum(r["met"] for r in rows),
               "stayed_far": len(far), "close_but_apart": len(near_apart),
               "into_actor": len(into)}
    print(json.dumps(summary))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "summary": summary, "noisy": a.noisy, "seed": a.seed,
                       "contact_guidance": planner.cfg.diffusion.contact_guidance,
                       "contact_root": planner.cfg.diffusion.contact_root,
                       "contact_iters": planner.cfg.diffusion.contact_iters}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

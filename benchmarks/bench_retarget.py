"""Benchmark of the H1 retargeting (envs/retarget.py) against the issue-28 bars, and against mink.

    python benchmarks/bench_retarget.py [--cmu DIR] [--window 90] [--batch 0] [--repeats 3]
                                        [--mink-frames 300] [--json OUT.json]

What it measures (one table, also written as JSON with ``--json``):

- accuracy on the CMU captures (``../shared/data/cmu/iclone/*.bvh`` loaded with
  ``humanx_jax.data.bvh.load_bvh``; the built-in synthetic clips if the folder is absent):
  every clip cut into windows of ``--window`` frames (the last window ends at the clip's end;
  frames already covered and the padding of clips shorter than a window are not counted), each
  window retargeted from a cold start, all windows in one ``jit(vmap(retarget))`` call. Mean and
  95th percentile keypoint error after scaling (m; distance to the scaled human keypoints,
  see envs/retarget.py), per keypoint, joint-limit violations, foot height and skating (and
  the scaled person's own skating by the same rule, for reference);
- throughput: frames/s of that batched call after compilation (best of ``--repeats``), on
  whatever backend JAX runs on. ``--batch B`` times B windows instead of the CMU set (the
  windows repeated; for the GPU bar, e.g. ``--batch 4096``); 0 times the CMU set itself;
- mink (``pip install mink``; skipped if absent): differential IK on the same robot keypoints
  (one mink ``FrameTask`` per keypoint, the same targets, position only, a small posture task,
  ``ConfigurationLimit``, daqp, warm-started frame to frame) on the first ``--mink-frames`` frames
  of the CMU set: its keypoint error, violations, foot metrics and frames/s in one process, and
  ours on the same frames.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_CMU = ROOT.parent / "shared" / "data" / "cmu" / "iclone"


def load_clips(cmu_dir: Path, limit: int = 0):
    """-> (list of (name, joints (T, 22, 3))), source description)."""
    if cmu_dir.is_dir() and sorted(cmu_dir.glob("*.bvh")):
        from humanx_jax.data.bvh import load_bvh
        files = sorted(cmu_dir.glob("*.bvh"))
        if limit:
            files = files[:limit]
        return [(f.stem, load_bvh(f).joints) for f in files], f"CMU captures in {cmu_dir}"
    from humanx_jax.data import synth
    kinds = synth.KINDS[: (limit or 6)]
    clips = [(f"synth_{k}", synth.generate_clip(k, i).reactor.joints) for i, k in enumerate(kinds)]
    return clips, "built-in synthetic clips (humanx_jax.data.synth): no CMU folder"


def make_windows(clips, window: int):
    """Cut clips into windows. -> (joints (N, window, 22, 3), mask (N, window) of counted
    frames, owner (N,) clip index)."""
    out, mask, owner = [], [], []
    for c, (_, j) in enumerate(clips):
        T = len(j)
        if T < window:
            pad = np.concatenate([j, np.repeat(j[-1:], window - T, 0)], 0)
            m = np.arange(window) < T
            out.append(pad), mask.append(m), owner.append(c)
            continue
        starts = list(range(0, T - window + 1, window))
        covered = starts[-1] + window
        for s in starts:
            out.append(j[s:s + window]), mask.append(np.ones(window, bool)), owner.append(c)
        if covered < T:
            s = T - window
            out.append(j[s:]), mask.append(np.arange(s, T) >= covered), owner.append(c)
    return (np.stack(out).astype(np.float32), np.stack(mask), np.array(owner))


def target_skate(tj, mask, fps: float = 30.0, contact_height: float = 0.03) -> float:
    """The scaled person's own foot skating, measured like RT.foot_metrics' robot skating: mean
    ground speed (m/s) of each foot's ankle-toe midpoint over consecutive frames where the
    lower of its heel (ankle over the robot's standing ankle height) and toe (over its 10th
    percentile) is within ``contact_height``. tj: (T, 22, 3) targets; mask: (T,) counted."""
    from envs import retarget as RT
    tj, mask = np.asarray(tj)[mask], None
    heel = tj[:, [7, 8], 2] - RT.robot_ankle_height(RT.default_model())
    toe = tj[:, [10, 11], 2] - np.percentile(tj[:, [10, 11], 2], 10.0)
    low = np.minimum(heel, toe) < contact_height                                # (T, 2)
    mid = 0.5 * (tj[:, [7, 8], :2] + tj[:, [10, 11], :2])                       # (T, 2, 2)
    speed = np.linalg.norm(np.diff(mid, axis=0), axis=-1) * fps
    both = low[1:] & low[:-1]
    return float(speed[both].mean()) if both.any() else 0.0


def time_call(fn, *args, repeats: int = 3) -> float:
    """Best wall time (s) of fn(*args) after one warm-up call."""
    import jax
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def run_mink(targets, max_frames: int, iters: int = 3):
    """envs.retarget.mink_retarget on whole windows of ``targets`` (N, W, 13, 3), the first
    ones until at least ``max_frames`` frames. -> dict ('qpos' (n, W, 26) of the n windows
    solved, 'fps'), or None without mink."""
    from envs import retarget as RT
    try:
        import mink  # noqa: F401
    except ImportError:
        return None
    qs, secs = [], 0.0
    W = targets.shape[1]
    for w in range(len(targets)):
        if len(qs) * W >= max_frames:
            break
        t0 = time.perf_counter()
        q, _ = RT.mink_retarget(targets[w], iters=iters)
        secs += time.perf_counter() - t0
        qs.append(q)
    return {"qpos": np.stack(qs), "fps": len(qs) * W / secs, "iters": iters}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cmu", type=Path, default=DEFAULT_CMU, help="folder of CMU .bvh captures")
    p.add_argument("--limit", type=int, default=0, help="use only the first N clips (0: all)")
    p.add_argument("--window", type=int, default=90, help="frames per retargeted window")
    p.add_argument("--batch", type=int, default=0,
                   help="time this many windows (the CMU windows repeated); 0: the CMU set")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--iters", type=int, default=None, help="Gauss-Newton iterations per frame")
    p.add_argument("--scaling", choices=("height", "bones"), default=None,
                   help="how the person is scaled (envs.retarget.targets; default the config's)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a RetargetConfig number, e.g. --set w_floor=3 (repeatable; a tuple "
                        "field gets the value for every entry)")
    p.add_argument("--mink-frames", type=int, default=300, help="0 skips mink")
    p.add_argument("--mink-iters", type=int, default=3, help="mink solve_ik steps per frame")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)

    import dataclasses

    import jax
    import jax.numpy as jnp

    from envs import retarget as RT

    clips, source = load_clips(args.cmu, args.limit)
    win, mask, owner = make_windows(clips, args.window)
    cfg = RT.RetargetConfig()
    if args.iters is not None:
        cfg = dataclasses.replace(cfg, iters=args.iters)
    for item in args.set:
        k, _, v = item.partition("=")
        if k not in {f.name for f in dataclasses.fields(cfg)} or not v:
            raise SystemExit(f"bench_retarget: --set {item!r}: not a RetargetConfig field")
        old = getattr(cfg, k)
        new = (float(v),) * len(old) if isinstance(old, tuple) else type(old)(float(v))
        cfg = dataclasses.replace(cfg, **{k: new})
    if args.scaling is not None:
        cfg = dataclasses.replace(cfg, scaling=args.scaling)
    kin = RT.default_kinematics()
    # Scale and centre per clip (not per window), so windows of a clip agree.
    scales = np.array([float(RT.scale_for(jnp.asarray(j))) for _, j in clips], np.float32)
    centers = np.stack([j[0, 0, :2] for _, j in clips]).astype(np.float32)
    w_scale, w_center = scales[owner], centers[owner]
    fn = RT.retarget_fn(kin, cfg, batched=True)

    t = time.perf_counter()
    out = jax.block_until_ready(fn(jnp.asarray(win), jnp.asarray(w_scale), jnp.asarray(w_center)))
    compile_s = time.perf_counter() - t
    err = np.asarray(out.error)[mask]                                       # (F, 13)
    qpos = np.asarray(out.qpos)
    viol = RT.limit_violations(kin, qpos[mask])
    if not np.isfinite(qpos).all():
        raise SystemExit("bench_retarget: non-finite qpos in the output")
    model = RT.default_model()
    feet = [RT.foot_metrics(model, qpos[i][mask[i]]) for i in range(len(win))]
    n_frames = int(mask.sum())
    person_skate = float(np.mean([
        target_skate(RT.targets(jnp.asarray(win[i]), w_scale[i], w_center[i], kin, cfg.scaling),
                     mask[i]) for i in range(len(win))]))

    if args.batch:
        reps = int(np.ceil(args.batch / len(win)))
        idx = np.tile(np.arange(len(win)), reps)[: args.batch]
        bj, bs, bc = (jnp.asarray(win[idx]), jnp.asarray(w_scale[idx]),
                      jnp.asarray(w_center[idx]))
        timed_windows = args.batch
    else:
        bj, bs, bc = jnp.asarray(win), jnp.asarray(w_scale), jnp.asarray(w_center)
        timed_windows = len(win)
    best = time_call(fn, bj, bs, bc, repeats=args.repeats)
    fps = timed_windows * args.window / best

    res = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, jax backend "
                   f"{jax.default_backend()} ({jax.devices()[0].device_kind})",
        "command": "python benchmarks/bench_retarget.py " + " ".join(argv or sys.argv[1:]),
        "source": source, "clips": len(clips), "windows": len(win), "window": args.window,
        "frames": n_frames, "iters_first": cfg.iters_first, "iters": cfg.iters,
        "scaling": cfg.scaling, "config": dataclasses.asdict(cfg),
        "scale_range": [float(scales.min()), float(scales.max())],
        "mean_error_m": float(err.mean()), "p95_error_m": float(np.percentile(err, 95)),
        "max_frame_mean_error_m": float(err.mean(1).max()),
        "per_keypoint_m": dict(zip(RT.KEYPOINT_NAMES, err.mean(0).round(4).tolist())),
        "limit_violations": viol,
        "min_foot_z_m": min(f["min_foot_z"] for f in feet),
        "mean_low_foot_z_m": float(np.mean([f["mean_low_foot_z"] for f in feet])),
        "skate_m_s": float(np.mean([f["skate"] for f in feet])),
        "person_skate_m_s": person_skate,
        "compile_plus_first_call_s": compile_s,
        "timed_windows": timed_windows, "timed_frames": timed_windows * args.window,
        "best_call_s": best, "frames_per_s": fps,
    }

    if args.mink_frames:
        mk = run_mink(np.asarray(out.targets), args.mink_frames, args.mink_iters)
        if mk is None:
            res["mink"] = "not installed"
        else:
            n = len(mk["qpos"])
            m_ = mask[:n]
            mkp = np.asarray(RT.keypoints_from_qpos(kin, jnp.asarray(mk["qpos"], jnp.float32)))
            merr = np.linalg.norm(mkp - np.asarray(out.targets)[:n], axis=-1)[m_]
            ours = np.asarray(out.error)[:n][m_]
            mf = [RT.foot_metrics(model, mk["qpos"][i][m_[i]]) for i in range(n)]
            of = feet[:n]
            avg = lambda fs: {k: (min if k == "min_foot_z" else np.mean)(  # noqa: E731
                [f[k] for f in fs]) for k in fs[0]}
            res["mink"] = {
                "windows": n, "frames": int(m_.sum()), "iters_per_frame": mk["iters"],
                "frames_per_s": mk["fps"],
                "mean_error_m": float(merr.mean()), "ours_mean_error_m": float(ours.mean()),
                "per_keypoint_m": dict(zip(RT.KEYPOINT_NAMES, merr.mean(0).round(4).tolist())),
                "ours_per_keypoint_m": dict(zip(RT.KEYPOINT_NAMES,
                                                ours.mean(0).round(4).tolist())),
                "limit_violations": RT.limit_violations(kin, mk["qpos"][m_], tol=1e-3),
                "foot": {k: float(v) for k, v in avg(mf).items()},
                "ours_foot": {k: float(v) for k, v in avg(of).items()},
            }

    print_table(res)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return res


def print_table(r: dict) -> None:
    rows = [
        ("source", r["source"]),
        ("clips / windows / frames", f"{r['clips']} / {r['windows']} x {r['window']} / "
                                     f"{r['frames']}"),
        ("iterations (first frame / per frame)", f"{r['iters_first']} / {r['iters']}"),
        ("scaling", r["scaling"]),
        ("scale range", "%.3f-%.3f" % tuple(r["scale_range"])),
        ("mean keypoint error after scaling (bar <= 5 cm)", f"{100 * r['mean_error_m']:.2f} cm"),
        ("p95 keypoint error", f"{100 * r['p95_error_m']:.2f} cm"),
        ("limit violations (bar: none)", str(r["limit_violations"])),
        ("lowest foot point / mean lower-foot height", f"{100 * r['min_foot_z_m']:.2f} cm / "
                                                       f"{100 * r['mean_low_foot_z_m']:.2f} cm"),
        ("foot skating (contact < 3 cm)", f"{r['skate_m_s']:.3f} m/s"),
        ("  the scaled person's own, same rule", f"{r['person_skate_m_s']:.3f} m/s"),
        ("compile + first call", f"{r['compile_plus_first_call_s']:.1f} s"),
        (f"frames/s ({r['timed_windows']} windows batched)", f"{r['frames_per_s']:,.0f}"),
    ]
    for k, v in r["per_keypoint_m"].items():
        rows.append((f"  {k}", f"{100 * v:.2f} cm"))
    mk = r.get("mink")
    if isinstance(mk, dict):
        rows += [
            (f"mink: frames / steps per frame", f"{mk['frames']} / {mk['iters_per_frame']}"),
            ("mink frames/s (one process)", f"{mk['frames_per_s']:,.1f}"),
            ("mink / ours mean keypoint error (same frames)",
             f"{100 * mk['mean_error_m']:.2f} / {100 * mk['ours_mean_error_m']:.2f} cm"),
            ("mink limit violations (> 1e-3 rad)", str(mk["limit_violations"])),
            ("mink / ours lowest foot point",
             f"{100 * mk['foot']['min_foot_z']:.2f} / {100 * mk['ours_foot']['min_foot_z']:.2f}"
             " cm"),
            ("mink / ours skating", f"{mk['foot']['skate']:.3f} / {mk['ours_foot']['skate']:.3f}"
                                    " m/s"),
        ]
        for k in mk["per_keypoint_m"]:
            rows.append((f"  {k} mink / ours", f"{100 * mk['per_keypoint_m'][k]:.2f} / "
                                               f"{100 * mk['ours_per_keypoint_m'][k]:.2f} cm"))
    elif mk is not None:
        rows.append(("mink", mk))
    w = max(len(k) for k, _ in rows)
    print(f"{'H1 retargeting':<{w}}  value")
    print("-" * (w + 30))
    for k, v in rows:
        print(f"{k:<{w}}  {v}")


if __name__ == "__main__":
    main()

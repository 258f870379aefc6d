"""``humanx data synth | convert | check``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

MOTION_SUFFIXES = {".bvh", ".npz", ".npy", ".h5", ".hdf5"}


def roundtrip_error(reactor, actor, window: int = 60, stride: int = 30, cfg=None) -> float:
    """Largest |recover(canonicalise(w)) - w| in metres over sliding windows of ``window`` frames.

    reactor, actor: (T, 22, 3). Windows shorter than the clip are padded by the clip itself.
    """
    import jax
    import jax.numpy as jnp

    from humanx_jax import representation as rep
    from humanx_jax.config import RepresentationConfig

    cfg = cfg or RepresentationConfig()
    T = reactor.shape[0]
    window = min(window, T)
    starts = list(range(0, T - window + 1, stride)) or [0]
    r = np.stack([reactor[s:s + window] for s in starts])
    a = np.stack([actor[s:s + window] for s in starts])

    @jax.jit
    def err(r, a):
        z, tr = rep.canonicalise(r, a, None, cfg)
        rr, aa = rep.recover_joints(z, tr, cfg=cfg)
        return jnp.maximum(jnp.abs(rr - r).max(), jnp.abs(aa - a).max())

    return float(err(jnp.asarray(r), jnp.asarray(a)))


def check_item(item) -> dict:
    """Summary of a Motion or Interaction (per person) with the representation round-trip error."""
    from humanx_jax.data.ops import motion_summary
    from humanx_jax.motion import Interaction

    if isinstance(item, Interaction):
        out = {"name": item.name, "people": 2, "text": list(item.text)}
        for role in ("actor", "reactor"):
            out[role] = motion_summary(getattr(item, role))
        reactor, actor = item.reactor.joints, item.actor.joints
        out["min_pelvis_distance_m"] = float(np.min(np.linalg.norm(
            reactor[:, 0, :2] - actor[:, 0, :2], axis=-1)))
    else:
        out = {"name": item.name, "people": 1, **motion_summary(item)}
        reactor = item.joints
        # A single person is checked as the reactor against a copy of itself 1.5 m away.
        actor = reactor + np.array([1.5, 0.0, 0.0], np.float32)
    out["roundtrip_error_m"] = roundtrip_error(reactor, actor)
    return out


def _files(path: Path):
    if path.is_dir():
        found = sorted(p for p in path.rglob("*") if p.suffix.lower() in MOTION_SUFFIXES
                       and p.name != "stats.npz")
        if not found:
            raise FileNotFoundError(
                f"{path}: no motion files ({', '.join(sorted(MOTION_SUFFIXES))})")
        return found
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    return [path]


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def load_with_repairs(path, **kw):
    """``load_any(path, **kw)`` and what the loader repaired on the way.

    -> (item or None, report): report has ``discontinuities`` (list of dicts: ``source``,
    ``frame`` (first frame after the jump, the file's own numbering at its own ``fps``),
    ``distance_m``, ``bound_m``, ``fps``, ``action`` ("trimmed", "interpolated" or "error"),
    ``frames`` [first, last] handled), ``trimmed_missing`` (frames without the person that were
    trimmed: ``source``, ``frames``) and, when the load failed on a discontinuity, ``error``
    (the message; item is None). Other warnings are passed on; other errors propagate.
    """
    import warnings

    from humanx_jax.data import ops
    from humanx_jax.data.loaders import load_any

    report = {"discontinuities": [], "trimmed_missing": []}
    item = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            item = load_any(path, **kw)
        except ops.DiscontinuityError as e:
            report["error"] = str(e)
            report["discontinuities"].append({
                "source": str(path), "frame": e.frame, "distance_m": round(e.distance, 4),
                "action": "error"})
    for w in caught:
        if isinstance(w.message, ops.FrameRepairWarning):
            for ev in w.message.events:
                if ev["kind"] == "discontinuity":
                    report["discontinuities"].append(
                        {"source": w.message.source,
                         **{k: v for k, v in ev.items() if k != "kind"}})
                elif ev["kind"] == "missing":
                    report["trimmed_missing"].append({"source": w.message.source,
                                                      "frames": ev["frames"]})
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return item, report


def _discontinuity_line(d: dict) -> str:
    line = f"frame {d['frame']}: {d['distance_m']:.3g} m"
    if "bound_m" in d:
        line += f" (bound {d['bound_m']:.3g} m per frame at {d['fps']:g} fps)"
    if d["action"] != "error":
        a, b = d["frames"]
        line += f" -> {d['action']} " + (f"frame {a}" if a == b else f"frames {a}..{b}")
    else:
        line += " -> not loaded"
    return f"{line}  [{d['source']}]"


def cmd_check(args):
    root = Path(args.path)
    if (root / "index.json").exists():
        return _check_synth_folder(root, args)
    rows = []
    kw = {"clip": args.clip} if getattr(args, "clip", None) else {}
    for f in _files(root):
        item, report = load_with_repairs(f, format=args.format, fps=args.fps, **kw)
        row = {"file": str(f)}
        if item is not None:
            row.update(check_item(item))
        row.update(report)
        rows.append(row)
    failed = [r for r in rows if "error" in r]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 1 if failed else 0
    for r in rows:
        print(r["file"])
        for k, v in r.items():
            if k in ("file", "name", "discontinuities", "trimmed_missing"):
                continue
            if isinstance(v, dict):
                print(f"  {k}: " + ", ".join(f"{kk}={_fmt(vv)}" for kk, vv in v.items()))
            else:
                print(f"  {k}: {_fmt(v)}")
        print(f"  discontinuities: {len(r['discontinuities']) or 'none'}")
        for d in r["discontinuities"]:
            print(f"    {_discontinuity_line(d)}")
        for m in r["trimmed_missing"]:
            a, b = m["frames"]
            print(f"  trimmed (no person): frames {a}..{b}  [{m['source']}]")
    done = [r["roundtrip_error_m"] for r in rows if "roundtrip_error_m" in r]
    n_disc = sum(len(r["discontinuities"]) for r in rows)
    summary = f"{len(rows)} file(s); {n_disc} discontinuit{'y' if n_disc == 1 else 'ies'}"
    if done:
        summary += f"; worst round-trip error {max(done):.2e} m"
    if failed:
        summary += f"; {len(failed)} not loadable (a discontinuity that cannot be repaired)"
    print(summary)
    return 1 if failed else 0


def _check_synth_folder(root: Path, args):
    """A folder written by ``humanx data synth``: per-kind physical measures plus round trip."""
    from humanx_jax.data import synth
    from humanx_jax.motion import load_npz

    index = json.loads((root / "index.json").read_text())
    clips = [load_npz(root / "clips" / f"{c['name']}.npz") for c in index["clips"]]
    report = synth.dataset_report(clips)
    worst = max(roundtrip_error(c.reactor.joints, c.actor.joints) for c in clips[:50])
    out = {"clips": len(clips), "per_kind": report, "roundtrip_error_m (first 50 clips)": worst}
    print(json.dumps(out, indent=1, default=float) if args.json else _table(out))
    return 0


def _table(out) -> str:
    lines = [f"clips: {out['clips']}"]
    per = out["per_kind"]
    if isinstance(per, dict):
        for kind, vals in per.items():
            vals_s = (", ".join(f"{k}={_fmt(v)}" for k, v in vals.items())
                      if isinstance(vals, dict) else _fmt(vals))
            lines.append(f"  {kind}: {vals_s}")
    for k, v in out.items():
        if k not in ("clips", "per_kind"):
            lines.append(f"{k}: {_fmt(v)}")
    return "\n".join(lines)


def cmd_convert(args):
    from humanx_jax.data.loaders import load_any
    from humanx_jax.motion import save_npz

    kw = {"smplx_model": args.smplx_model, "clip": args.clip}
    item = load_any(args.src, format=args.format, fps=args.fps,
                    **{k: v for k, v in kw.items() if v is not None})
    save_npz(args.out, item)
    n = item.num_frames
    print(f"wrote {args.out}: {n} frames at 30 fps "
          f"({'two people' if hasattr(item, 'actor') else 'one person'})")
    return 0


def dataset_stats(interactions, batches: int = 8, cfg=None) -> dict:
    """Feature statistics (mean, group-pooled std) over ground-truth windows of h+k frames.

    Rotations are derived from positions, as the planner derives them in training and online.
    """
    import numpy as np

    from humanx_jax.config import RepresentationConfig
    from humanx_jax.data import windows

    cfg = cfg or RepresentationConfig()
    ds = windows.DatasetArrays.from_interactions(interactions)
    sampler = windows.WindowSampler(ds, cfg.history, cfg.future, 1, 256, seed=0, split=None)
    win = cfg.history + cfg.future

    def gen():
        for i in range(min(batches, sampler.batches_per_epoch)):
            b = sampler.batch(i)
            z, _ = windows.featurise_windows(b["reactor"][:, :win], b["actor"][:, :win], None, cfg)
            yield np.asarray(z)

    return windows.compute_stats(gen())


def cmd_synth(args):
    from humanx_jax.data import synth, windows
    from humanx_jax.motion import load_npz

    out = Path(args.out)
    synth.write_dataset(out, args.n, args.seed, progress=True)
    index = json.loads((out / "index.json").read_text())
    clips = index["clips"]
    train = [load_npz(out / "clips" / f"{c['name']}.npz") for c in clips if c["split"] == "train"]
    if train:
        windows.save_stats(out / "stats.npz", dataset_stats(train))
    splits = {s: sum(c["split"] == s for c in clips) for s in ("train", "val", "test")}
    frames = sum(c["frames"] for c in clips)
    kinds = sorted({c["kind"] for c in clips})
    print(f"wrote {len(clips)} clips ({frames} frames, {frames / 30 / 60:.1f} min) to {out}")
    print(f"splits: {splits}; kinds ({len(kinds)}): {', '.join(kinds)}")
    if train:
        print(f"feature statistics of the train split: {out / 'stats.npz'}")
    return 0

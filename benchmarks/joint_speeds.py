"""Joint-speed distributions: built-in set version 1 and 2 against the CMU captures (issue 25).

Speed = |x[t+1] - x[t]| * 30 for every joint of every frame (both people of a built-in clip; the
one person of a CMU trial, loaded with ``humanx_jax.data.loaders.load_any`` at 30 fps).

    PYTHONPATH=. python benchmarks/joint_speeds.py --clips 90 --png docs/joint_speeds.png \
        --json docs/joint_speeds.json
"""

from __future__ import annotations

import argparse
import glob
import json
import time
import warnings
from pathlib import Path

import numpy as np

QUANTILES = (10, 25, 50, 75, 90, 99)


def speeds(joints: np.ndarray, fps: float = 30.0) -> np.ndarray:
    """joints: (T, 22, 3) -> ((T-1) * 22,) joint speeds (m/s)."""
    return (np.linalg.norm(np.diff(joints, axis=0), axis=-1) * fps).ravel()


def builtin(n: int, seed: int, version: int) -> np.ndarray:
    from humanx_jax.data import synth

    clips = synth.generate_dataset(n, seed, version)
    return np.concatenate([np.concatenate([speeds(c.actor.joints), speeds(c.reactor.joints)])
                           for c in clips])


def cmu(folder: str):
    from humanx_jax.data.loaders import load_any

    out, per_trial = [], {}
    for f in sorted(glob.glob(str(Path(folder) / "*.bvh"))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = load_any(f)
        m = m if hasattr(m, "joints") else m.actor
        s = speeds(m.joints, m.fps)
        per_trial[Path(f).stem] = float(np.median(s))
        out.append(s)
    return np.concatenate(out), per_trial


def summary(v: np.ndarray) -> dict:
    out = {f"p{q}": float(np.percentile(v, q)) for q in QUANTILES}
    out["share_above_1mps"] = float(np.mean(v > 1.0))
    out["samples"] = int(len(v))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--clips", type=int, default=90)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cmu", default="../shared/data/cmu/iclone")
    p.add_argument("--png", default="docs/joint_speeds.png")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    t0 = time.time()
    sets = {"built-in v1 (default)": builtin(a.clips, a.seed, 1),
            "built-in v2 (data.synthetic_version=2)": builtin(a.clips, a.seed, 2)}
    cm, per_trial = cmu(a.cmu)
    sets[f"CMU iClone ({len(per_trial)} trials)"] = cm
    result = {name: summary(v) for name, v in sets.items()}
    result["cmu_trial_medians"] = per_trial
    result["config"] = {"clips": a.clips, "seed": a.seed, "seconds": time.time() - t0}
    for name, s in result.items():
        if name.startswith(("built", "CMU")):
            print(f"{name}: median {s['p50']:.3f} m/s, p90 {s['p90']:.3f}, p99 {s['p99']:.3f}, "
                  f"share > 1 m/s {s['share_above_1mps']:.3f}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.linspace(-3, 1, 41)          # log10 (m/s); below 1 mm/s counts in the first bin
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for (name, v), color in zip(sets.items(), ("C0", "C1", "k")):
        x = np.log10(np.clip(v, 10 ** -2.999, 9.99))
        ax.hist(x, bins=edges, weights=np.full(len(x), 1.0 / len(x)), histtype="step", lw=2,
                color=color, label=f"{name}: median {np.median(v):.2f} m/s")
        ax.axvline(np.log10(np.median(v)), color=color, ls=":", lw=1)
        q = np.sort(v)
        ax2.plot(np.log10(np.clip(q, 1e-3, 10)), np.arange(1, len(q) + 1) / len(q), color=color,
                 lw=2, label=name)
    for a_ in (ax, ax2):
        a_.set_xlabel("log10 joint speed (m/s; 30 fps differences, all 22 joints; <= -3: still)")
    ax.set_ylabel("share of joint-frames per bin")
    ax2.set_ylabel("cumulative share")
    ax2.grid(alpha=0.3)
    ax.set_title("Joint speeds: built-in v1 (before), v2 (after), CMU")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    Path(a.png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.png, dpi=90)
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=1) + "\n")
    print(f"{a.png} ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

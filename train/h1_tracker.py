"""The Unitree H1 reactor's training data for ``humanx train tracker --set tracker.robot=h1``.

:func:`build_libraries` is ``train.tracker.build_libraries`` for the robot: the built-in set's
reactor clips (with their actors) and the CMU captures not held out, retargeted onto the H1 by
``envs.retarget`` in batches (``envs.h1_tracking.build``), as :class:`envs.h1_tracking.
RobotMotionLib` s; held out: the built-in set's val clips and the held-out CMU trials.

Retargeting ~100k frames takes minutes on a small CPU, so the pair is cached in
``data.cache_dir/tracker_h1_<key>/`` (``train.npz``, ``heldout.npz``, ``h1_key.json``); the key
covers the built-in set's size and seed, the CMU files' names and sizes, the held-out names and
``envs.h1_tracking.LIB_VERSION``. Such a folder is also a *prebuilt* library: pass it as
``tracker.cmu_dir`` (it has ``h1_key.json``) and it is loaded as it is, after checking that it was
built for the config's ``synthetic_clips``, ``data.synthetic_seed`` and ``cmu_holdout`` -- so it
travels to a GPU machine without the captures.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

KEY_FILE = "h1_key.json"


def _want(cfg) -> dict:
    from envs import h1_tracking as HT

    tc = cfg.tracker
    return {"synthetic_clips": int(tc.synthetic_clips), "seed": int(cfg.data.synthetic_seed),
            "synthetic_version": int(cfg.data.synthetic_version),
            "holdout": sorted(tc.cmu_holdout), "version": HT.LIB_VERSION}


def _load(folder: Path):
    from envs import h1_tracking as HT

    info = json.loads((folder / KEY_FILE).read_text()).get("info", {})
    return HT.load_lib(folder / "train.npz"), HT.load_lib(folder / "heldout.npz"), info


def build_libraries(cfg):
    """(train_lib, heldout_lib, info) RobotMotionLibs for the H1 tracker (module docstring)."""
    from envs import h1_tracking as HT
    from humanx_jax.data import synth
    from humanx_jax.data.loaders import load_bvh_split

    tc = cfg.tracker
    want = _want(cfg)
    root = Path(tc.cmu_dir) if tc.cmu_dir else None
    if root is not None and (root / KEY_FILE).exists():
        got = json.loads((root / KEY_FILE).read_text())
        if {k: got.get(k) for k in want} != want:
            raise ValueError(f"{root}: H1 library built for "
                             f"{ {k: got.get(k) for k in want} }, config wants {want}")
        return _load(root)
    files = sorted(root.glob("*.bvh")) if root is not None and root.is_dir() else []
    files_key = "|".join(f"{f.name}:{f.stat().st_size}" for f in files)
    key = hashlib.sha1(f"{files_key}|{want}".encode()).hexdigest()[:12]
    cached = Path(cfg.data.cache_dir) / f"tracker_h1_{key}" if cfg.data.cache_dir else None
    if cached is not None and (cached / KEY_FILE).exists():
        return _load(cached)

    clips = synth.generate_dataset(tc.synthetic_clips, cfg.data.synthetic_seed,
                                   cfg.data.synthetic_version, splits=("train", "val"))
    syn_train = [c for c in clips if synth.split_of(c) == "train"]
    syn_val = [c for c in clips if synth.split_of(c) == "val"]
    cmu_train, cmu_held = load_bvh_split(tc.cmu_dir, tuple(tc.cmu_holdout)) if files else ([], [])
    if not syn_val and not cmu_held:
        raise ValueError("no held-out clips for the H1 tracker's evaluation "
                         "(raise tracker.synthetic_clips)")
    two = syn_train + syn_val
    one = cmu_train + cmu_held
    # one batched retargeting of everything, then the two libraries
    lib = HT.build([c.reactor.joints for c in two] + [m.joints for m in one],
                   [c.actor.joints for c in two] + [None] * len(one),
                   [c.name or f"interaction {i}" for i, c in enumerate(two)]
                   + [m.name for m in one])
    n_st, n_sv, n_ct = len(syn_train), len(syn_val), len(cmu_train)
    train_idx = list(range(n_st)) + list(range(n_st + n_sv, n_st + n_sv + n_ct))
    held_idx = list(range(n_st, n_st + n_sv)) + list(range(n_st + n_sv + n_ct, len(two) + len(one)))
    if not train_idx:
        raise ValueError("no training clips for the H1 tracker (raise tracker.synthetic_clips)")
    train, held = HT.select(lib, train_idx), HT.select(lib, held_idx)
    info = dict(robot="h1", synthetic_train=n_st, synthetic_val=n_sv,
                cmu_train=[m.name for m in cmu_train], cmu_heldout=[m.name for m in cmu_held],
                retarget_error_mm=round(1000.0 * float(lib.error.mean()), 2))
    if cached is not None:
        HT.save_lib(train, cached / "train.npz")
        HT.save_lib(held, cached / "heldout.npz")
        (cached / KEY_FILE).write_text(json.dumps(dict(want, info=info, source=str(root or ""),
                                                       files=len(files))))
    return train, held, info


def env_kind():
    """(env class, observation size, action size) of the H1 tracker."""
    from envs import h1_tracking as HT

    return HT.H1TrackingEnv, HT.OBS_SIZE, HT.ACTION_SIZE

"""``humanx react``: the main job — an actor motion in, the planned reactor out (npz, video)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parent / "assets"
DEFAULT_PLANNER = ASSETS / "planner"


def default_planner_path() -> Path:
    if not DEFAULT_PLANNER.exists():
        raise FileNotFoundError(
            f"no planner checkpoint at {DEFAULT_PLANNER}; train one with `humanx train planner` "
            "and pass --checkpoint RUN/checkpoints")
    return DEFAULT_PLANNER


def load_online_planner(checkpoint=None, seed: int = 0):
    """(OnlinePlanner, meta) from a checkpoint folder (default: the shipped planner)."""
    from humanx_jax.planner.online import OnlinePlanner
    from humanx_jax.text import TextEncoder
    from train.planner import load_planner

    path = Path(checkpoint) if checkpoint else default_planner_path()
    planner, params, stats, meta = load_planner(path)
    enc = TextEncoder.load(planner.cfg.text.encoder, max_length=planner.cfg.text.max_length)
    if enc.dim != planner.cfg.denoiser.text_dim:
        raise ValueError(f"text encoder dim {enc.dim} != the planner's {planner.cfg.denoiser.text_dim}")
    return OnlinePlanner(planner, params, stats, enc.embed, seed=seed), meta


def cmd_react(args):
    from humanx_jax.data.loaders import load_actor
    from humanx_jax.motion import Interaction, Motion, save_npz

    actor = load_actor(args.actor, fps=args.fps)
    joints = actor.joints if args.frames is None else actor.joints[: args.frames]
    online, _ = load_online_planner(args.checkpoint, args.seed)
    t0 = time.time()
    out = online.react(joints, args.text or None, progress=True)
    seconds = time.time() - t0
    text = (args.text,) if args.text else ()
    inter = Interaction(Motion(joints, name=actor.name, text=text),
                        Motion(out["reactor"], rotations=out["reactor_rot"], text=text,
                               name="reactor"), text=text, name=f"{actor.name}_react")
    save_npz(args.out, inter)
    n_win = len(out["plan_starts"])
    print(f"wrote {args.out}: {len(joints)} frames, {n_win} planner windows in {seconds:.1f} s "
          f"({1000 * seconds / max(n_win, 1):.0f} ms/window incl. first compile)")
    if args.video:
        from humanx_jax.viz import interaction_video

        interaction_video(args.video, joints, out["reactor"], caption=args.text or "(no prompt)")
        print(f"wrote {args.video}")
    summary = {"frames": int(len(joints)), "windows": n_win, "seconds": seconds,
               "min_pelvis_distance_m": float(np.min(np.linalg.norm(
                   joints[:, 0, :2] - out["reactor"][:, 0, :2], axis=-1)))}
    print(json.dumps(summary))
    return 0

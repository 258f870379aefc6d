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


def builtin_example(kind: str = "handshake", seed: int = 7):
    """A two-person clip of the built-in procedural set (its actor drives the demo)."""
    from humanx_jax.data import synth

    return synth.generate_clip(kind, seed)


def cmd_demo(args):
    """Generate a built-in actor motion, plan the reactor with the shipped planner, write
    ``OUT/demo.npz`` and ``OUT/demo.mp4`` and print a summary."""
    from humanx_jax.data.commands import check_item
    from humanx_jax.motion import Interaction, Motion, save_npz

    out = Path(args.out)
    clip = builtin_example(args.kind, args.seed)
    prompt = args.text if args.text is not None else (clip.text[0] if clip.text else None)
    online, meta = load_online_planner(args.checkpoint, args.seed)
    t0 = time.time()
    res = online.react(clip.actor.joints, prompt, progress=True)
    seconds = time.time() - t0
    text = (prompt,) if prompt else ()
    inter = Interaction(clip.actor, Motion(res["reactor"], rotations=res["reactor_rot"],
                                           name="reactor"), text=text, name=f"demo_{args.kind}")
    save_npz(out / "demo.npz", inter)
    print(f"built-in example: {args.kind} (seed {args.seed}), {clip.num_frames} frames; "
          f"prompt: {prompt!r}")
    print(f"planned {len(res['plan_starts'])} windows in {seconds:.1f} s -> {out / 'demo.npz'}")
    summary = check_item(inter)
    r = summary["reactor"]
    print(f"reactor: height {r['height']:.2f} m, lowest foot {1000 * r['lowest_foot']:.0f} mm, "
          f"skating {r['skating_mm']:.1f} mm/frame; closest pelvis distance "
          f"{summary['min_pelvis_distance_m']:.2f} m")
    if not args.no_video:
        from humanx_jax.viz import interaction_video

        interaction_video(out / "demo.mp4", clip.actor.joints, res["reactor"],
                          caption=prompt or "(no prompt)", every=2)
        print(f"video: {out / 'demo.mp4'} (actor blue, reactor red)")
    return 0

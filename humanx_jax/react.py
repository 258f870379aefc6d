"""``humanx react``: the main job — an actor motion in, the reactor out (npz, video, metrics).

Two modes. **Physics** (``--physics``; the default when a tracker checkpoint is present, i.e.
``humanx_jax/assets/tracker`` exists or ``--tracker`` is given): the actor drives the one
interaction step (:mod:`humanx_jax.interaction`: planner every ``--replan-every`` frames, tracker
policy, MJX humanoid), the reactor is the simulated humanoid, the video comes from MuJoCo's
offscreen renderer (:mod:`humanx_jax.render`) and ``OUT.physics.json`` next to the npz holds the
physics metrics (penetration, floating, skating, interpenetration volume with the actor, tracking
error against the plan, physics events), for the simulated reactor and, for comparison, for the
kinematic plan. **Kinematic** (``--no-physics``, or no tracker): the planner's output is the
reactor (Algorithm 1, a new window every k frames), video drawn with matplotlib.

**Robot** (``--robot h1``): the planner's human reaction is retargeted onto the Unitree H1
(:mod:`humanx_jax.robot`) and, with ``--physics`` (the shipped H1 policy) or ``--robot-tracker
PATH|shipped``, simulated on MJX; otherwise the robot is the retargeted kinematic qpos
(``robot.KINEMATIC_NOTE``, the default for the robot). The npz holds the robot's qpos and
keypoints (``robot.NPZ_KEYS``), the video the H1's meshes next to the actor
(:func:`humanx_jax.render.robot_video`).

Before either, the capture's floor and up direction are estimated over the whole capture and
the actor moved so that its floor is at z = 0 and its up is +Z (``--calibration``, default
``auto``; ``off`` keeps it as loaded; :func:`calibrate_actor`); the line printed says what was
done, and the output npz holds the moved actor.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")   # before anything imports mujoco (offscreen video)

from humanx_jax.checkpoint import (ASSETS, DEFAULT_PLANNER, DEFAULT_TRACKER,  # noqa: F401
                                   TRACKER_ENV, default_planner_path, default_tracker_path,
                                   use_physics)
from humanx_jax.config import DEFAULT_REPLAN_EVERY, contact_setting
from humanx_jax.planner.checkpoint import load_online_planner  # noqa: F401


def react_physics(actor, prompt, checkpoint=None, tracker=None, replan_every=DEFAULT_REPLAN_EVERY,
                  seed: int = 0, contact_guidance: float | dict | None = None) -> dict:
    """Run the jit-compiled interaction (planner + tracker + MJX) over an actor sequence.

    actor: (T, 22, 3) world joints at 30 fps; prompt: str or None.
    Returns the interaction's per-frame outputs as NumPy arrays (T, ...) (reactor, plan,
    target, qpos, reset, ...; see ``InteractionSystem.step``) plus rotations (T, 22, 4) the
    simulated reactor's local rotations, scale, seconds (including the compile).
    contact_guidance: the planner's contact guidance step (None: the checkpoint's; 0: off) or
    a dict of its fields (``planner.checkpoint.load_planner``).
    """
    import jax
    import jax.numpy as jnp

    from envs import humanoid as H

    actor = np.asarray(actor, np.float32)
    if actor.ndim != 3 or actor.shape[1:] != (22, 3):
        raise ValueError(f"actor must be (T, 22, 3), got {actor.shape}")
    if not np.isfinite(actor).all():
        raise ValueError("actor motion contains NaN or infinite values")
    from humanx_jax.interaction import load_interaction

    system, params, embed = load_interaction(checkpoint, tracker, replan_every=replan_every,
                                             physics=True, contact_guidance=contact_guidance)
    if actor.shape[0] < system.h + 1:
        raise ValueError(f"actor has {actor.shape[0]} frames; the planner needs at least "
                         f"{system.h + 1}")
    emb = np.asarray(embed(prompt), np.float32)
    has = np.float32(1.0 if prompt else 0.0)
    t0 = time.time()
    out = system.rollout_jit(params, jnp.asarray(actor)[None], jnp.asarray(emb)[None],
                             jnp.asarray([has]), jax.random.PRNGKey(seed))
    out = {k: np.asarray(v)[0] for k, v in out.items()}
    seconds = time.time() - t0
    lq, _ = H.pose_from_qpos(jnp.asarray(out["qpos"]))
    out.update(rotations=np.asarray(lq, np.float32), scale=system.body_scale, seconds=seconds,
               h=system.h, replan_every=system.replan_every)
    return out


def physics_metrics(actor, res: dict) -> dict:
    """Physics metrics of a :func:`react_physics` result (millimetres unless named).

    For the simulated reactor and the kinematic plan: penetration, floating, skating (mm),
    interpenetration volume with the actor (cm^3, max and mean over frames); tracking error of
    the simulation against the plan (mean joint distance, after the warm-up; mm) and against the
    tracking target; physics events (resets), plans, warm-up frames.
    """
    import jax.numpy as jnp

    from eval import metrics as M

    actor = jnp.asarray(actor, jnp.float32)
    sim, plan = jnp.asarray(res["reactor"]), jnp.asarray(res["plan"])
    live = ~np.asarray(res["warmup"], bool)

    def phys(x):
        iv = np.asarray(M.interpenetration_volume(x, actor))
        return {"penetration_mm": float(M.penetration(x)), "floating_mm": float(M.floating(x)),
                "skating_mm": float(M.skating(x)), "iv_max_cm3": float(iv.max()),
                "iv_mean_cm3": float(iv.mean())}

    err = np.linalg.norm(np.asarray(sim) - np.asarray(plan), axis=-1).mean(-1)
    err_t = np.asarray(res["error"], np.float64)
    pick = live if live.any() else np.ones_like(live)
    reset_frames = np.nonzero(np.asarray(res["reset"], bool))[0]
    return {
        "frames": int(sim.shape[0]), "warmup_frames": int((~live).sum()),
        "replan_every": int(res["replan_every"]), "plans": int(np.asarray(res["replanned"]).sum()),
        "bad_plans": int(np.asarray(res["plan_bad"]).sum()),
        "physics_events": int(reset_frames.size), "event_frames": reset_frames.tolist()[:100],
        "tracking_error_vs_plan_mm": {"mean": float(1000 * err[pick].mean()),
                                      "max": float(1000 * err[pick].max())},
        "tracking_error_vs_target_mm": {"mean": float(1000 * err_t[pick].mean()),
                                        "max": float(1000 * err_t[pick].max())},
        "simulated": phys(sim), "kinematic_plan": phys(plan),
        "seconds": float(res["seconds"]),
    }


def calibrate_actor(joints, setting="auto") -> tuple[np.ndarray, dict | None, str]:
    """Put a capture's floor at z = 0 and its up on +Z (``--calibration``).

    joints: (T, 22, 3); setting: "auto" (estimated over the whole capture:
    ``calibration.estimate_clip``), "off", a ``calibration.Calibration`` or a ``--calibration``
    string. -> (joints (T, 22, 3) moved, the calibration as a dict or None when off, a one-line
    account of what was done).
    """
    from humanx_jax import calibration as C

    if isinstance(setting, str):
        setting = C.parse_setting(setting)
    if setting == "off":
        return np.asarray(joints, np.float32), None, "calibration: off (taken as Z-up, floor 0)"
    cal = C.estimate_clip(joints) if setting == "auto" else setting
    moved = cal.apply(np.asarray(joints, np.float32))
    if cal.status == "manual":
        how = f"given: up {np.round(cal.up, 4).tolist()}, floor {cal.floor:.3f} m"
    elif cal.level and cal.cue.startswith("kept"):
        return (np.asarray(joints, np.float32), cal.as_dict(),
                f"calibration: estimated over {cal.frames} frames: tilt {cal.tilt_deg:.1f} deg "
                f"< {C.CLIP_LEVEL_TOLERANCE_DEG:g}, floor within "
                f"{C.CLIP_FLOOR_TOLERANCE:g} m of z = 0 ({cal.cue[6:-1]}): level, left as loaded")
    elif cal.level:
        how = (f"estimated ({cal.cue}, {cal.frames} frames): tilt {cal.tilt_deg:.1f} deg "
               f"< {C.CLIP_LEVEL_TOLERANCE_DEG:g} taken as level, floor at z = {cal.floor:.3f} m")
    else:
        how = (f"estimated ({cal.cue}, {cal.frames} frames): up {np.round(cal.up, 4).tolist()} "
               f"(tilt {cal.tilt_deg:.1f} deg), floor {cal.floor:.3f} m along it")
    low = np.nanmin(moved[:, [10, 11], 2]) if np.isfinite(moved[:, [10, 11]]).any() else None
    tail = "" if low is None else f"; lowest foot now {low:.3f} m"
    done = "shifted" if np.allclose(cal.up, [0.0, 0.0, 1.0]) else "rotated and shifted"
    return moved, cal.as_dict(), f"calibration: {how} -> {done}{tail}"


def cmd_react(args):
    from humanx_jax.data.loaders import load_actor

    robot = getattr(args, "robot", None) or "human"
    if robot != "human":
        return _react_robot_cmd(args, robot)
    if getattr(args, "robot_tracker", None):
        raise ValueError("--robot-tracker is the H1's tracking policy: use it with --robot h1")
    physics, tracker = use_physics(getattr(args, "physics", None), getattr(args, "tracker", None))
    actor = load_actor(args.actor, fps=args.fps)
    joints, cal, note = calibrate_actor(actor.joints, getattr(args, "calibration", None) or "auto")
    print(note)
    joints = joints if args.frames is None else joints[: args.frames]
    if physics:
        return _react_physics_cmd(args, actor.name, joints, tracker, cal)
    if getattr(args, "physics", None) is None:
        print(f"note: no tracker checkpoint ({default_tracker_path()}); the reactor is the "
              "kinematic plan (pass --tracker PATH for physics)")
    return _react_kinematic_cmd(args, actor.name, joints, cal)


def _react_kinematic_cmd(args, name, joints, calibration=None):
    from humanx_jax.motion import Interaction, Motion, save_npz

    online, _ = load_online_planner(args.checkpoint, args.seed,
                                    contact_setting(args))
    t0 = time.time()
    out = online.react(joints, args.text or None, progress=True)
    seconds = time.time() - t0
    text = (args.text,) if args.text else ()
    inter = Interaction(Motion(joints, name=name, text=text),
                        Motion(out["reactor"], rotations=out["reactor_rot"], text=text,
                               name="reactor"), text=text, name=f"{name}_react")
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
                   joints[:, 0, :2] - out["reactor"][:, 0, :2], axis=-1))),
               "calibration": calibration}
    print(json.dumps(summary))
    return 0


def _react_robot_cmd(args, robot: str):
    """``humanx react --robot h1``: plan the human reaction, put it on the robot
    (:mod:`humanx_jax.robot`: retargeted; simulated with ``--physics`` / ``--robot-tracker``),
    write the npz (keys: ``robot.NPZ_KEYS``) and the video (the H1's meshes next to the actor)."""
    from humanx_jax import robot as RB
    from humanx_jax.data.loaders import load_actor

    RB.check_robot(robot)
    if getattr(args, "tracker", None):
        raise ValueError("--tracker is the human reactor's tracker; for the H1 pass "
                         "--robot-tracker PATH (an H1 tracking policy)")
    RB.check_model()
    path = RB.robot_tracker_path(getattr(args, "robot_tracker", None),
                                 getattr(args, "physics", None))
    trk = RB.load_robot_tracker(path) if path else None
    actor = load_actor(args.actor, fps=args.fps)
    RB.check_capture(actor.joints, str(args.actor))
    joints, cal, note = calibrate_actor(actor.joints, getattr(args, "calibration", None) or "auto")
    print(note)
    joints = joints if args.frames is None else joints[: args.frames]
    RB.check_capture(joints, str(args.actor))
    online, _ = load_online_planner(args.checkpoint, args.seed,
                                    contact_setting(args))
    t0 = time.time()
    plan = online.react(joints, args.text or None, progress=True)
    print(f"planned the human reaction: {len(plan['plan_starts'])} planner windows in "
          f"{time.time() - t0:.1f} s")
    if trk is None:
        print(f"robot: {RB.KINEMATIC_NOTE} -- the H1's reaction is the retargeted kinematic "
              "qpos (--physics simulates it with the shipped H1 policy, --robot-tracker PATH "
              "with another)", flush=True)
    else:
        print(f"robot: simulating the H1 on MJX with the tracker {path} (compiling once, "
              "~1 min on a CPU) ...", flush=True)
    out = RB.react_robot(plan["reactor"], joints, trk, predicted_actor=plan["predicted_actor"],
                         seed=args.seed)
    RB.save_robot_npz(args.out, out, plan["reactor"], joints, args.text)
    print(f"wrote {args.out}: {len(joints)} frames, robot {robot} ({out['note']}), "
          f"{out['seconds']:.1f} s")
    if args.video:
        from humanx_jax.render import robot_video

        robot_video(args.video, out["qpos"], out["actor"])
        print(f"wrote {args.video} (MuJoCo; actor blue, the H1's meshes grey)")
    print(json.dumps(dict(RB.summary(out), robot=robot, calibration=cal)))
    return 0


def metrics_path(out_npz) -> Path:
    """``OUT.physics.json`` next to ``OUT.npz``."""
    p = Path(out_npz)
    return p.with_name(p.stem + ".physics.json")


def _react_physics_cmd(args, name, joints, tracker, calibration=None):
    from humanx_jax.motion import Interaction, Motion, atomic_write, save_npz

    every = getattr(args, "replan_every", None) or DEFAULT_REPLAN_EVERY
    print(f"physics: tracker {tracker}, replanning every {every} frames (compiling once, "
          "~1-2 min on a CPU) ...", flush=True)
    res = react_physics(joints, args.text or None, args.checkpoint, tracker, every, args.seed,
                        contact_setting(args))
    text = (args.text,) if args.text else ()
    inter = Interaction(Motion(joints, name=name, text=text),
                        Motion(res["reactor"], rotations=res["rotations"], text=text,
                               name="reactor", scale=float(res["scale"])),
                        text=text, name=f"{name}_react")
    save_npz(args.out, inter)
    metrics = physics_metrics(joints, res)
    metrics.update(actor=str(args.actor), prompt=args.text or None,
                   tracker=str(tracker), planner=str(args.checkpoint or DEFAULT_PLANNER),
                   calibration=calibration)
    mpath = metrics_path(args.out)
    atomic_write(mpath, lambda f: Path(f).write_text(json.dumps(metrics, indent=2)))
    print(f"wrote {args.out}: {len(joints)} frames simulated in {res['seconds']:.1f} s "
          f"(incl. compile), {metrics['plans']} plans, {metrics['physics_events']} physics events")
    print(f"wrote {mpath}")
    if args.video:
        from humanx_jax.render import interaction_video

        interaction_video(args.video, res["qpos"], joints, scale=float(res["scale"]))
        print(f"wrote {args.video} (MuJoCo; actor blue, reactor red)")
    sim = metrics["simulated"]
    print(json.dumps({"frames": metrics["frames"], "physics_events": metrics["physics_events"],
                      "tracking_error_vs_plan_mm":
                          round(metrics["tracking_error_vs_plan_mm"]["mean"], 1),
                      "penetration_mm": round(sim["penetration_mm"], 2),
                      "floating_mm": round(sim["floating_mm"], 2),
                      "skating_mm": round(sim["skating_mm"], 2),
                      "iv_max_cm3": round(sim["iv_max_cm3"], 1)}))
    return 0


def builtin_example(kind: str = "handshake", seed: int = 7):
    """A two-person clip of the built-in procedural set (its actor drives the demo)."""
    from humanx_jax.data import synth

    return synth.generate_clip(kind, seed)


def cmd_demo(args):
    """Generate a built-in actor motion, run the reactor (physics when the shipped tracker
    exists, else the kinematic planner), write ``OUT/demo.npz`` and ``OUT/demo.mp4`` and print
    a summary."""
    from humanx_jax.data.commands import check_item
    from humanx_jax.motion import Interaction, Motion, atomic_write, save_npz

    out = Path(args.out)
    clip = builtin_example(args.kind, args.seed)
    prompt = args.text if args.text is not None else (clip.text[0] if clip.text else None)
    physics, tracker = use_physics(None, None)
    text = (prompt,) if prompt else ()
    t0 = time.time()
    if physics:
        res = react_physics(clip.actor.joints, prompt, args.checkpoint, tracker,
                            DEFAULT_REPLAN_EVERY, args.seed)
        reactor = Motion(res["reactor"], rotations=res["rotations"], name="reactor",
                         scale=float(res["scale"]))
        how = f"simulated (tracker {tracker}) with {int(res['replanned'].sum())} plans"
    else:
        online, meta = load_online_planner(args.checkpoint, args.seed)
        res = online.react(clip.actor.joints, prompt, progress=True)
        reactor = Motion(res["reactor"], rotations=res["reactor_rot"], name="reactor")
        how = (f"planned {len(res['plan_starts'])} windows (kinematic; no tracker at "
               f"{DEFAULT_TRACKER})")
    seconds = time.time() - t0
    inter = Interaction(clip.actor, reactor, text=text, name=f"demo_{args.kind}")
    save_npz(out / "demo.npz", inter)
    print(f"built-in example: {args.kind} (seed {args.seed}), {clip.num_frames} frames; "
          f"prompt: {prompt!r}")
    print(f"{how} in {seconds:.1f} s -> {out / 'demo.npz'}")
    if physics:
        metrics = physics_metrics(clip.actor.joints, res)
        atomic_write(out / "demo.physics.json",
                     lambda f: Path(f).write_text(json.dumps(metrics, indent=2)))
        print(f"physics metrics: {out / 'demo.physics.json'} ({metrics['physics_events']} "
              f"physics events, tracking error vs plan "
              f"{metrics['tracking_error_vs_plan_mm']['mean']:.0f} mm)")
    summary = check_item(inter)
    r = summary["reactor"]
    print(f"reactor: height {r['height']:.2f} m, lowest foot {1000 * r['lowest_foot']:.0f} mm, "
          f"skating {r['skating_mm']:.1f} mm/frame; closest pelvis distance "
          f"{summary['min_pelvis_distance_m']:.2f} m")
    if not args.no_video:
        if physics:
            from humanx_jax.render import interaction_video as mj_video

            mj_video(out / "demo.mp4", res["qpos"], clip.actor.joints, scale=float(res["scale"]),
                     every=2)
        else:
            from humanx_jax.viz import interaction_video

            interaction_video(out / "demo.mp4", clip.actor.joints, res["reactor"],
                              caption=prompt or "(no prompt)", every=2)
        print(f"video: {out / 'demo.mp4'} (actor blue, reactor red)")
    return 0

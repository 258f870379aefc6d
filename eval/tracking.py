"""Tracker evaluation (the paper's Table 4): whole clips from frame 0, the evaluation rule.

:func:`track_clips` runs a tracker on every clip of a motion library at once (``vmap`` over
clips, ``lax.scan`` over frames, deterministic policy, no actor noise, no mismatch) from frame 0
to the clip's end. :func:`tracking_metrics` turns the rollout into PHC's numbers:

- success: the mean joint distance to the reference never exceeds 0.5 m before the clip's end;
- global MPJPE and root-relative (local) MPJPE in mm, acceleration error (mm/frame^2) and
  velocity error (mm/frame), over the frames before the clip ends or the episode fails, averaged
  over all clips (``*_all``) and over the successful clips (the headline numbers, as PHC does);
- interpenetration volume with the real actor (cm^3, capsule bodies of eval.metrics, every
  ``iv_every``-th frame, maximum over a clip's frames, mean over the clips with an actor).

An H1 tracker (``humanx train tracker --set tracker.robot=h1``) is evaluated the same way on
its retargeted held-out clips (:func:`robot_evaluation_sets`), over the robot's 13 keypoints,
with the share of clips tracked to their end within 80 mm (issue 28's bar) instead of the IV.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from eval import metrics as M


def is_robot_library(lib) -> bool:
    """Whether ``lib`` holds retargeted H1 clips (``envs.h1_tracking.RobotMotionLib``)."""
    from envs import h1_tracking as HT

    return isinstance(lib, HT.RobotMotionLib)


def _env_and_readers(lib, cfg):
    """(env, kinematics of an mjx.Data, reference points of (clip, t), actor of (clip, t)) of
    the body ``lib`` is for: the SMPL humanoid's 22 joints, or the H1's 13 keypoints."""
    from envs import motion_lib as ML
    from envs import tracking as TR

    if is_robot_library(lib):
        from envs import h1_tracking as HT

        env = HT.H1TrackingEnv(lib, cfg)
        kin = lambda d: HT.robot_kinematics(env.kin, d, env.pelvis_body)   # noqa: E731
        return env, kin, lambda c, t: HT.frame(lib, c, t).keypoints, \
            lambda c, t: HT.frame(lib, c, t).actor
    env = TR.TrackingEnv(lib, cfg)
    return env, lambda d: TR.kinematics_of(d, cfg.scale), \
        lambda c, t: ML.frame(lib, c, t).joints, lambda c, t: ML.frame(lib, c, t).actor


def track_clips(tracker, lib, env_cfg=None, max_frames: int | None = None, seed: int = 0,
                mismatch: bool = False, runner=None, return_runner: bool = False,
                assist: float = 0.0, starts: int = 1, start_stride: int = 15):
    """Roll the tracker out on every clip of ``lib`` from frame 0 (and later frames: ``starts``).

    tracker: humanx_jax.policy.Tracker; lib: envs.motion_lib.MotionLib (C clips; the SMPL
    humanoid) or envs.h1_tracking.RobotMotionLib (retargeted clips; an H1 tracker, whose K = 13
    keypoints take the joints' place below);
    env_cfg: envs.tracking.EnvConfig (default: the tracker's own, in evaluation mode);
    mismatch: every predicted actor from another clip / time (else the library's own).
    Returns numpy arrays: sim (C, T, K, 3) simulated joints (K = 22, or the H1's 13
    keypoints), sim_quats (C, T, K, 4) their global rotations, ref (C, T, K, 3) reference,
    actor (C, T, 22, 3), valid (C, T) bool (frame inside the clip and before a failure),
    failed (C,) bool, lengths (C,) int, present (C,) bool; T = the longest clip (or max_frames);
    body "smpl" or "h1".
    runner / return_runner: reuse the compiled rollout of an earlier call on the same library and
    settings with another tracker of the same architecture (returns ``(rollout, runner)``).
    assist: the training-only pelvis assist (``EnvConfig.root_assist``) to roll out under (0,
    the default: none; the training campaign measures success against the assist level).
    starts / start_stride: roll each clip out ``starts`` times, from frames 0, start_stride,
    2 * start_stride, ... (each start at most ``length - 30``, and at least 0)
    for up to T frames from its start: a success rate over C * starts rollouts, steadier than
    one rollout per clip, whose fall is a threshold on a chaotic simulation. The rollouts are
    clip-major (rollout ``c * starts + k`` is clip c from its k-th start); every returned array's
    leading C becomes C * starts; ``starts`` (C * starts,) holds each rollout's first frame and
    ``clip`` (C * starts,) its clip.
    The default (1) is the evaluation rule: every clip once, from frame 0.
    """
    from envs import tracking as TR

    robot = is_robot_library(lib)
    base = env_cfg or TR.EnvConfig(**tracker.env_config)
    cfg = dataclasses.replace(base, eval_mode=True, actor_noise_std=0.0, restart_on_done=False,
                              mismatch_prob=1.0 if mismatch else 0.0, collide_prob=0.0,
                              absent_prob=0.0, root_assist=float(assist))
    env, kin_of, ref_of, actor_of = _env_and_readers(lib, cfg)
    if int(tracker.meta.get("obs_size", env.observation_size)) != env.observation_size:
        raise ValueError(f"track_clips: a tracker for observations of "
                         f"{tracker.meta['obs_size']} floats on a library whose env has "
                         f"{env.observation_size} ({'H1' if robot else 'SMPL humanoid'})")
    S = int(starts)
    if S < 1 or int(start_stride) < 1:
        raise ValueError(f"track_clips: starts {starts} and start_stride {start_stride} must be "
                         f">= 1")
    lengths = np.asarray(lib.lengths)
    # rollout c * S + k: clip c from frame min(k * stride, length - 30), clamped at 0
    first = np.clip(np.minimum(np.arange(S)[None] * int(start_stride), lengths[:, None] - 30),
                    0, None).reshape(-1)
    clip_of = np.repeat(np.arange(lib.num_clips), S)
    span = lengths[clip_of] - first                                   # frames from each start
    T = int(span.max()) if max_frames is None else int(min(span.max(), max_frames))
    C = clip_of.size
    clips, t0 = jnp.asarray(clip_of, jnp.int32), jnp.asarray(first, jnp.int32)
    ends = jnp.asarray(lengths[clip_of], jnp.int32)

    def run(params, key):
        keys = jax.random.split(key, C)
        s0 = jax.vmap(env.reset_to)(keys, clips, t0)
        refs = jax.vmap(ref_of)
        actors = jax.vmap(actor_of)

        def body(carry, i):
            s, alive = carry
            a = tracker.act(params, s.obs)
            s = jax.vmap(env.step)(s, a)
            kin = jax.vmap(kin_of)(s.pipeline_state)
            fail = s.metrics["fail"] > 0
            t = t0 + i
            inside = t < ends
            valid = alive & inside & ~fail
            return (s, alive & ~(fail & inside)), (kin.joints, kin.quats, refs(clips, t),
                                                   actors(clips, t), valid)

        kin0 = jax.vmap(kin_of)(s0.pipeline_state)
        (_, alive), (sim, quats, ref, actor, valid) = jax.lax.scan(
            body, (s0, jnp.ones(C, bool)), jnp.arange(1, T, dtype=jnp.int32))
        cat = lambda x0, x: jnp.concatenate([x0[None], x], 0).swapaxes(0, 1)  # noqa: E731
        return (cat(kin0.joints, sim), cat(kin0.quats, quats), cat(refs(clips, t0), ref),
                cat(actors(clips, t0), actor), cat(jnp.ones(C, bool), valid), ~alive)

    runner = runner or jax.jit(run)
    sim, quats, ref, actor, valid, failed = jax.device_get(
        runner(tracker.params, jax.random.PRNGKey(seed)))
    names = list(lib.names)
    if names and S > 1:
        names = [f"{names[c]}@{f}" for c, f in zip(clip_of, first)]
    out = dict(sim=np.asarray(sim), sim_quats=np.asarray(quats), ref=np.asarray(ref),
               actor=np.asarray(actor),
               valid=np.asarray(valid), failed=np.asarray(failed), lengths=np.minimum(span, T),
               present=np.asarray(lib.present)[clip_of], names=names, starts=first,
               clip=clip_of, body="h1" if robot else "smpl")
    return (out, runner) if return_runner else out


def tracking_metrics(roll: dict, iv_every: int = 5) -> dict:
    """PHC-style numbers from :func:`track_clips`'s output (see module docstring). On an H1
    rollout (``roll["body"] == "h1"``) the errors are over the 13 keypoints, there is no IV, and
    ``success_within_80mm`` is the share of clips tracked to their end with a mean keypoint
    error of at most 80 mm (issue 28's bar). A rollout of several starts per clip
    (``track_clips(..., starts=N)``) is counted per rollout (``success_rate``, the MPJPEs), with
    ``rollouts``, ``clips`` (distinct), ``starts_per_clip``, ``success_from_frame0`` (the
    evaluation rule's share) and ``clips_held_every_start`` beside it."""
    sim, ref, valid = roll["sim"], roll["ref"], roll["valid"]
    C = sim.shape[0]
    per = []
    for c in range(C):
        n = int(valid[c].sum())
        if n < 3:
            per.append(dict(name=roll["names"][c] if roll["names"] else str(c), frames=n,
                            success=False, mpjpe_g=np.nan, mpjpe_l=np.nan, accel=np.nan,
                            vel=np.nan))
            continue
        p, t = jnp.asarray(sim[c, :n]), jnp.asarray(ref[c, :n])
        per.append(dict(name=roll["names"][c] if roll["names"] else str(c), frames=n,
                        success=not bool(roll["failed"][c]),
                        mpjpe_g=float(M.mpjpe(p, t)), mpjpe_l=float(M.mpjpe_local(p, t)),
                        accel=float(M.accel_error(p, t)), vel=float(M.velocity_error(p, t))))
    ok = [r for r in per if r["success"]]
    def mean(rows, k):
        return float(np.nanmean([r[k] for r in rows])) if rows else float("nan")
    out = dict(clips=C, success_rate=len(ok) / max(C, 1),
               mpjpe_g=mean(ok, "mpjpe_g"), mpjpe_l=mean(ok, "mpjpe_l"),
               accel=mean(ok, "accel"), vel=mean(ok, "vel"),
               mpjpe_g_all=mean(per, "mpjpe_g"), mpjpe_l_all=mean(per, "mpjpe_l"), per_clip=per)
    clip = np.asarray(roll.get("clip", np.arange(C)))
    if np.unique(clip).size < C:   # several starts per clip (track_clips' ``starts``)
        held = np.array([r["success"] for r in per])
        ids, first = np.unique(clip, return_index=True)   # each clip's first rollout: frame 0
        out.update(rollouts=C, clips=int(ids.size), starts_per_clip=int(C // ids.size),
                   success_from_frame0=float(held[first].mean()),
                   clips_held_every_start=float(np.mean([held[clip == c].all() for c in ids])))
    if roll.get("body") == "h1":
        # issue 28's bar: tracked to the end with a mean keypoint error of at most 8 cm. No
        # IV here: the capsule bodies are the SMPL skeleton's (the robot's is eval/robot.py's)
        out["success_within_80mm"] = sum(r["success"] and r["mpjpe_g"] <= 80.0
                                         for r in per) / max(C, 1)
        return out
    present = np.asarray(roll["present"])
    if present.any():
        idx = np.flatnonzero(present)
        iv = np.asarray(M.interpenetration_volume(jnp.asarray(sim[idx, ::iv_every]),
                                                  jnp.asarray(roll["actor"][idx, ::iv_every])))
        iv = np.where(valid[idx, ::iv_every], iv, 0.0).max(-1)      # frames before the end/failure
        for c, v in zip(idx, iv):
            per[c]["iv_cm3"] = float(v)
        out["iv_cm3"] = float(iv.mean())
        out["iv_clips"] = int(len(idx))
    return out


# ----------------------------------------------------------------------------- evaluation sets
def evaluation_sets(cfg, scale: float = 1.0, test_clips: int | None = None) -> dict:
    """Named motion libraries for the tracker's evaluation.

    - ``cmu_heldout``: the held-out CMU trials (``tracker.cmu_holdout``; absent without the data),
      single-person: the success / MPJPE bars;
    - ``synthetic_test``: the built-in set's test split (reactor references with their actors);
    - ``synthetic_test_mismatch``: the same with every predicted actor taken from another clip /
      time (the appendix's deliberately wrong predictions): where the actor-aware reward is on;
    - ``synthetic_test_collide``: the test split with another clip's actor standing 0.3 m in
      front of the reference reactor all along (:func:`envs.motion_lib.collision_course`), the
      predicted actor unchanged: following the reference walks through the real actor, so this
      is the set for the interpenetration bar (actor-aware against plain);
    - ``synthetic_test_absent``: the test split's reactors alone, the actor absent as on a CMU
      clip (:func:`envs.motion_lib.from_motions`): tracking without a partner, apart from the
      CMU motion itself.
    """
    from envs import motion_lib as ML
    from humanx_jax.data import synth
    from train.tracker import cmu_libraries

    tc = cfg.tracker
    test = synth.generate_dataset(tc.synthetic_clips, cfg.data.synthetic_seed,
                                  cfg.data.synthetic_version, splits=("test",), limit=test_clips)
    out = {}
    _, held = cmu_libraries(tc.cmu_dir, tuple(tc.cmu_holdout), scale, Path(cfg.data.cache_dir))
    if held is not None:
        out["cmu_heldout"] = (held, {})
    if test:
        lib = ML.from_interactions(test, scale)
        out["synthetic_test"] = (lib, {})
        out["synthetic_test_mismatch"] = (lib, {"mismatch": True})
        if int(np.sum(np.asarray(lib.present))) >= 2:
            out["synthetic_test_collide"] = (ML.collision_course(lib), {})
        out["synthetic_test_absent"] = (ML.from_motions([c.reactor for c in test], scale), {})
    return out


def robot_evaluation_sets(cfg, test_clips: int | None = None) -> dict:
    """Named H1 libraries for an H1 tracker's evaluation: the held-out clips of
    ``train.h1_tracker.build_libraries`` (the training run's cache, or retargeted now), split
    into ``h1_cmu_heldout`` (the held-out CMU trials, single-person; absent without the data)
    and ``h1_synthetic_val`` (the built-in set's val clips with their actors). test_clips: at
    most that many clips of each set."""
    from envs import h1_tracking as HT
    from train.h1_tracker import build_libraries

    _, held, info = build_libraries(cfg)
    cmu = set(info.get("cmu_heldout", []))
    out = {}
    for name, want in (("h1_cmu_heldout", True), ("h1_synthetic_val", False)):
        idx = [i for i, n in enumerate(held.names) if (n in cmu) == want][:test_clips]
        if idx:
            out[name] = (HT.select(held, idx), {})
    return out


def tracker_body(tracker) -> str:
    """"h1" for a tracker trained on the Unitree H1 (``tracker.robot=h1``), else "smpl"."""
    from envs import h1_tracking as HT
    from humanx_jax.robot import trained_robot

    h1 = trained_robot(tracker) == "h1" or int(tracker.meta.get("obs_size", -1)) == HT.OBS_SIZE
    return "h1" if h1 else "smpl"


def summary_line(name: str, set_name: str, r: dict) -> str:
    """One printed line of a tracking_metrics result."""
    return (f"{name:10s} {set_name:24s} success {r['success_rate']:.3f}  MPJPE "
            f"{r['mpjpe_g']:.1f} mm (local {r['mpjpe_l']:.1f}, all clips "
            f"{r['mpjpe_g_all']:.1f})  " + (
                f"within 80 mm {r['success_within_80mm']:.3f}  " if "success_within_80mm" in r
                else f"IV {r.get('iv_cm3', float('nan')):.1f} cm3  ")
            + (f"from frame 0 {r['success_from_frame0']:.3f}, every start "
               f"{r['clips_held_every_start']:.3f}  [{r['clips']} clips x "
               f"{r['starts_per_clip']} starts" if "rollouts" in r else f"[{r['clips']} clips")
            + f", {r['seconds']} s]")


def evaluate(trackers: dict, sets: dict, max_frames: int | None = None, iv_every: int = 5,
             progress: bool = False, env_over: dict | None = None, starts: int = 1,
             start_stride: int = 15) -> dict:
    """tracking_metrics of each named tracker on each named set of :func:`evaluation_sets`.
    Trackers of one architecture and env config share a compile per set (the reward, the only
    place the actor-aware flag acts, is not used here). progress: print each result as it is
    done (a whole evaluation takes minutes on a CPU). env_over: EnvConfig fields changed for
    every tracker (e.g. ``{"ctrl_smoothing": 0.5}``; run-time settings only). starts /
    start_stride: :func:`track_clips`' several starts per clip (1: the evaluation rule)."""
    from envs import tracking as TR

    res = {name: {} for name in trackers}
    for set_name, (lib, opts) in sets.items():
        runners = {}
        for name, tracker in trackers.items():
            ecfg = TR.EnvConfig(**{**tracker.env_config, **(env_over or {}),
                                   "actor_aware": False})
            key = (_architecture(tracker), repr(ecfg))   # JSON-read fields may be lists
            t0 = time.time()
            roll, runners[key] = track_clips(tracker, lib, ecfg, max_frames,
                                             mismatch=bool(opts.get("mismatch")),
                                             runner=runners.get(key), return_runner=True,
                                             starts=starts, start_stride=start_stride)
            res[name][set_name] = dict(tracking_metrics(roll, iv_every),
                                       seconds=round(time.time() - t0, 1))
            if progress:
                print(summary_line(name, set_name, res[name][set_name]), flush=True)
    return res


def _architecture(tracker) -> tuple:
    """What a compiled rollout depends on besides the parameter values."""
    m = tracker.meta
    return (int(m["obs_size"]), int(m["action_size"]), tuple(m["policy_hidden"]),
            tuple(m["value_hidden"]), bool(m.get("normalize", True)),
            m.get("distribution", "tanh_normal"))


def main(argv=None) -> int:
    """``python -m eval.tracking [NAME=]TRACKER ... [--config C] [--set k=v] [--json OUT]``."""
    import argparse
    import json

    import yaml

    from humanx_jax.config import load_config
    from humanx_jax.policy import load_tracker

    ap = argparse.ArgumentParser(prog="python -m eval.tracking",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("trackers", nargs="+", help="tracker checkpoint folders (NAME=PATH or PATH)")
    ap.add_argument("--config", default="default")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--max-frames", dest="max_frames", type=int, default=None)
    ap.add_argument("--test-clips", dest="test_clips", type=int, default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--sets", default=None,
                    help="comma-separated evaluation sets to run (default: all of them)")
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                    help="change a run-time env setting of every tracker (e.g. ctrl_smoothing=0.5)")
    ap.add_argument("--starts", type=int, default=1,
                    help="roll each clip out from this many start frames (default 1: frame 0, "
                         "the evaluation rule); more give a steadier success rate")
    ap.add_argument("--start-stride", dest="start_stride", type=int, default=15,
                    help="frames between the starts (default 15)")
    args = ap.parse_args(argv)
    env_over = {k: yaml.safe_load(v) for k, _, v in (e.partition("=") for e in args.env)}
    trackers = {}
    for item in args.trackers:
        name, _, path = item.rpartition("=")
        trackers[name or Path(path).parent.name or path] = load_tracker(path)
    first = next(iter(trackers.values()))
    bodies = {name: tracker_body(t) for name, t in trackers.items()}
    if len(set(bodies.values())) > 1:
        raise SystemExit(f"eval.tracking: trackers of different bodies {bodies}: evaluate the "
                         f"H1's and the humanoid's separately")
    cfg = load_config(args.config, args.set)
    if bodies[next(iter(bodies))] == "h1":
        sets = robot_evaluation_sets(cfg, args.test_clips)
    else:
        sets = evaluation_sets(cfg, float(first.env_config.get("scale", 1.0)), args.test_clips)
    if args.sets:
        want = [x.strip() for x in args.sets.split(",") if x.strip()]
        unknown = sorted(set(want) - set(sets))
        if unknown:
            raise SystemExit(f"eval.tracking: unknown set(s) {', '.join(unknown)}; this config "
                             f"has {', '.join(sets)}")
        sets = {k: v for k, v in sets.items() if k in want}
    print(f"evaluating {len(trackers)} tracker(s) on {', '.join(sets)} "
          f"(one compile per set and architecture)", flush=True)
    res = evaluate(trackers, sets, args.max_frames, progress=True, env_over=env_over,
                   starts=args.starts, start_stride=args.start_stride)
    for name, tr in trackers.items():
        res[name]["tracker"] = dict(env_steps=tr.meta.get("env_steps"),
                                    actor_aware=tr.env_config.get("actor_aware"))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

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
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from eval import metrics as M


def track_clips(tracker, lib, env_cfg=None, max_frames: int | None = None, seed: int = 0,
                mismatch: bool = False, runner=None, return_runner: bool = False,
                assist: float = 0.0):
    """Roll the tracker out on every clip of ``lib`` from frame 0.

    tracker: humanx_jax.policy.Tracker; lib: envs.motion_lib.MotionLib (C clips);
    env_cfg: envs.tracking.EnvConfig (default: the tracker's own, in evaluation mode);
    mismatch: every predicted actor from another clip / time (else the library's own).
    Returns numpy arrays: sim (C, T, 22, 3) simulated joints, sim_quats (C, T, 22, 4) their
    global rotations, ref (C, T, 22, 3) reference,
    actor (C, T, 22, 3), valid (C, T) bool (frame inside the clip and before a failure),
    failed (C,) bool, lengths (C,) int, present (C,) bool; T = the longest clip (or max_frames).
    runner / return_runner: reuse the compiled rollout of an earlier call on the same library and
    settings with another tracker of the same architecture (returns ``(rollout, runner)``).
    assist: the training-only pelvis assist (``EnvConfig.root_assist``) to roll out under (0,
    the default: none; the training campaign measures success against the assist level).
    """
    from envs import motion_lib as ML
    from envs import tracking as TR

    base = env_cfg or TR.EnvConfig(**tracker.env_config)
    cfg = dataclasses.replace(base, eval_mode=True, actor_noise_std=0.0, restart_on_done=False,
                              mismatch_prob=1.0 if mismatch else 0.0, collide_prob=0.0,
                              absent_prob=0.0, root_assist=float(assist))
    env = TR.TrackingEnv(lib, cfg)
    lengths = np.asarray(lib.lengths)
    T = int(lengths.max()) if max_frames is None else int(min(lengths.max(), max_frames))
    C = lib.num_clips
    clips = jnp.arange(C, dtype=jnp.int32)

    def run(params, key):
        keys = jax.random.split(key, C)
        s0 = jax.vmap(env.reset_to)(keys, clips, jnp.zeros(C, jnp.int32))

        def body(carry, t):
            s, alive = carry
            a = tracker.act(params, s.obs)
            s = jax.vmap(env.step)(s, a)
            kin = jax.vmap(lambda d: TR.kinematics_of(d, cfg.scale))(s.pipeline_state)
            fr = jax.vmap(ML.frame, (None, 0, None))(lib, clips, t)
            fail = s.metrics["fail"] > 0
            inside = t < lib.lengths
            valid = alive & inside & ~fail
            return (s, alive & ~(fail & inside)), (kin.joints, kin.quats, fr.joints, fr.actor,
                                                   valid)

        kin0 = jax.vmap(lambda d: TR.kinematics_of(d, cfg.scale))(s0.pipeline_state)
        fr0 = jax.vmap(ML.frame, (None, 0, None))(lib, clips, 0)
        (_, alive), (sim, quats, ref, actor, valid) = jax.lax.scan(
            body, (s0, jnp.ones(C, bool)), jnp.arange(1, T, dtype=jnp.int32))
        cat = lambda x0, x: jnp.concatenate([x0[None], x], 0).swapaxes(0, 1)  # noqa: E731
        return (cat(kin0.joints, sim), cat(kin0.quats, quats), cat(fr0.joints, ref),
                cat(fr0.actor, actor), cat(jnp.ones(C, bool), valid), ~alive)

    runner = runner or jax.jit(run)
    sim, quats, ref, actor, valid, failed = jax.device_get(
        runner(tracker.params, jax.random.PRNGKey(seed)))
    out = dict(sim=np.asarray(sim), sim_quats=np.asarray(quats), ref=np.asarray(ref),
               actor=np.asarray(actor),
                valid=np.asarray(valid), failed=np.asarray(failed), lengths=np.minimum(lengths, T),
                present=np.asarray(lib.present), names=list(lib.names))
    return (out, runner) if return_runner else out


def tracking_metrics(roll: dict, iv_every: int = 5) -> dict:
    """PHC-style numbers from :func:`track_clips`'s output (see module docstring)."""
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


def summary_line(name: str, set_name: str, r: dict) -> str:
    """One printed line of a tracking_metrics result."""
    return (f"{name:10s} {set_name:24s} success {r['success_rate']:.3f}  MPJPE "
            f"{r['mpjpe_g']:.1f} mm (local {r['mpjpe_l']:.1f}, all clips "
            f"{r['mpjpe_g_all']:.1f})  IV {r.get('iv_cm3', float('nan')):.1f} cm3  "
            f"[{r['clips']} clips, {r['seconds']} s]")


def evaluate(trackers: dict, sets: dict, max_frames: int | None = None, iv_every: int = 5,
             progress: bool = False, env_over: dict | None = None) -> dict:
    """tracking_metrics of each named tracker on each named set of :func:`evaluation_sets`.
    Trackers of one architecture and env config share a compile per set (the reward, the only
    place the actor-aware flag acts, is not used here). progress: print each result as it is
    done (a whole evaluation takes minutes on a CPU). env_over: EnvConfig fields changed for
    every tracker (e.g. ``{"ctrl_smoothing": 0.5}``; run-time settings only)."""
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
                                             runner=runners.get(key), return_runner=True)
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
    ap.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                    help="change a run-time env setting of every tracker (e.g. ctrl_smoothing=0.5)")
    args = ap.parse_args(argv)
    env_over = {k: yaml.safe_load(v) for k, _, v in (e.partition("=") for e in args.env)}
    trackers = {}
    for item in args.trackers:
        name, _, path = item.rpartition("=")
        trackers[name or Path(path).parent.name or path] = load_tracker(path)
    first = next(iter(trackers.values()))
    cfg = load_config(args.config, args.set)
    sets = evaluation_sets(cfg, float(first.env_config.get("scale", 1.0)), args.test_clips)
    print(f"evaluating {len(trackers)} tracker(s) on {', '.join(sets)} "
          f"(one compile per set and architecture)", flush=True)
    res = evaluate(trackers, sets, args.max_frames, progress=True, env_over=env_over)
    for name, tr in trackers.items():
        res[name]["tracker"] = dict(env_steps=tr.meta.get("env_steps"),
                                    actor_aware=tr.env_config.get("actor_aware"))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

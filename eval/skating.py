"""Where the physics stage's foot skating comes from: a breakdown of ``eval.metrics.skating``.

``eval.metrics.skating`` is the mean horizontal slide per (frame, foot joint) labelled in contact
(``data.ops.foot_contacts``: below 12 cm (ankle) / 6 cm (toe) and slower than 0.5 m/s). On a
simulated reactor each such slide is split by what the simulated foot box did at that frame:

- ``sole_slide``: the foot box stands on the floor (a sole corner within ``touch`` of z = 0 at
  both frames) and its floor corners moved: the planted foot slid in the simulation;
- ``pivot``: the box stands on the floor but the joint moved more than its floor corners: the
  ankle/toe joint turned over a heel or toe edge (a roll, no slide of the sole);
- ``airborne``: the metric calls the joint "in contact" but no corner of its box touches the
  floor: a slow, low foot in the air (the metric's label, not a slide on the floor).

``sole_slide + pivot + airborne`` is the metric's value. Two attributions cut across them:
``reference``: the same slide measured on the reference (what the tracker was asked to follow,
in the same contact frames), and ``jitter``: the part of the slide that a centred 5-frame moving
average of the foot trajectory removes (frame-to-frame shaking at 30 Hz). The label itself is
checked too: ``label_mismatch`` is the share of the simulated contact frames whose reference
frame is not labelled in contact (a measurement artefact of where the joints sit).

``python -m eval.skating [--tracker DIR] [--clips N] [--frames T] [--set k=v ...]`` tracks the
built-in test split's reactor clips (with their actors) and prints the table; ``--set`` changes
the env (``envs.tracking.EnvConfig`` fields, e.g. ``ctrl_smoothing=0.5``); ``--standing``
adds a standing reference held by the tracker (the creep of a planted foot).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from pathlib import Path

import numpy as np

from humanx_jax.data.ops import foot_contacts
from humanx_jax.skeleton import FOOT_JOINTS

TOUCH = 0.005   # m: a sole corner this close to the floor touches it


def sole_corners(joints, quats, scale: float = 1.0):
    """World positions of the 4 bottom corners of each foot box.

    joints: (..., 22, 3) simulated joints; quats: (..., 22, 4) their global rotations (w, x, y, z).
    -> (..., 4 foot joints (FOOT_JOINTS order), 4 corners, 3).
    """
    from envs import humanoid as H
    from humanx_jax import rotations as R

    fj = np.asarray(FOOT_JOINTS)
    sole = H.sole_points(scale)[[H.FOOT_JOINTS.index(j) for j in FOOT_JOINTS]]   # (4, 4, 3)
    q = np.asarray(quats)[..., fj, None, :]                              # (..., 4, 1, 4)
    q = np.broadcast_to(q, q.shape[:-2] + (4, 4))
    rot = np.asarray(R.quat_rotate(q, np.broadcast_to(sole, q.shape[:-1] + (3,))))
    return np.asarray(joints)[..., fj, None, :] + rot


def _smooth(x, n: int = 5):
    """Centred moving average along axis 0 (edges: shorter windows). x: (T, ...)."""
    c = np.cumsum(np.concatenate([np.zeros_like(x[:1]), x]), 0)
    T, h = x.shape[0], n // 2
    lo = np.clip(np.arange(T) - h, 0, T)
    hi = np.clip(np.arange(T) + h + 1, 0, T)
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))


def breakdown(sim, quats, ref, valid, scale: float = 1.0, touch: float = TOUCH) -> dict:
    """The skating breakdown (module docstring) over the valid frames of a batch of rollouts.

    sim: (C, T, 22, 3) simulated joints; quats: (C, T, 22, 4) their global rotations; ref:
    (C, T, 22, 3) reference joints; valid: (C, T) bool. Returns mm per contact (frame, joint)
    pair for ``skating`` (= eval.metrics.skating on those frames), ``sole_slide``, ``pivot``,
    ``airborne``, ``reference``, ``jitter``, plus ``contact_pairs`` and ``label_mismatch``.
    """
    tot = dict(skating=0.0, sole_slide=0.0, pivot=0.0, airborne=0.0, reference=0.0, jitter=0.0)
    pairs = mism = 0
    fj = list(FOOT_JOINTS)
    for c in range(sim.shape[0]):
        n = int(np.asarray(valid[c]).sum())
        if n < 3:
            continue
        p, q, r = np.asarray(sim[c, :n]), np.asarray(quats[c, :n]), np.asarray(ref[c, :n])
        con = np.asarray(foot_contacts(p))[1:] > 0                      # (n-1, 4)
        con_ref = np.asarray(foot_contacts(r))[1:] > 0
        f = p[:, fj, :2]
        slide = np.linalg.norm(f[1:] - f[:-1], axis=-1)                 # (n-1, 4)
        fs = _smooth(f)
        slide_s = np.linalg.norm(fs[1:] - fs[:-1], axis=-1)
        fr = r[:, fj, :2]
        slide_r = np.linalg.norm(fr[1:] - fr[:-1], axis=-1)
        corners = sole_corners(p, q, scale)                             # (n, 4, 4, 3)
        down = corners[..., 2] < touch                                  # (n, 4, 4)
        both = down[1:] & down[:-1]                                     # (n-1, 4, 4)
        move = np.linalg.norm(corners[1:, ..., :2] - corners[:-1, ..., :2], axis=-1)
        on = both.any(-1)                                               # (n-1, 4)
        sole = np.where(on, np.sum(move * both, -1) / np.maximum(both.sum(-1), 1), 0.0)
        sole = np.minimum(sole, slide)
        tot["skating"] += float(np.sum(slide * con))
        tot["sole_slide"] += float(np.sum(sole * con * on))
        tot["pivot"] += float(np.sum((slide - sole) * con * on))
        tot["airborne"] += float(np.sum(slide * con * ~on))
        tot["reference"] += float(np.sum(slide_r * con))
        tot["jitter"] += float(np.sum(np.maximum(slide - slide_s, 0.0) * con))
        pairs += int(con.sum())
        mism += int((con & ~con_ref).sum())
    out = {k: 1000.0 * v / max(pairs, 1) for k, v in tot.items()}
    out.update(contact_pairs=pairs, label_mismatch=mism / max(pairs, 1))
    return out


def standing_library(frames: int = 150, scale: float = 1.0):
    """A motion library of one standing clip (the tracker's warm-up pose), single person."""
    from envs import motion_lib as ML

    return ML.from_motions([ML.standing_motion(frames, scale)], scale)


class ZeroPolicy:
    """A stand-in tracker whose action is always 0: PD on the reference alone (what the
    physics does without a policy). Takes the env settings of ``like`` (a loaded Tracker)."""

    def __init__(self, like):
        self.env_config, self.params = like.env_config, None

    def act(self, params, obs):
        """obs: (..., obs_size) -> (..., 63) zeros."""
        import jax.numpy as jnp
        from envs import humanoid as H
        return jnp.zeros(obs.shape[:-1] + (H.NUM_ACTUATORS,), obs.dtype)


def run(tracker, lib, env_over: dict, frames: int) -> dict:
    """Track ``lib`` (whole clips, evaluation rule) with the env changed by ``env_over`` and
    return :func:`breakdown` plus success and MPJPE."""
    from envs import tracking as TR
    from eval import tracking as ET

    base = TR.EnvConfig(**{**tracker.env_config, "actor_aware": False})
    cfg = dataclasses.replace(base, **env_over)
    roll = ET.track_clips(tracker, lib, cfg, max_frames=frames)
    out = breakdown(roll["sim"], roll["sim_quats"], roll["ref"], roll["valid"], cfg.scale)
    m = ET.tracking_metrics(roll, iv_every=1000)
    out.update(success=m["success_rate"], mpjpe_mm=m["mpjpe_g"], mpjpe_all_mm=m["mpjpe_g_all"])
    out["ref_skating"] = breakdown(roll["ref"], roll["sim_quats"], roll["ref"],
                                   roll["valid"], cfg.scale)["skating"]
    return out


def _value(v: str):
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def main(argv=None) -> int:
    import argparse

    from humanx_jax.config import load_config
    from humanx_jax.data import synth
    from humanx_jax.policy import load_tracker

    ap = argparse.ArgumentParser(prog="python -m eval.skating", description=__doc__.split("\n")[0])
    ap.add_argument("--tracker", default=None, help="tracker folder (default: the shipped one)")
    ap.add_argument("--clips", type=int, default=16)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--set", action="append", default=[], help="variant: k=v[,k=v] env fields")
    ap.add_argument("--standing", action="store_true")
    ap.add_argument("--zero-policy", dest="zero_policy", action="store_true",
                    help="also PD on the reference alone (action 0): the physics without a policy")
    ap.add_argument("--no-test", dest="no_test", action="store_true",
                    help="skip the built-in test clips (with --standing: the standing clip only)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    import humanx_jax
    from envs import motion_lib as ML

    shipped = Path(humanx_jax.__file__).resolve().parent / "assets" / "tracker"
    tracker = load_tracker(args.tracker or shipped)
    cfg = load_config("default")
    scale = float(tracker.env_config.get("scale", 1.0))
    test = synth.generate_dataset(cfg.tracker.synthetic_clips, cfg.data.synthetic_seed,
                                  cfg.data.synthetic_version, splits=("test",), limit=args.clips)
    libs = {} if args.no_test else {"synthetic_test": ML.from_interactions(test, scale)}
    if args.standing:
        libs["standing"] = standing_library(args.frames, scale)
    policies = {"policy": tracker}
    if args.zero_policy:
        policies["PD only"] = ZeroPolicy(tracker)
    variants = {"its own settings": {}}
    for item in args.set:
        variants[item] = {k: _value(v) for k, _, v in (kv.partition("=") for kv in
                                                         item.split(","))}
    res = []
    cols = ("skating", "sole_slide", "pivot", "airborne", "reference", "jitter")
    print(f"{'set':15s} {'variant':40s} " + " ".join(f"{c:>10s}" for c in cols)
          + "  label_mis  success  MPJPE  ref_skate   s", flush=True)
    for set_name, lib in libs.items():
        for (pname, pol), (vname, over) in itertools.product(policies.items(), variants.items()):
            t0 = time.time()
            r = run(pol, lib, over, args.frames)
            name = vname if pname == "policy" else f"{pname}: {vname}"
            r.update(set=set_name, variant=name, seconds=round(time.time() - t0, 1))
            res.append(r)
            print(f"{set_name:15s} {name[:40]:40s} " + " ".join(f"{r[c]:10.2f}" for c in cols)
                  + f"  {r['label_mismatch']:9.2f}  {r['success']:7.3f}  {r['mpjpe_mm']:5.1f}"
                  f"  {r['ref_skating']:9.2f}  {r['seconds']}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Does the reaction engage on real, noisy input? (issue 25, part 3; ``python -m eval.engagement``)

The built-in test split is run through the planner twice, kinematically (the same
``eval.sweep.batched_react`` that ``humanx eval`` uses: Algorithm 1, one batched planner window
every k frames, the reactor's history its own plan): once with the clean actor, once with a
noisy copy of the actor (``humanx_jax.data.noise``: depth-camera jitter, missing hands and feet
filled as the live loop fills them, dropped frames repeated). Every measure is taken against the
*clean* actor (where the person really is):

* ``approach_m``: the closest horizontal pelvis-to-pelvis distance over the planned frames;
* ``facing_deg``: the mean angle between the reactor's heading and the direction to the actor
  over the planned frames, in the face-to-face kinds (:func:`face_to_face_kinds`);
* ``wrists_m``: the closest wrist-to-wrist distance (any of the four pairs) in the contact kinds
  (:data:`CONTACT_KINDS` present in the split), and ``hands_meet``: the share of those clips whose
  wrists come within :data:`MEET` (0.15 m) in a frame where the two pelvises are at least
  :data:`APART` (0.3 m) apart (a reactor that walks into the actor has not shaken hands; until
  session 32 such clips counted as met), and ``into_actor``: the share whose pelvises came closer
  than that;
* ``fid``: FID of the reactions against the clean ground truth in the shipped evaluator's space
  (with a few dozen clips this is a rough number: the covariance has fewer samples than
  dimensions).

The ground-truth row is the test reactors themselves. The issue's bars: on noisy input the
approach and the facing are within 10 % of the clean run's, and the hands meet in >= 80 % of the
noisy contact clips.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

# The contact kinds of the issue (handshake, high five, fist bump, pass an object): the fist bump
# is synth_locomotion's walk_up_greet (version-2 sets only).
CONTACT_KINDS = ("handshake", "high_five", "walk_up_greet", "pass_object")
MEET = 0.15      # m, closest wrist-to-wrist distance at which the hands meet
APART = 0.3      # m, the pelvis distance below which the two bodies overlap (the truth's
#                  closest in the contact clips is 0.57 m)
_WRISTS = (20, 21)


# ----------------------------------------------------------------------------- measures


def face_to_face_kinds() -> frozenset:
    """The face-to-face kinds of both synthetic versions (``synth.FACE_TO_FACE`` holds the
    locomotion kinds' too)."""
    from humanx_jax.data import synth

    return synth.FACE_TO_FACE


def _heading_xy(j: np.ndarray) -> np.ndarray:
    """Unit facing direction in the ground plane from hips and shoulders.
    j: (..., 22, 3) -> (..., 2)."""
    across = (j[..., 1, :2] - j[..., 2, :2]) + (j[..., 16, :2] - j[..., 17, :2])
    fwd = np.stack([across[..., 1], -across[..., 0]], -1)    # left x up
    return fwd / np.maximum(np.linalg.norm(fwd, axis=-1, keepdims=True), 1e-9)


def pelvis_gaps(reactor: np.ndarray, actor: np.ndarray, start: int = 0) -> np.ndarray:
    """Horizontal pelvis distance (m) of every frame from ``start`` on.
    reactor, actor: (N, T, 22, 3) -> (N, T - start)."""
    return np.linalg.norm(reactor[:, start:, 0, :2] - actor[:, start:, 0, :2], axis=-1)


def wrist_gaps(reactor: np.ndarray, actor: np.ndarray, start: int = 0) -> np.ndarray:
    """Closest of the four reactor-wrist to actor-wrist distances (m) of every frame from
    ``start`` on. reactor, actor: (N, T, 22, 3) -> (N, T - start)."""
    r = reactor[:, start:, list(_WRISTS)]
    a = actor[:, start:, list(_WRISTS)]
    return np.linalg.norm(r[:, :, :, None] - a[:, :, None, :], axis=-1).min((2, 3))


def closest_approach(reactor: np.ndarray, actor: np.ndarray, start: int = 0) -> np.ndarray:
    """Closest horizontal pelvis distance (m) from frame ``start`` on.
    reactor, actor: (N, T, 22, 3) -> (N,)."""
    return pelvis_gaps(reactor, actor, start).min(axis=1)


def facing_error(reactor: np.ndarray, actor: np.ndarray, start: int = 0) -> np.ndarray:
    """Mean angle (degrees) between the reactor's heading and the direction to the actor's
    pelvis, from frame ``start`` on. reactor, actor: (N, T, 22, 3) -> (N,)."""
    fwd = _heading_xy(reactor[:, start:])
    to = actor[:, start:, 0, :2] - reactor[:, start:, 0, :2]
    to = to / np.maximum(np.linalg.norm(to, axis=-1, keepdims=True), 1e-9)
    cos = np.clip(np.sum(fwd * to, -1), -1.0, 1.0)
    return np.degrees(np.arccos(cos)).mean(axis=1)


def closest_wrists(reactor: np.ndarray, actor: np.ndarray, start: int = 0) -> np.ndarray:
    """Closest distance (m) between any reactor wrist and any actor wrist from frame ``start``
    on. reactor, actor: (N, T, 22, 3) -> (N,)."""
    return wrist_gaps(reactor, actor, start).min(axis=1)


def hands_meet(reactor: np.ndarray, actor: np.ndarray, start: int = 0) -> np.ndarray:
    """Whether, in some frame from ``start`` on, a reactor wrist is within :data:`MEET` of an
    actor wrist while the pelvises are at least :data:`APART` apart.
    reactor, actor: (N, T, 22, 3) -> (N,) bool."""
    apart = pelvis_gaps(reactor, actor, start) >= APART
    return np.any((wrist_gaps(reactor, actor, start) <= MEET) & apart, axis=1)


def engagement(reactor: np.ndarray, actor: np.ndarray, kinds, start: int = 0) -> dict:
    """The measures of one set of reactions (see the module docstring), as plain floats.
    reactor, actor: (N, T, 22, 3) (actor: the clean one); kinds: N kind names."""
    kinds = list(kinds)
    face = np.array([k in face_to_face_kinds() for k in kinds])
    contact = np.array([k in CONTACT_KINDS for k in kinds])
    out = {"approach_m": float(closest_approach(reactor, actor, start).mean())}
    if face.any():
        out["facing_deg"] = float(facing_error(reactor[face], actor[face], start).mean())
    if contact.any():
        w = closest_wrists(reactor[contact], actor[contact], start)
        out["wrists_m"] = float(w.mean())
        out["hands_meet"] = float(np.mean(hands_meet(reactor[contact], actor[contact], start)))
        near = closest_approach(reactor[contact], actor[contact], start)
        out["into_actor"] = float(np.mean(near < APART))
    return out


# ----------------------------------------------------------------------------- the split


def load_split(n_clips: int = 600, data_seed: int = 0, frames: int = 150, max_clips: int = 32,
               version: int = 1, contact_clips: int | None = None) -> dict:
    """The test split of ``synth.generate_dataset(n_clips, data_seed, version)``, cropped to
    ``frames``: up to ``contact_clips`` (None: half of ``max_clips``) contact-kind clips (so a
    small subset still holds enough of them), then the others, in index order, at most
    ``max_clips`` (0: all). Only the clips it keeps are
    generated (a clip's split follows from its seed alone). Returns dict(actor, reactor (N, T,
    22, 3), texts (N,), names, kinds)."""
    from humanx_jax.data import synth

    kinds = synth.dataset_kinds(version)
    test = [(i, kinds[i % len(kinds)], synth.clip_seed(data_seed, i)) for i in range(n_clips)]
    test = [x for x in test if synth.split_of(x[2]) == "test"]
    test.sort(key=lambda x: x[1] not in CONTACT_KINDS)    # stable: contact kinds first
    n_contact = max_clips // 2 if contact_clips is None else contact_clips
    clips, taken = [], 0
    for i, kind, cs in test:
        if max_clips and len(clips) >= max_clips:
            break
        if kind in CONTACT_KINDS and max_clips and taken >= n_contact:
            continue
        c = synth.generate_clip(kind, cs, version)
        if c.num_frames >= frames:
            c.name = f"{i:05d}-{kind}-{cs}"
            clips.append(c)
            taken += kind in CONTACT_KINDS
    if not clips:
        raise ValueError(f"no test clip of at least {frames} frames in {n_clips} built-in clips")
    return {"actor": np.stack([c.actor.joints[:frames] for c in clips]),
            "reactor": np.stack([c.reactor.joints[:frames] for c in clips]),
            "texts": [c.text[0] if c.text else "" for c in clips],
            "names": [c.name for c in clips], "kinds": [synth.kind_of(c) for c in clips]}


def _summary(rows: list[dict]) -> dict:
    keys = rows[0].keys()
    return {k: {"mean": float(np.mean([r[k] for r in rows])),
                "per_seed": [float(r[k]) for r in rows]} for k in keys}


def run(checkpoint=None, evaluator=None, n_clips: int = 600, data_seed: int = 0,
        frames: int = 150, max_clips: int = 32, seeds: int = 2, noise_seed: int = 0,
        version: int = 1, fid: bool = True, noise_cfg=None, progress: bool = True,
        contact_clips: int | None = None, contact_guidance: float | dict | None = None) -> dict:
    """Clean and noisy runs of a planner checkpoint (default: the shipped one), with its
    contact guidance or ``contact_guidance`` (as in ``planner.checkpoint.load_planner``). Returns
    {"rows": {name: {measure: {"mean", "per_seed"}}}, "bars": {...}, "config": {...}}."""
    from eval import sweep
    from humanx_jax import skeleton as S
    from humanx_jax.data import noise
    from humanx_jax.checkpoint import ASSETS, default_planner_path

    t_start = time.time()
    path = checkpoint or default_planner_path()
    planner, params, stats, _ = sweep.load_model(path, contact_guidance)
    test = load_split(n_clips, data_seed, frames, max_clips, version, contact_clips)
    actor, gt, kinds = test["actor"], test["reactor"], test["kinds"]
    cfg = noise_cfg or noise.CameraNoise()
    observed = noise.noisy_copy(actor, noise_seed, cfg)
    enc = sweep.prompt_texts(planner, test["texts"]) if any(test["texts"]) else None
    text = sweep.prompt_embeddings(planner, test["texts"], enc)
    has = np.array([1.0 if t else 0.0 for t in test["texts"]], np.float32)
    ev = None
    if fid:
        cached = enc if all(t.strip() for t in test["texts"]) else None
        ev = sweep.load_evaluator(evaluator or ASSETS / "evaluator", planner.cfg.text.encoder,
                                  planner.cfg.text.max_length, cached)
        gt_emb = ev.motion_embed(gt, actor)
    h = planner.h
    dist = S.warmup_distance(planner.cfg)

    def measures(reactor):
        out = engagement(reactor, actor, kinds, start=h)
        if ev is not None:
            from eval import metrics as M

            out["fid"] = float(M.fid(ev.motion_embed(reactor, actor), gt_emb))
        return out

    rows = {"ground truth": _summary([measures(gt)])}
    runs = {"clean": actor, "noisy": observed}
    for name, inp in runs.items():
        warm = sweep.warmup_poses(inp, dist)
        per_seed = []
        for s in range(seeds):
            t0 = time.time()
            reactor, _ = sweep.batched_react(planner, params, stats, inp, text, has, seed=s,
                                             warmup=warm)
            per_seed.append(measures(reactor))
            if progress:
                print(f"{name} seed {s}: {per_seed[-1]} ({time.time() - t0:.0f} s)", flush=True)
        rows[f"planner, {name} input"] = _summary(per_seed)
    clean, noisy = rows["planner, clean input"], rows["planner, noisy input"]
    bars = {}
    for key in ("approach_m", "facing_deg"):
        if key in clean:
            rel = (noisy[key]["mean"] - clean[key]["mean"]) / max(abs(clean[key]["mean"]), 1e-9)
            bars[f"{key}_noisy_vs_clean"] = {"relative": rel, "met": abs(rel) <= 0.10}
    if "hands_meet" in noisy:
        bars["hands_meet_noisy"] = {"share": noisy["hands_meet"]["mean"],
                                    "met": noisy["hands_meet"]["mean"] >= 0.80}
    return {"rows": rows, "bars": bars,
            "config": {"checkpoint": str(path), "clips": len(actor), "frames": frames,
                       "seeds": seeds, "n_clips": n_clips, "data_seed": data_seed,
                       "noise_seed": noise_seed, "version": version,
                       "contact_guidance": planner.cfg.diffusion.contact_guidance,
                       "contact_root": planner.cfg.diffusion.contact_root,
                       "contact_clips": int(sum(k in CONTACT_KINDS for k in kinds)),
                       "face_to_face_clips": int(sum(k in face_to_face_kinds() for k in kinds)),
                       "noise": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
                       "seconds": time.time() - t_start}}


def markdown(result: dict) -> str:
    keys = ["approach_m", "facing_deg", "wrists_m", "hands_meet", "into_actor", "fid"]
    lines = ["| run | " + " | ".join(keys) + " |", "|" + " --- |" * (len(keys) + 1)]
    for name, row in result["rows"].items():
        cells = [f"{row[k]['mean']:.3g}" if k in row else "-" for k in keys]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from humanx_jax.config import add_contact_guidance_args, contact_setting

    p = argparse.ArgumentParser(prog="python -m eval.engagement", description=__doc__.split(
        "\n")[0])
    p.add_argument("--checkpoint", default=None, help="planner folder (default: the shipped one)")
    p.add_argument("--evaluator", default=None)
    p.add_argument("--n-clips", type=int, default=600, help="built-in clips generated")
    p.add_argument("--data-seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=150)
    p.add_argument("--max-clips", type=int, default=32, help="test clips")
    p.add_argument("--contact-clips", type=int, default=None,
                   help="of which contact-kind clips (default: half)")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--noise-seed", type=int, default=0)
    p.add_argument("--synthetic-version", type=int, default=1)
    p.add_argument("--no-fid", action="store_true")
    add_contact_guidance_args(p)
    p.add_argument("--json", default=None, help="write the result here")
    a = p.parse_args(argv)
    result = run(a.checkpoint, a.evaluator, a.n_clips, a.data_seed, a.frames, a.max_clips,
                 a.seeds, a.noise_seed, a.synthetic_version, fid=not a.no_fid,
                 contact_clips=a.contact_clips, contact_guidance=contact_setting(a))
    print(markdown(result))
    print(json.dumps(result["bars"]))
    print(json.dumps(result["config"]))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The built-in procedural two-person interaction dataset (no download needed).

Every clip is an :class:`~humanx_jax.motion.Interaction`: an *actor* who initiates and a *reactor*
who answers after a short reaction delay (0.2-0.6 s), with three text descriptions, at 30 fps, in
the project's world frame (Z up, metres) and skeleton (22 joints, ``REST_POSITIONS`` scaled per
person). Clips are 4-8 s long.

How a body is made (all vectorised over frames; Python loops only over the 22-joint tree,
footsteps and keyframes):

* **Feet first.** A footstep planner (:class:`_Feet`) turns "walk to", "side step", "turn" and
  "stumble back" commands into footprints on the floor. A planted foot is fixed (toe joint on
  z = 0, the HumanML3D/InterHuman floor convention: the lowest foot joint touches the floor); it
  rolls about the toe (heel-off) before lifting, swings along an arc and lands flat.
* **Pelvis from the feet.** The pelvis follows the smoothed centre of the two footprints (with a
  sideways weight shift onto the stance foot and a small vertical bob), plus per-kind shifts,
  drops and tilts. Wherever a leg could not reach its foot, the pelvis is lowered (smoothly and
  conservatively), so the leg IK target is always reachable and planted feet never slide.
* **Rigid bones.** Legs and arms are placed by analytic two-bone IK (knees bend forward, elbows
  point down/back/out) and every segment gets a global rotation; positions come from forward
  kinematics of the per-person scaled rest offsets, so bone lengths are constant to float
  precision. Local rotations (``(w, x, y, z)``, relative to the parent, joint 0 global) are
  returned too and reproduce the joints through :func:`humanx_jax.skeleton.forward_kinematics`.
* **Upper body.** Spine bend/twist/roll channels (bows, leans, dodges, breathing), a neck/head
  look-at towards the partner, and hand targets that come from the partner's body (hands meet in
  handshakes, high fives, passes and pulls; wrists go behind the partner's back in a hug; a push
  lands on the chest; a punch goes where the head was).

Kinds (:data:`KINDS`, 15): handshake, high_five, wave_back, hug, push (the reactor stumbles
back 1-3 steps), pull_by_hand, bow, walk_together, dance_mirror, dodge_punch (the actor lunges
and punches at where the reactor's head was; the reactor leans, ducks, sways back or steps
aside), pass_object, sit_beside (deep squat on the floor, no chair), follow, back_away,
point_and_look.

Guarantees (checked on every clip, tests/test_synth.py measures them): bone lengths constant;
the lowest foot joint is on the floor (|z| < 1 cm) in every frame and never below -5 mm; foot
skating well under 5 mm/frame (about 0.3 mm/frame on average); pelvises more than 0.3 m apart
horizontally (0.2 m in hugs); in handshake / high_five / pass_object / pull_by_hand a wrist of
each person comes within 8 cm of the other's; hug wrists end behind the partner's back; a push
reaches the chest; a punch never comes within 10 cm of the head; face-to-face kinds
(:data:`FACE_TO_FACE`) face each other; the actor moves first. A try that fails a check is
redrawn from the next derived seed (rare: about 1 in 600).

Randomised per clip: body heights (1.5-1.9 m, each person), distances, approach mode and
direction, walking gait, timing, reaction delay, amplitudes, handedness (left-hand variants are
exact mirror images of the right-hand ones, with the text's hand word swapped), and the world
heading and offset of the whole scene.

Where the pieces are: the joint ids, easing, keyframes and two-bone IK in
:mod:`~humanx_jax.data.synth_poses`; the footstep planner, body solver and per-clip scene in
:mod:`~humanx_jax.data.synth_body`; the 15 kinds in :mod:`~humanx_jax.data.synth_kinds_touch`
and :mod:`~humanx_jax.data.synth_kinds_apart`, listed in :mod:`~humanx_jax.data.synth_kinds`;
version 2's lively scene and locomotion kinds in :mod:`~humanx_jax.data.synth_locomotion`. This
module mirrors, places and checks the clips and makes the datasets.

Public API: :data:`KINDS`, :func:`generate_clip`, :func:`generate_clip_info`,
:func:`generate_dataset`, :func:`clip_seed`, :func:`split_of`, :func:`kind_of`,
:func:`write_dataset`, :func:`dataset_report`, :func:`dataset_kinds`.
"""

from __future__ import annotations

import hashlib
import json
import math
import zlib
from pathlib import Path

import numpy as np

from humanx_jax.data import synth_kinds, synth_locomotion
from humanx_jax.data.synth_body import (HEIGHT_RANGE, MAX_FRAMES, MIN_FRAMES,  # noqa: F401
                                        REACTION_DELAY, _Scene)
from humanx_jax.data.synth_kinds import HAND_CONTACT, KINDS  # noqa: F401 (re-exported)
from humanx_jax.data.synth_kinds_apart import PUNCH_CLEARANCE
from humanx_jax.data.synth_poses import (_HEAD, _SPINE3, _UP, _apply, _bucketed, _fk,
                                         _horizontal, _matrix_to_quat_jit, _unit, _yaw_matrix)
from humanx_jax.motion import Interaction, Motion, atomic_write, save_npz
from humanx_jax.skeleton import FPS, MIRROR, NUM_JOINTS, PARENTS

# Kinds in which the two people face each other during the interaction (version 1's and the
# locomotion kinds').
FACE_TO_FACE = synth_kinds.FACE_TO_FACE | synth_locomotion.FACE_TO_FACE
MIN_PELVIS_DISTANCE = 0.3          # m, horizontal, every kind but hug
MIN_PELVIS_DISTANCE_HUG = 0.2
WRIST_CONTACT = 0.08               # m
VERSIONS = (1, 2, 3)               # set versions: 1 the first set, 2 synth_locomotion's, 3 the
                                   # first set's kinds with far-off reactors that walk up

_MAX_ATTEMPTS = 12
# {kind: kind function} for every kind of both versions.
_KIND_FN = {**synth_kinds.KIND_FN, **synth_locomotion.KIND_FN}


def _pick(rng, options, k=3):
    idx = rng.choice(len(options), size=k, replace=False)
    return [options[i] for i in idx]


# ------------------------------------------------------------------------------------------
# Assembly: mirror, world transform, rotations, checks
# ------------------------------------------------------------------------------------------

_M = np.diag([1.0, -1.0, 1.0])


def _mirror(joints, rot):
    """Reflect y -> -y and swap left/right joints. joints (T,22,3), rot (T,22,3,3)."""
    j = joints.copy()
    j[..., 1] *= -1.0
    r = _M @ rot @ _M
    return j[:, list(MIRROR)], r[:, list(MIRROR)]


def _local_quats(rot):
    """Global rotations (T,22,3,3) -> local (w,x,y,z) quaternions (T,22,4)."""
    loc = np.empty_like(rot)
    loc[:, 0] = rot[:, 0]
    for j in range(1, NUM_JOINTS):
        loc[:, j] = np.swapaxes(rot[:, PARENTS[j]], -1, -2) @ rot[:, j]
    T = rot.shape[0]
    q = _bucketed(_matrix_to_quat_jit, loc.reshape(T * NUM_JOINTS, 3, 3)).reshape(T, NUM_JOINTS, 4)
    # Sign-continuous over time (q and -q are the same rotation; no flips between frames).
    flips = np.where(np.sum(q[1:] * q[:-1], axis=-1) < 0.0, -1.0, 1.0)
    q[1:] *= np.cumprod(flips, axis=0)[..., None]
    return q


def _check(kind, ja, jb, info) -> str | None:
    """Physical checks on a finished clip (world joints (T,22,3) each). None when it passes,
    else the reason."""
    foot = [7, 8, 10, 11]
    for name, j in (("actor", ja), ("reactor", jb)):
        low = j[:, foot, 2].min(axis=1)
        if low.min() < -0.005:
            return f"{name} foot below floor ({low.min():.4f})"
        if low.min() > 0.01:
            return f"{name} never touches the floor ({low.min():.4f})"
    d = np.linalg.norm(ja[:, 0, :2] - jb[:, 0, :2], axis=-1)
    lim = MIN_PELVIS_DISTANCE_HUG if kind == "hug" else MIN_PELVIS_DISTANCE
    if d.min() <= lim:
        return f"pelvises {d.min():.3f} m apart"
    contact = info["contact"]
    if not contact.any():
        return "no contact frames"
    for ka, kb in info["hand_pairs"]:
        g = np.linalg.norm(ja[:, 20 + ka] - jb[:, 20 + kb], axis=-1)
        if g[contact].min() >= WRIST_CONTACT:
            return f"wrists never meet ({g[contact].min():.3f})"
    if kind == "hug":
        for who, partner in ((ja, jb), (jb, ja)):
            fwd = _unit(_horizontal(np.cross(partner[:, 1] - partner[:, 2] + partner[:, 16]
                                             - partner[:, 17], _UP)))
            for w in (20, 21):
                depth = np.sum((who[:, w] - partner[:, _SPINE3]) * fwd, -1)
                if depth[contact].max() >= 0.0:
                    return f"hug wrist not behind the back ({depth[contact].max():.3f})"
    if kind == "push":
        g = np.minimum(np.linalg.norm(ja[:, 20] - jb[:, _SPINE3], axis=-1),
                       np.linalg.norm(ja[:, 21] - jb[:, _SPINE3], axis=-1))
        if g.min() > 0.18:
            return f"push does not reach the chest ({g.min():.3f})"
    if kind == "dodge_punch":
        g = np.linalg.norm(ja[:, 20:22] - jb[:, None, _HEAD], axis=-1).min()
        if g <= PUNCH_CLEARANCE:
            return f"punch hits the head ({g:.3f})"
    if kind in FACE_TO_FACE:
        for who, partner in ((ja, jb), (jb, ja)):
            fwd = _unit(_horizontal(np.cross(who[:, 1] - who[:, 2] + who[:, 16] - who[:, 17], _UP)))
            to = _unit(_horizontal(partner[:, 0] - who[:, 0]))
            cosang = np.sum(fwd * to, -1)
            if np.median(cosang[contact]) < math.cos(math.radians(35)):
                return "not facing each other"
    return None


def clip_seed(seed: int, index: int) -> int:
    """Seed of clip ``index`` of a dataset made with ``seed`` (a 31-bit int)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] & 0x7FFFFFFF)


def _kind_rng(kind: str, seed: int, attempt: int):
    return np.random.default_rng(np.random.SeedSequence(
        [int(seed) & 0xFFFFFFFF, zlib.crc32(kind.encode()), attempt]))


def _build(kind: str, seed: int, attempt: int, version: int = 1):
    """One generation try: (scene, hand, [(joints, global rots, scale)] x2, texts, info, rng)."""
    rng = _kind_rng(kind, seed, attempt)
    if version == 2:
        sc = synth_locomotion.LivelyScene(rng, kind)
    else:   # 3: version 1's scene, its face-to-face openings drawn with far-off reactors
        sc = _Scene(rng, kind, far_reactor=version == 3)
    hand = "left" if rng.random() < 0.3 else "right"
    world_yaw = rng.uniform(-np.pi, np.pi)
    world_off = rng.uniform(-2.0, 2.0, size=2)
    A, B, texts, info = _KIND_FN[kind](sc)
    if hand == "left":   # mirrored below: the hands swap sides
        info["hand_pairs"] = [(1 - a, 1 - b) for a, b in info["hand_pairs"]]
        if "rhand" in info:
            info["rhand"] = 1 - info["rhand"]
    people = []
    for body in (A, B):
        rot = body.rot
        joints = _fk(rot, body.joints[:, 0], body.off)
        if hand == "left":
            joints, rot = _mirror(joints, rot)
        rz = _yaw_matrix(np.full(body.T, world_yaw))
        rot = rz[:, None] @ rot
        joints = _apply(rz[:, None], joints)
        joints[..., :2] += world_off
        people.append((joints, rot, body.s))
    return sc, hand, people, texts, info, rng


def generate_clip_info(kind: str, seed: int, version: int = 1) -> tuple[Interaction, dict]:
    """One clip of ``kind`` from ``seed`` plus generation details.

    Returns (Interaction, info) with info keys: kind, seed, hand ("right"/"left"), heights
    (actor, reactor) in m, delay (s), mode (how they came together), contact ((T,) bool: the
    interaction frames, e.g. hands clasped), attempts (generation tries that passed the physical
    checks at the last one), key_frame (int, the middle contact frame). version: 1 (the first
    set) or 2 (lively people and the locomotion kinds of :mod:`synth_locomotion`, which are
    made in version 2's style whatever ``version`` says).
    """
    version = 2 if kind in synth_locomotion.KIND_FN else _version(version)
    if kind not in _KIND_FN:
        raise ValueError(f"unknown synthetic kind {kind!r}; expected one of {', '.join(KINDS)}")
    reason = None
    for attempt in range(_MAX_ATTEMPTS):
        sc, hand, people, texts, info, rng = _build(kind, seed, attempt, version)
        reason = _check(kind, people[0][0], people[1][0], info)
        if reason is None and version == 2:
            reason = synth_locomotion.check(kind, people, info)
        if reason is None:
            break
    else:
        raise RuntimeError(f"synth: {kind} seed {seed}: no valid clip in {_MAX_ATTEMPTS} tries "
                           f"(last failure: {reason})")
    other = "right" if hand == "left" else "left"
    rhand = info.get("rhand", 1)
    rhand_word = ("left", "right")[rhand]
    fill = {"hand": hand, "other": other, "dodge": info.get("dodge", "dodges"),
            "rhand": rhand_word}
    chosen = [s.format(**fill) for s in _pick(rng, texts, 3)]
    name = f"{kind}-{int(seed)}"
    motions = [Motion(j.astype(np.float32), fps=FPS, rotations=_local_quats(r).astype(np.float32),
                      scale=s, text=tuple(chosen), name=name) for j, r, s in people]
    inter = Interaction(motions[0], motions[1], text=tuple(chosen), name=name)
    contact = info["contact"]
    idx = np.flatnonzero(contact)
    out = {"kind": kind, "seed": int(seed), "hand": hand,
           "heights": (float(sc.heights[0]), float(sc.heights[1])), "delay": sc.delay,
           "mode": str(info.get("mode", "")), "contact": contact, "attempts": attempt + 1,
           "key_frame": int(idx[len(idx) // 2]) if len(idx) else inter.num_frames // 2}
    return inter, out


def generate_clip(kind: str, seed: int, version: int = 1) -> Interaction:
    """One synthetic two-person clip of ``kind`` (one of :data:`KINDS`), deterministic in
    ``seed``. Actor and reactor joints (T, 22, 3) float32, local rotations (T, 22, 4), 30 fps,
    4-8 s, three text descriptions; named ``"<kind>-<seed>"``."""
    return generate_clip_info(kind, seed, version)[0]


def generate_dataset(n: int, seed: int = 0, version: int = 1, splits=None,
                     limit: int | None = None) -> list[Interaction]:
    """``n`` clips; clip i has kind ``KINDS[i % len(KINDS)]`` and seed ``clip_seed(seed, i)``,
    and is named ``"<i:05d>-<kind>-<clip seed>"`` (see :func:`kind_of`, :func:`split_of`).
    version 2 (config ``data.synthetic_version``): kinds from ``synth_locomotion.kind_cycle()``
    made in its lively style; version 1 (the default) is the first set, unchanged; version 3:
    version 1's kinds and scenes, but a face-to-face clip more often opens with the reactor
    standing 0.5-1.5 m farther off and walking up to the actor (``synth_body._face_prelude``'s
    ``reactor_walks``), so that a planner sees contact reached from a distance.
    splits: e.g. ``("test",)``: only the clips of those splits, the others not generated at all
    (a clip's split follows from its seed alone, so the kept clips are the ones the whole set
    holds); limit: stop after that many kept clips."""
    out = []
    kinds = dataset_kinds(version)
    for i in range(int(n)):
        if limit is not None and len(out) >= limit:
            break
        kind = kinds[i % len(kinds)]
        cs = clip_seed(seed, i)
        if splits is not None and split_of(cs) not in splits:
            continue
        clip = generate_clip(kind, cs, version)
        clip.name = f"{i:05d}-{kind}-{cs}"
        clip.actor.name = clip.reactor.name = clip.name
        out.append(clip)
    return out


def _seed_from(item) -> int:
    if isinstance(item, Interaction):
        item = item.name
    if isinstance(item, str):
        tail = item.rsplit("-", 1)[-1]
        if not tail.isdigit():
            raise ValueError(f"split_of: cannot read a clip seed from the name {item!r}")
        return int(tail)
    return int(item)


def split_of(clip) -> str:
    """"train" | "val" | "test" for a clip seed (int), a clip name or a synthetic Interaction:
    a hash of the seed, about 80/10/10."""
    h = hashlib.blake2b(str(_seed_from(clip)).encode(), digest_size=8).digest()
    r = int.from_bytes(h, "little") % 100
    return "train" if r < 80 else "val" if r < 90 else "test"


def kind_of(clip) -> str:
    """The kind of a synthetic clip (Interaction or name)."""
    name = clip.name if isinstance(clip, Interaction) else str(clip)
    for part in name.split("-"):
        if part in _KIND_FN:
            return part
    raise ValueError(f"kind_of: {name!r} is not a synthetic clip name")


def write_dataset(out_dir, n: int, seed: int = 0, progress: bool = True,
                  version: int = 1) -> Path:
    """Write ``n`` clips to ``out_dir/clips/<name>.npz`` and ``out_dir/index.json``.

    index.json: ``{"generator": ..., "seed", "n", "fps", "clips": [{"name", "kind", "split",
    "frames", "texts", "seed"}, ...]}``. Every file is written atomically. Returns the index path.
    """
    out = Path(out_dir)
    (out / "clips").mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=int(n), desc="synth", unit="clip")
    items = []
    kinds = dataset_kinds(version)
    for i in range(int(n)):
        kind = kinds[i % len(kinds)]
        cs = clip_seed(seed, i)
        clip = generate_clip(kind, cs, version)
        clip.name = f"{i:05d}-{kind}-{cs}"
        clip.actor.name = clip.reactor.name = clip.name
        save_npz(out / "clips" / f"{clip.name}.npz", clip)
        items.append({"name": clip.name, "kind": kind, "split": split_of(cs),
                      "frames": clip.num_frames, "texts": list(clip.text), "seed": cs})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    index = {"generator": "humanx_jax.data.synth", "seed": int(seed), "n": int(n), "fps": FPS,
             "kinds": list(kinds), "clips": items}
    if version != 1:
        index["version"] = int(version)
    text = json.dumps(index, indent=1)

    def _write(tmp):
        Path(tmp).write_text(text)

    return atomic_write(out / "index.json", _write)


def foot_skating_np(joints, fps: float = FPS, height=(0.12, 0.06), speed: float = 0.5) -> float:
    """NumPy twin of :func:`humanx_jax.data.ops.foot_skating` for host-side reports (the jnp
    version recompiles for every new clip length when called eagerly). Same definition: mean xy
    slide (m) per (frame, foot joint) in contact, contact = below ``height`` (ankle, foot) and
    slower than ``speed`` (backward difference; frame 0 uses the forward one).
    joints: (T, 22, 3) -> float (metres)."""
    j = np.asarray(joints, np.float32)[:, [7, 10, 8, 11]]
    vel = np.diff(j, axis=0) * fps
    vel = np.concatenate([vel[:1], vel], axis=0)
    thr = np.array([height[0], height[1], height[0], height[1]], np.float32)
    contact = (j[..., 2] < thr) & (np.linalg.norm(vel, axis=-1) < speed)
    slide = np.linalg.norm(j[1:, :, :2] - j[:-1, :, :2], axis=-1)
    c = contact[1:]
    return float(np.sum(slide * c) / max(float(c.sum()), 1.0))


def dataset_report(clips) -> dict:
    """Per-kind summary of synthetic clips (for ``humanx data check``).

    clips: Interactions (names as made by this module). Returns {kind: {"count", "mean_frames",
    "skating_mm" (mean foot slide per contact frame, both people, as ops.foot_skating),
    "lowest_foot_mm" (lowest foot joint over the clips), "min_partner_distance_m" (closest
    horizontal pelvis distance)}} plus "all" over every clip.
    """
    rows: dict[str, list] = {}
    for c in clips:
        k = kind_of(c)
        ja, jb = c.actor.joints, c.reactor.joints
        sk = 0.5 * (foot_skating_np(ja, c.fps) + foot_skating_np(jb, c.fps)) * 1000.0
        low = float(min(ja[:, [7, 8, 10, 11], 2].min(), jb[:, [7, 8, 10, 11], 2].min())) * 1000.0
        dist = float(np.linalg.norm(ja[:, 0, :2] - jb[:, 0, :2], axis=-1).min())
        for key in (k, "all"):
            rows.setdefault(key, []).append((c.num_frames, sk, low, dist))
    out = {}
    for key in [k for k in _KIND_FN if k in rows] + ["all"]:
        r = rows[key]
        a = np.array(r, np.float64)
        out[key] = {"count": len(r), "mean_frames": float(a[:, 0].mean()),
                    "skating_mm": float(a[:, 1].mean()), "lowest_foot_mm": float(a[:, 2].min()),
                    "min_partner_distance_m": float(a[:, 3].min())}
    return out


def _version(version) -> int:
    if int(version) not in VERSIONS:
        raise ValueError(f"synthetic set version {version!r}: expected one of {VERSIONS}")
    return int(version)


def dataset_kinds(version: int = 1) -> tuple[str, ...]:
    """The kinds of a dataset's clips in order (clip i: ``[i % len]``) for a set version."""
    return synth_locomotion.kind_cycle() if _version(version) == 2 else KINDS

"""The tracking environment's motion library: reference clips concatenated on the accelerator.

A :class:`MotionLib` holds F frames of C clips, concatenated (clip c is rows
``offsets[c] : offsets[c] + lengths[c]``), 30 fps:

- the reactor's reference (what the humanoid tracks), recomputed with the humanoid model's bone
  offsets (``skeleton.forward_kinematics`` of the clip's local rotations with
  ``skeleton.rest_offsets(scale)``), so a reference is exactly reachable by the model:
  ``joints (F, 22, 3)``, local rotations ``local_quats (F, 22, 4)``, global rotations
  ``global_quats (F, 22, 4)``, joint linear velocities ``joint_vel (F, 22, 3)`` (m/s) and
  angular velocities ``joint_angvel (F, 22, 3)`` (rad/s, world frame), the root's linear
  velocity ``root_vel (F, 3)`` (world) and angular velocity ``root_angvel_local (F, 3)`` (in the
  root's own frame, as MuJoCo's free-joint qvel[3:6] wants it), hinge velocities
  ``hinge_vel (F, 63)`` (qvel[6:] order). Velocities are forward finite differences
  (frame t -> t+1; the last frame of a clip repeats the previous one's).
- the actor: ``actor (F, 22, 3)`` (captured joints) and ``pred_actor (F, 22, 3)``, the planner's
  predicted actor (defaults to the real actor); ``present (C,)`` is False for single-person
  clips, whose actor is a standing pose ``ABSENT_DISTANCE`` (100 m) away along +X.

Retargeting: a clip is played on a model of scale ``s_model`` by scaling the whole scene (the
reactor's root trajectory and the actor) about the world origin by :func:`scene_scale`, the
model's leg length (hip-knee-ankle) over the reactor's measured one. The reference then uses
the model's own bones, each ankle is tilted by one constant rotation per clip so the model's
soles are flat where the capture's feet are planted (:func:`level_feet`: a capture's toe joint
sits at another height above its ankle than the model's), and each clip is shifted vertically so
the lowest corner of the model's foot boxes (:func:`lowest_sole_z`) is on z = 0 in its
10th-percentile frame.

Builders: :func:`from_interactions` (synthetic set and planner outputs -- the same
``Interaction`` container, planner outputs optionally with the planner's predicted actor),
:func:`from_motions` (single-person captures, e.g. CMU; local rotations from
``data.ik.rotations_from_positions`` where the Motion has none). Look-ups :func:`sample` and
:func:`frame` are jit-able pure functions of the library (a pytree).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.data.loaders import call_bucketed
from humanx_jax.motion import Interaction, Motion, MotionFormatError

from envs import humanoid as H

FPS = S.FPS
ABSENT_DISTANCE = 100.0   # m: where an absent actor stands (along +X from the origin)
LIB_VERSION = 4           # bump when a builder's output changes (cached libraries are keyed on it)
MIN_CLIP_FRAMES = 2       # a clip needs a frame to start on and one to track


@struct.dataclass
class MotionLib:
    """Concatenated reference clips (a pytree of jnp arrays; F frames, C clips)."""

    joints: jax.Array            # (F, 22, 3) reactor reference joint positions (model offsets)
    local_quats: jax.Array       # (F, 22, 4) reactor local rotations (joint 0 global)
    global_quats: jax.Array      # (F, 22, 4) reactor global joint rotations
    joint_vel: jax.Array         # (F, 22, 3) m/s, world
    joint_angvel: jax.Array      # (F, 22, 3) rad/s, world
    root_vel: jax.Array          # (F, 3) m/s, world
    root_angvel_local: jax.Array  # (F, 3) rad/s, root frame (free-joint qvel[3:6])
    hinge_vel: jax.Array         # (F, 63) rad/s, qvel[6:] order
    actor: jax.Array             # (F, 22, 3) captured actor joints
    pred_actor: jax.Array        # (F, 22, 3) the planner's predicted actor (default: actor)
    offsets: jax.Array           # (C,) int32 first row of each clip
    lengths: jax.Array           # (C,) int32 frames per clip
    present: jax.Array           # (C,) bool: clip has a real actor
    clip_of_frame: jax.Array     # (F,) int32
    scale: float = struct.field(pytree_node=False, default=1.0)
    names: tuple = struct.field(pytree_node=False, default=())

    @property
    def num_clips(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])


@struct.dataclass
class Frame:
    """One reference frame (all fields as in :class:`MotionLib`, without the frame axis)."""

    joints: jax.Array            # (22, 3)
    local_quats: jax.Array       # (22, 4)
    global_quats: jax.Array      # (22, 4)
    joint_vel: jax.Array         # (22, 3)
    joint_angvel: jax.Array      # (22, 3)
    root_vel: jax.Array          # (3,)
    root_angvel_local: jax.Array  # (3,)
    hinge_vel: jax.Array         # (63,)
    actor: jax.Array             # (22, 3)
    pred_actor: jax.Array        # (22, 3)
    present: jax.Array           # () bool


# --------------------------------------------------------------------------------------------
def standing_local_quats(yaw: float = 0.0) -> np.ndarray:
    """Local rotations of the relaxed standing pose (arms down 80 deg, as
    ``skeleton.standing_pose``), facing ``yaw``. -> (22, 4) float32."""
    q = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (S.NUM_JOINTS, 1))
    ang = np.deg2rad(80.0)
    q[16] = [np.cos(-ang / 2), np.sin(-ang / 2), 0.0, 0.0]
    q[17] = [np.cos(ang / 2), np.sin(ang / 2), 0.0, 0.0]
    q[0] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    return q


def standing_motion(num_frames: int, scale: float = 1.0, root_xy=(0.0, 0.0),
                    yaw: float = 0.0) -> Motion:
    """A still standing clip on the model's floor convention (soles on z = 0): the pose of
    :func:`standing_local_quats` with the pelvis at ``humanoid.standing_root_height(scale)``."""
    q = standing_local_quats(yaw)
    root = np.array([root_xy[0], root_xy[1], H.standing_root_height(scale)], np.float32)
    with jax.ensure_compile_time_eval():  # concrete even when first called under a jit trace
        pos, _ = S.forward_kinematics(q, root, S.rest_offsets(scale))
        pos = np.asarray(pos, np.float32)
    return Motion(joints=np.repeat(pos[None], num_frames, 0),
                  rotations=np.repeat(q[None], num_frames, 0), scale=scale, name="standing")


def absent_actor(num_frames: int, scale: float = 1.0) -> np.ndarray:
    """Standing actor ABSENT_DISTANCE away along +X, facing -X. -> (T, 22, 3)."""
    return standing_motion(num_frames, scale, (ABSENT_DISTANCE, 0.0), np.pi).joints


def _fd(x: np.ndarray) -> np.ndarray:
    """Forward difference along axis 0 times FPS, last row repeated. x: (T, ...) -> (T, ...)."""
    if len(x) < 2:
        return np.zeros_like(x)
    d = (x[1:] - x[:-1]) * FPS
    return np.concatenate([d, d[-1:]], 0)


@functools.lru_cache(maxsize=8)
def _kinematics_kernel(scale: float):
    """jit: (rot (T, 22, 4), root (T, 3)) -> normalised rot, FK joints (T, 22, 3), global rots,
    hinge angles (T, 63), world and root-local angular velocities (T, 22, 3) / (T, 3) of the
    forward differences (row T-1 meaningless: it wraps around to row 0), lowest foot-box
    corner height (T,) (:func:`lowest_sole_z`)."""
    off = S.rest_offsets(scale)

    @jax.jit
    def kernel(rot, root):
        rot = R.quat_normalize(rot)
        pos, glob = S.forward_kinematics(rot, root, off)
        hinge = H.hinge_targets(rot)
        nxt = lambda x: jnp.roll(x, -1, axis=0)  # noqa: E731
        ang_w = R.quat_to_axis_angle(R.quat_mul(nxt(glob), R.quat_conj(glob))) * FPS
        ang_l = R.quat_to_axis_angle(R.quat_mul(R.quat_conj(rot[:, 0]), nxt(rot[:, 0]))) * FPS
        return rot, pos, glob, hinge, ang_w, ang_l, lowest_sole_z(pos, glob, scale)

    return kernel


ANKLES = (7, 8)
LEVEL_MIN_DEG = 2.0          # a planted sole tilted less than this is left alone
LEVEL_PLANTED_SPEED = 0.3    # m/s: an ankle slower than this, ...
LEVEL_PLANTED_HEIGHT = 0.03  # m: ... and within this of its clip's lowest 10 %, is planted


def level_feet(rot: np.ndarray, joints: np.ndarray, global_quats: np.ndarray):
    """Retargeting fix for captures of another skeleton: tilt each ankle by one constant local
    rotation per clip so the model's sole is flat where the foot is planted.

    A capture's toe joint sits at a different height above its ankle than the model's
    (``humanoid.SOLE_BELOW_ANKLE``), so inverse kinematics onto the model's bones pitches the foot:
    on the CMU captures the planted soles were tilted toes-up and the reference floated the toes
    ~5 cm above the floor, a pose no PD-driven body can hold. For each ankle, in its planted frames
    (slower than ``LEVEL_PLANTED_SPEED`` and within ``LEVEL_PLANTED_HEIGHT`` of the clip's 10th
    percentile ankle height), world up is expressed in the ankle's frame and averaged; the local
    rotation taking the sole's normal (+z of the ankle body) onto that mean is appended to the
    ankle's local rotation in every frame (the toe follows). Tilts under ``LEVEL_MIN_DEG`` (the
    built-in set's clips, made on the model's own skeleton) are left unchanged.

    rot: (T, 22, 4) local rotations; joints, global_quats: (T, 22, 3) / (T, 22, 4) their forward
    kinematics. -> (rot (T, 22, 4), changed: bool).
    """
    out, changed = np.array(rot, np.float32), False
    if len(rot) < 2:
        return out, changed
    for a in ANKLES:
        z = joints[:, a, 2]
        speed = np.linalg.norm(np.diff(joints[:, a], axis=0), axis=-1) * FPS
        speed = np.concatenate([speed, speed[-1:]])
        planted = (speed < LEVEL_PLANTED_SPEED) & (z < np.percentile(z, 10) + LEVEL_PLANTED_HEIGHT)
        if not planted.any():
            continue
        q = np.asarray(global_quats[planted, a], np.float32)
        up = np.asarray(R.quat_rotate(R.quat_conj(q), np.broadcast_to(
            np.array([0.0, 0.0, 1.0], np.float32), (len(q), 3))))
        mean_up = up.mean(0)
        mean_up /= max(float(np.linalg.norm(mean_up)), 1e-8)
        if np.degrees(np.arccos(np.clip(mean_up[2], -1.0, 1.0))) < LEVEL_MIN_DEG:
            continue
        delta = np.asarray(R.quat_between(np.array([0.0, 0.0, 1.0], np.float32), mean_up))
        out[:, a] = np.asarray(R.quat_mul(out[:, a], np.broadcast_to(delta, out[:, a].shape)))
        changed = True
    return out, changed


def lowest_sole_z(joints, global_quats, scale: float):
    """Height of the lowest corner of the model's foot boxes (humanoid.sole_points) in each
    frame of a pose (jit-able). joints: (T, 22, 3); global_quats: (T, 22, 4) -> (T,) m."""
    pts = jnp.asarray(H.sole_points(scale))                           # (4 bodies, 4 corners, 3)
    fj = list(H.FOOT_JOINTS)
    q = jnp.asarray(global_quats, jnp.float32)[:, fj, None, :]        # (T, 4, 1, 4)
    q = jnp.broadcast_to(q, q.shape[:2] + (pts.shape[1], 4))
    world = R.quat_rotate(q, jnp.broadcast_to(pts, q.shape[:3] + (3,)))
    z = world[..., 2] + jnp.asarray(joints, jnp.float32)[:, fj, 2][..., None]
    return z.reshape(z.shape[0], -1).min(-1)


_hinge_vel_kernel = jax.jit(lambda hinge: H.hinge_velocities(hinge, FPS))


def _hinge_velocities(hinge: np.ndarray) -> np.ndarray:
    """:func:`envs.humanoid.hinge_velocities` of one clip, compiled once per bucket length
    (called op by op it compiled every op for every clip length: ~1 s a clip).
    hinge: (T, 63) -> (T, 63) float32 rad/s."""
    if len(hinge) < 2:
        return np.zeros_like(hinge, np.float32)
    vel = np.array(call_bucketed(_hinge_vel_kernel, hinge), np.float32)
    vel[-1] = vel[-2]    # the padding (copies of the last frame) made the last difference 0
    return vel


def _clip_arrays(name: str, rot: np.ndarray, root: np.ndarray, actor: np.ndarray,
                 pred: np.ndarray, scale: float, retargeted: bool = False) -> dict:
    """Per-clip arrays (see MotionLib) from local rotations (T, 22, 4), root (T, 3), actor and
    predicted actor (T, 22, 3), all already at the model scale. ``retargeted``: the rotations
    came from inverse kinematics of another skeleton's joints (:func:`level_feet` then
    levels the feet)."""
    T = len(rot)
    if T < MIN_CLIP_FRAMES:
        raise MotionFormatError(f"envs/motion_lib.py: clip {name!r} has {T} frame(s); "
                                f"need at least {MIN_CLIP_FRAMES}")
    for what, a in (("rotations", rot), ("root", root), ("actor", actor),
                    ("predicted actor", pred)):
        bad = ~np.isfinite(a.reshape(T, -1)).all(-1)
        if bad.any():
            raise MotionFormatError(f"envs/motion_lib.py: clip {name!r}: non-finite {what} at "
                                    f"frame {int(np.argmax(bad))}")
    norms = np.linalg.norm(rot, axis=-1)
    if np.abs(norms - 1).max() > 1e-2:
        f = int(np.argmax(np.abs(norms - 1).max(-1)))
        raise MotionFormatError(f"envs/motion_lib.py: clip {name!r}: rotations are not unit "
                                f"quaternions at frame {f}")
    kernel = _kinematics_kernel(float(scale))
    rot, pos, glob, hinge, ang_w, ang_l, low = call_bucketed(kernel, rot, root.astype(np.float32))
    rot, levelled = level_feet(rot, pos, glob) if retargeted else (rot, False)
    if levelled:
        rot, pos, glob, hinge, ang_w, ang_l, low = call_bucketed(kernel, rot,
                                                                 root.astype(np.float32))
    # floor: the model's feet differ from the capture's; put the lowest corner of the model's
    # foot boxes (posed by the clip) on z = 0 in the clip's 10th-percentile frame
    pos = pos.copy()
    pos[..., 2] -= np.percentile(low, 10)
    hinge_vel = _hinge_velocities(hinge)
    ang_w = np.concatenate([ang_w[:-1], ang_w[-2:-1]], 0)
    ang_l = np.concatenate([ang_l[:-1], ang_l[-2:-1]], 0)
    return dict(joints=pos, local_quats=rot, global_quats=glob, joint_vel=_fd(pos),
                joint_angvel=ang_w.astype(np.float32), root_vel=_fd(pos[:, 0]),
                root_angvel_local=ang_l.astype(np.float32), hinge_vel=hinge_vel,
                actor=actor.astype(np.float32), pred_actor=pred.astype(np.float32))


def _assemble(per_clip: list[dict], present: list[bool], names: list[str],
              scale: float) -> MotionLib:
    if not per_clip:
        raise MotionFormatError("envs/motion_lib.py: no clips given")
    lengths = np.array([len(c["joints"]) for c in per_clip], np.int32)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int32)
    cat = {k: jnp.asarray(np.concatenate([c[k] for c in per_clip], 0)) for k in per_clip[0]}
    return MotionLib(**cat, offsets=jnp.asarray(offsets), lengths=jnp.asarray(lengths),
                     present=jnp.asarray(np.array(present, bool)),
                     clip_of_frame=jnp.asarray(np.repeat(np.arange(len(lengths)), lengths)
                                               .astype(np.int32)),
                     scale=float(scale), names=tuple(names))


def _leg_length(joints: np.ndarray) -> float:
    """Median hip-knee-ankle length (m), mean of both legs. joints: (T, 22, 3) or (22, 3)."""
    j = np.asarray(joints, np.float64).reshape(-1, S.NUM_JOINTS, 3)
    seg = lambda a, b: np.median(np.linalg.norm(j[:, a] - j[:, b], axis=-1))  # noqa: E731
    return 0.5 * (seg(1, 4) + seg(4, 7) + seg(2, 5) + seg(5, 8))


def scene_scale(m: Motion, scale: float) -> float:
    """Factor applied to a clip's root trajectory (and its actor) to play it on a model of body
    scale ``scale``: the model's leg length over the clip's measured one, so the pelvis height
    fits the model's legs (Motion.scale is not relied on: loaders leave it at 1)."""
    model = _leg_length(H.rest_joint_positions(scale))
    clip = _leg_length(m.joints)
    if not np.isfinite(clip) or clip < 1e-3:
        raise MotionFormatError(f"envs/motion_lib.py: clip {m.name!r}: degenerate legs "
                                f"(length {clip})")
    return float(model / clip)


def _rotations_of(m: Motion, name: str) -> np.ndarray:
    if m.rotations is not None:
        return np.asarray(m.rotations, np.float32)
    from humanx_jax.data.ik import rotations_from_positions
    return np.asarray(rotations_from_positions(m.joints), np.float32)


def _check_fps(m: Motion, name: str) -> None:
    if abs(m.fps - FPS) > 1e-3:
        raise MotionFormatError(f"envs/motion_lib.py: clip {name!r} is at {m.fps} fps; the "
                                f"tracking env needs {FPS} (data.loaders.to_fps)")


def _check_continuous(m: Motion, name: str) -> None:
    """No reference across a discontinuity: a jump over the loaders' physical bound
    (``data.ops.MAX_FRAME_DISPLACEMENT``; the loaders trim or repair them) is an error here."""
    from humanx_jax.data.ops import displacement_bound, find_discontinuities

    jumps = find_discontinuities(m.joints, m.fps)
    if jumps:
        f, dist = jumps[0]
        raise MotionFormatError(
            f"envs/motion_lib.py: clip {name!r} jumps {dist:.2f} m into frame {f} (bound "
            f"{displacement_bound(m.fps):.3g} m per frame); load clips with data.loaders, which "
            "trim or repair such frames")


def from_interactions(items: Sequence[Interaction], scale: float = 1.0,
                      predicted_actors: Sequence[np.ndarray] | None = None) -> MotionLib:
    """Library of two-person clips (synthetic set, planner outputs); the reactor is tracked.

    items: Interactions at 30 fps; reactor local rotations are used where present (else
        inverse kinematics from the joints).
    scale: the humanoid model's body scale.
    predicted_actors: optional, one (T_i, 22, 3) array per item (the planner's predicted actor,
        in the item's world frame); default = the real actor.
    """
    if predicted_actors is not None and len(predicted_actors) != len(items):
        raise ValueError(f"envs/motion_lib.py: {len(predicted_actors)} predicted actors for "
                         f"{len(items)} interactions")
    per, names = [], []
    for i, it in enumerate(items):
        name = it.name or f"interaction {i}"
        _check_fps(it.reactor, name)
        _check_continuous(it.reactor, name)
        k = scene_scale(it.reactor, scale)
        rot = _rotations_of(it.reactor, name)
        retargeted = it.reactor.rotations is None
        actor = it.actor.joints * k
        pred = (actor if predicted_actors is None
                else np.asarray(predicted_actors[i], np.float32) * k)
        if pred.shape != actor.shape:
            raise MotionFormatError(f"envs/motion_lib.py: clip {name!r}: predicted actor shape "
                                    f"{pred.shape} != actor {actor.shape}")
        per.append(_clip_arrays(name, rot, it.reactor.joints[:, 0] * k, actor, pred, scale,
                                retargeted))
        names.append(name)
    return _assemble(per, [True] * len(per), names, scale)


def from_motions(motions: Sequence[Motion], scale: float = 1.0) -> MotionLib:
    """Library of single-person clips (e.g. CMU captures): the actor is absent (a standing pose
    ABSENT_DISTANCE away, ``present`` False). motions: Motions at 30 fps."""
    per, names = [], []
    for i, m in enumerate(motions):
        name = m.name or f"motion {i}"
        _check_fps(m, name)
        _check_continuous(m, name)
        k = scene_scale(m, scale)
        rot = _rotations_of(m, name)
        actor = absent_actor(m.num_frames, scale)
        per.append(_clip_arrays(name, rot, m.joints[:, 0] * k, actor, actor, scale,
                                m.rotations is None))
        names.append(name)
    return _assemble(per, [False] * len(per), names, scale)


def concatenate(libs: Sequence[MotionLib]) -> MotionLib:
    """One library of several (same scale), clips in order."""
    if not libs or len({lb.scale for lb in libs}) != 1:
        raise ValueError("envs/motion_lib.py: concatenate needs >= 1 library, all one scale")
    fields = ("joints", "local_quats", "global_quats", "joint_vel", "joint_angvel", "root_vel",
              "root_angvel_local", "hinge_vel", "actor", "pred_actor")
    cat = {k: jnp.concatenate([getattr(lb, k) for lb in libs], 0) for k in fields}
    lengths = jnp.concatenate([lb.lengths for lb in libs])
    offsets = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(lengths)[:-1].astype(jnp.int32)])
    return MotionLib(**cat, offsets=offsets, lengths=lengths,
                     present=jnp.concatenate([lb.present for lb in libs]),
                     clip_of_frame=jnp.repeat(jnp.arange(len(lengths), dtype=jnp.int32),
                                              np.asarray(lengths)),
                     scale=libs[0].scale, names=sum((lb.names for lb in libs), ()))


def collision_course(lib: MotionLib, gap: float = 0.3) -> MotionLib:
    """The real actor stepped into the reactor's way: the safety case of the actor-aware reward.

    Each clip with an actor gets, as its real actor, the next such clip's actor (another pose,
    frame ``min(t, that clip's last)``) moved on the ground so that its pelvis stands ``gap`` m
    in front of the reference reactor's pelvis (along the reactor's heading: its root rotation
    applied to +X), every frame. The predicted actor keeps the library's own (what the plan
    expected), so the two disagree in pose and the actor-aware weight w is on; a tracker that
    follows the reference walks through the real actor. Clips without an actor are unchanged.
    Needs >= 2 clips with an actor. lib: C clips -> the same library with ``actor`` replaced.
    """
    present = np.asarray(lib.present)
    idx = np.flatnonzero(present)
    if len(idx) < 2:
        raise ValueError("envs/motion_lib.py: collision_course needs >= 2 clips with an actor, "
                         f"got {len(idx)}")
    off, n = np.asarray(lib.offsets), np.asarray(lib.lengths)
    actor = np.array(lib.actor, np.float32)
    src = np.asarray(lib.actor, np.float32)
    ref = np.asarray(lib.joints, np.float32)
    q = jnp.asarray(lib.global_quats[:, 0])
    fwd = np.array(R.quat_rotate(
        q, jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0]), q.shape[:-1] + (3,))))
    fwd[:, 2] = 0.0
    fwd /= np.maximum(np.linalg.norm(fwd, axis=-1, keepdims=True), 1e-9)
    for c, d in zip(idx, np.roll(idx, -1)):
        rows = off[c] + np.arange(n[c])
        donor = src[off[d] + np.minimum(np.arange(n[c]), n[d] - 1)]            # (T, 22, 3)
        target = ref[rows, 0] + gap * fwd[rows]                                  # (T, 3)
        shift = target - donor[:, 0]
        shift[:, 2] = 0.0
        actor[rows] = donor + shift[:, None, :]
    return lib.replace(actor=jnp.asarray(actor))


# --------------------------------------------------------------------------------------------
def sample(lib: MotionLib, rng, min_remaining: int = 1, by_frames: bool = False,
           solo_share: float | None = None, weights=None):
    """A random clip and start frame (uniform over the frames that leave at least
    ``min_remaining`` frames after it, clamped at 0). The clip is uniform over clips, or with
    ``by_frames`` (static) drawn in proportion to its length (the clip of a uniformly drawn
    library frame), so long captures are not drowned by many short clips.

    ``solo_share`` (static; None: off): the probability that the clip is one of the
    single-person clips (``present`` False: the CMU captures), the clip then being drawn in
    proportion to its length within its group (two-person or single-person), so a few thousand
    captured frames are not drowned by a large two-person set. A group without clips is never
    drawn.

    ``weights`` (optional (C,) array, >= 0): each clip's probability above is multiplied by its
    weight (then renormalised): the tracker's hard-negative mining draws the clips it fails on
    more often (``train.campaign``). None: all 1.
    -> (clip () int32, start () int32)."""
    k1, k2 = jax.random.split(rng)
    if weights is not None:
        frames = lib.lengths.astype(jnp.float32)
        if solo_share is not None:
            solo = ~lib.present
            n_solo = jnp.sum(jnp.where(solo, frames, 0.0))
            n_duo = jnp.sum(frames) - n_solo
            share = jnp.where(n_solo == 0, 0.0, jnp.where(n_duo == 0, 1.0, solo_share))
            base = frames * jnp.where(solo, share / jnp.maximum(n_solo, 1.0),
                                      (1.0 - share) / jnp.maximum(n_duo, 1.0))
        else:
            base = frames if by_frames else jnp.ones_like(frames)
        clip = jax.random.categorical(k1, jnp.log(base * jnp.asarray(weights, jnp.float32)))
    elif solo_share is not None:
        solo = ~lib.present                                         # (C,)
        frames = lib.lengths.astype(jnp.float32)
        n_solo = jnp.sum(jnp.where(solo, frames, 0.0))
        n_duo = jnp.sum(frames) - n_solo
        share = jnp.where(n_solo == 0, 0.0, jnp.where(n_duo == 0, 1.0, solo_share))
        w = frames * jnp.where(solo, share / jnp.maximum(n_solo, 1.0),
                               (1.0 - share) / jnp.maximum(n_duo, 1.0))
        clip = jax.random.categorical(k1, jnp.log(w))
    elif by_frames:
        clip = lib.clip_of_frame[jax.random.randint(k1, (), 0, lib.clip_of_frame.shape[0])]
    else:
        clip = jax.random.randint(k1, (), 0, lib.lengths.shape[0])
    hi = jnp.maximum(lib.lengths[clip] - min_remaining, 1)
    start = jax.random.randint(k2, (), 0, hi)
    return clip.astype(jnp.int32), start.astype(jnp.int32)


def clip_weights(weights, num_clips: int):
    """``weights`` as the (C,) float32 jnp array :func:`sample` takes, or None for None; a clear
    error unless they are ``num_clips`` finite weights >= 0, not all 0."""
    if weights is None:
        return None
    w = np.asarray(weights, np.float32)
    if w.shape != (num_clips,) or not np.all(np.isfinite(w)) or np.any(w < 0) \
            or not np.any(w > 0):
        raise ValueError(f"clip_weights must be {num_clips} finite weights >= 0, not all 0; "
                         f"got shape {w.shape}")
    return jnp.asarray(w)


def frame_index(lib: MotionLib, clip, t):
    """Row of (clip, t), t clamped to [0, length - 1]. clip, t: () int -> () int32."""
    t = jnp.clip(t, 0, lib.lengths[clip] - 1)
    return (lib.offsets[clip] + t).astype(jnp.int32)


def frame(lib: MotionLib, clip, t) -> Frame:
    """Reference frame t of clip (clamped at the clip's ends). clip, t: () int -> Frame."""
    i = frame_index(lib, clip, t)
    return Frame(joints=lib.joints[i], local_quats=lib.local_quats[i],
                 global_quats=lib.global_quats[i], joint_vel=lib.joint_vel[i],
                 joint_angvel=lib.joint_angvel[i], root_vel=lib.root_vel[i],
                 root_angvel_local=lib.root_angvel_local[i], hinge_vel=lib.hinge_vel[i],
                 actor=lib.actor[i], pred_actor=lib.pred_actor[i], present=lib.present[clip])


_ARRAY_FIELDS = ("joints", "local_quats", "global_quats", "joint_vel", "joint_angvel", "root_vel",
                 "root_angvel_local", "hinge_vel", "actor", "pred_actor", "offsets", "lengths",
                 "present", "clip_of_frame")


def save_lib(lib: MotionLib, path) -> None:
    """Write a library to an ``.npz`` (atomically): building one from captures runs inverse
    kinematics, which is slow on a CPU, so callers cache the result."""
    from humanx_jax.motion import atomic_write

    arrays = {k: np.asarray(getattr(lib, k)) for k in _ARRAY_FIELDS}
    arrays["scale"] = np.float64(lib.scale)
    arrays["names"] = np.array(lib.names, dtype=str)
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


def load_lib(path) -> MotionLib:
    """Inverse of :func:`save_lib`."""
    with np.load(path) as z:
        missing = [k for k in _ARRAY_FIELDS if k not in z]
        if missing:
            raise MotionFormatError(f"{path}: not a motion library (missing {missing})")
        return MotionLib(**{k: jnp.asarray(z[k]) for k in _ARRAY_FIELDS},
                         scale=float(z["scale"]), names=tuple(str(n) for n in z["names"]))

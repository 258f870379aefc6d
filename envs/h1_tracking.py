"""Actor-aware tracking of retargeted motion by the Unitree H1 on MJX (Brax ``Env`` interface).

``H1TrackingEnv(lib, config)`` is the robot's counterpart of :class:`envs.tracking.TrackingEnv`:
the same ``brax.envs.base.Env`` API (``reset``, ``step``, ``observation_size``, ``action_size``,
``backend``; ``pipeline_state`` is the ``mjx.Data`` of the H1 of ``envs.h1``, meshless, no actor
bodies), the same reward family and termination, on a :class:`RobotMotionLib` of retargeted
clips. It imports the SMPL env's pure pieces (``actor_weight``, ``root_penalty``,
``action_rate_penalty``, ``phc_reward``, ``failed``, ``actor_contacts``, ``heading_quat_inv``,
``_clip_len``) and its :class:`envs.tracking.EnvConfig`; of that config the body/physics-only
fields that have no meaning on the robot must stay at their defaults (``scale`` 1,
``collide_prob`` 0, ``slip_weight`` 0; checked), and ``pd_velocity_lead`` is
not used (the H1's servos get position targets only).

Reference library (:class:`RobotMotionLib`, F frames of C clips concatenated as in
``envs.motion_lib``; 30 fps): each clip's reactor retargeted by ``envs.retarget.retarget``
(batched: :func:`retarget_clips`), giving robot ``qpos (F, 26)``, the 13 robot keypoints
``keypoints (F, 13, 3)`` (``retarget.KEYPOINTS``: pelvis, hips, knees, ankles, shoulders,
elbows, wrists) and their bodies' world rotations ``key_quats (F, 13, 4)``; forward
differences give ``qvel (F, 25)`` (root linear velocity in the world, root angular velocity in
the root frame, hinge velocities: MuJoCo's free-joint qvel), ``key_vel``, ``key_angvel``
(F, 13, 3). The actor is moved with the reactor's scaling: scaled about the retargeting centre
(ground point of the reactor's first pelvis) by the factor of the reactor's pelvis path (the
leg-length ratio with ``scaling="bones"``, the height ratio with ``"height"``), so the scene
keeps its proportions. Single-person clips have ``envs.motion_lib.absent_actor`` (100 m away,
``present`` False). Builders: :func:`from_interactions`, :func:`from_motions`, :func:`build`;
:func:`concatenate`, :func:`select`, :func:`save_lib`, :func:`load_lib`. The library has the
field names ``envs.motion_lib.sample`` / ``frame_index`` read (``offsets``, ``lengths``,
``present``, ``clip_of_frame``), so clip sampling is the SMPL env's.

Episode: ``reset(rng)`` samples a clip and start frame, puts the robot on the reference
(``qpos``, ``qvel`` of that frame, ``ctrl`` its hinges), with probability ``mismatch_prob``
replaces the predicted actor by another clip's/time's (moved on the ground onto the real actor's
root) and with ``absent_prob`` hides a present actor. ``step(state, action)``: ``action`` in
[-1, 1]^19 (clipped) is a residual around the next reference frame's hinges:
``ctrl = clip(ref[t+1].qpos[7:] + action_scale * action, joint range)`` (radians), low-passed by
``ctrl_smoothing``; ``substeps`` MJX steps; ``t <- t+1``. The robot is read by
:func:`robot_kinematics` (keypoints and rotations of the current ``qpos`` by the retargeting
module's FK, velocities from ``cvel`` of the last substep).

Observation (``OBS_SIZE`` = 578 floats), in the robot's heading frame (origin at the simulated
pelvis keypoint, rotated by minus the yaw of the pelvis body's x axis; z up):

====================  =====  ===============================================================
slice                 size   content
====================  =====  ===============================================================
[0:1]                   1    pelvis (root body) height (m)
[1:37]                 36    keypoints 1..12 relative to the pelvis keypoint
[37:115]               78    13 keypoint bodies' global rotations, 6D
[115:154]              39    13 keypoint linear velocities (m/s)
[154:193]              39    13 keypoint bodies' angular velocities (rad/s)
[193:212]              19    hinge angles (rad)
[212:231]              19    hinge velocities (rad/s)
[231:270]              39    goal: ref[t+1] keypoints - simulated keypoints
[270:309]              39    goal: ref[t+1] keypoints relative to the simulated pelvis
[309:387]              78    goal: rotation differences ref * sim^-1 (heading frame), 6D
[387:406]              19    goal: ref[t+1] hinges - simulated hinges (rad)
[406:445]              39    goal: ref[t+1] keypoint velocities - simulated
[445:511]              66    real (captured, noisy) actor joints relative to the pelvis
[511:577]              66    planner's predicted actor joints relative to the pelvis
[577:578]               1    actor present (1) / absent (0)
====================  =====  ===============================================================

Actor vectors are shortened to ``tracking.ACTOR_OBS_RANGE`` (5 m). ``OBS_SLICES`` names them.

Reward: ``envs.tracking``'s, on the 13 keypoints instead of the 22 joints:
``r_phc = tracking.phc_reward`` (position, keypoint-body rotation, linear and angular velocity
terms with the config's weights and scales, minus ``power_weight * sum |tau * qdot|``);
``w = tracking.actor_weight(pred, real, present, w_distance)``; ``r_default = default_weight *
exp(-k_default * mean |p_stand - p|^2)`` with ``p_stand`` the H1's standing keypoints
(``h1.default_qpos``) at the simulated pelvis' ground position and heading;
``r_root = tracking.root_penalty`` of the pelvis keypoint and the true actor's pelvis;
``reward = (1 - w) r_phc + w (r_default + r_root) - action_rate_weight * rate``.
Termination: ``tracking.failed`` on the keypoints (training: any keypoint farther than
``termination_distance`` + ``aware_slack`` * w; ``eval_mode``: mean keypoint distance above
``eval_threshold`` 0.5 m), the clip's last frame, non-finite physics. ``restart_on_done`` as in
the SMPL env (Brax's AutoResetWrapper restores only ``pipeline_state`` and ``obs``).
Metrics: ``tracking_error_mm`` (mean keypoint error), ``success``, ``fail``,
``mpjpe_mm_per_step``, ``actor_contacts`` (keypoints near the actor's bones), ``r_phc``, ``w``,
``r_root``, ``action_rate``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_base
from flax import struct
from mujoco import mjx

from envs import h1
from envs import motion_lib as ML
from envs import retarget as RT
from envs import tracking as TR
from envs.tracking import EnvConfig
from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.motion import Interaction, Motion, MotionFormatError

FPS = ML.FPS
NK = RT.NUM_KEYPOINTS                  # 13
NH = h1.NUM_HINGES                     # 19
ACTION_SIZE = NH
LIB_VERSION = 1                        # bump when the builder's output changes (caches key on it)

OBS_SLICES: dict[str, slice] = {}
_o = 0
for _name, _n in (("root_height", 1), ("keypoints", 3 * (NK - 1)), ("rotations", 6 * NK),
                  ("lin_vel", 3 * NK), ("ang_vel", 3 * NK), ("hinges", NH), ("hinge_vel", NH),
                  ("goal_pos_diff", 3 * NK), ("goal_pos", 3 * NK), ("goal_rot_diff", 6 * NK),
                  ("goal_hinge_diff", NH), ("goal_vel_diff", 3 * NK), ("actor_real", 66),
                  ("actor_pred", 66), ("actor_present", 1)):
    OBS_SLICES[_name] = slice(_o, _o + _n)
    _o += _n
OBS_SIZE = _o


# --------------------------------------------------------------------------------------------
# The reference library
@struct.dataclass
class RobotMotionLib:
    """Retargeted reference clips (a pytree of jnp arrays; F frames, C clips)."""

    qpos: jax.Array              # (F, 26) root position, root quaternion (w, x, y, z), hinges
    qvel: jax.Array              # (F, 25) root lin. vel (world), root ang. vel (root), hinges
    keypoints: jax.Array         # (F, 13, 3) robot keypoints (world)
    key_quats: jax.Array         # (F, 13, 4) world rotations of the keypoints' bodies
    key_vel: jax.Array           # (F, 13, 3) m/s
    key_angvel: jax.Array        # (F, 13, 3) rad/s, world
    error: jax.Array             # (F,) mean retargeting keypoint error (m), for diagnostics
    actor: jax.Array             # (F, 22, 3) captured actor joints (scaled with the scene)
    pred_actor: jax.Array        # (F, 22, 3) the planner's predicted actor (default: actor)
    offsets: jax.Array           # (C,) int32 first row of each clip
    lengths: jax.Array           # (C,) int32 frames per clip
    present: jax.Array           # (C,) bool: clip has a real actor
    clip_of_frame: jax.Array     # (F,) int32
    names: tuple = struct.field(pytree_node=False, default=())

    @property
    def num_clips(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])


class RobotFrame(NamedTuple):
    """One reference frame (the fields of :class:`RobotMotionLib` without the frame axis)."""

    qpos: jax.Array          # (26,)
    qvel: jax.Array          # (25,)
    keypoints: jax.Array     # (13, 3)
    key_quats: jax.Array     # (13, 4)
    key_vel: jax.Array       # (13, 3)
    key_angvel: jax.Array    # (13, 3)
    actor: jax.Array         # (22, 3)
    pred_actor: jax.Array    # (22, 3)
    present: jax.Array       # () bool


class _Keys(NamedTuple):
    """A reference frame under the names ``tracking.phc_reward`` reads."""

    joints: jax.Array
    global_quats: jax.Array
    joint_vel: jax.Array
    joint_angvel: jax.Array


_ARRAY_FIELDS = ("qpos", "qvel", "keypoints", "key_quats", "key_vel", "key_angvel", "error",
                 "actor", "pred_actor", "offsets", "lengths", "present", "clip_of_frame")
_FRAME_FIELDS = _ARRAY_FIELDS[:9]


def frame(lib: RobotMotionLib, clip, t) -> RobotFrame:
    """Reference frame t of clip (clamped to the clip). clip, t: () int -> RobotFrame."""
    i = ML.frame_index(lib, clip, t)
    return RobotFrame(lib.qpos[i], lib.qvel[i], lib.keypoints[i], lib.key_quats[i],
                      lib.key_vel[i], lib.key_angvel[i], lib.actor[i], lib.pred_actor[i],
                      lib.present[clip])


def _bucket(n: int) -> int:
    """Padded clip length of a retargeting batch: the next power of two, at least 64."""
    return max(64, 1 << (int(n) - 1).bit_length())


@functools.lru_cache(maxsize=8)
def _retarget_kernel(config: RT.RetargetConfig):
    return RT.retarget_fn(config=config, batched=True)


def retarget_clips(clips: Sequence[np.ndarray], names: Sequence[str],
                   config: RT.RetargetConfig = RT.RetargetConfig(),
                   batch: int = 32) -> list[RT.Retargeted]:
    """Retarget many clips in batches (one compile per padded length and ``batch``).

    clips: (T_i, 22, 3) joints, Z up, metres, 30 fps (checked by ``retarget.check_joints``,
    which raises MotionFormatError naming the clip). Clips are padded in time to a power of two
    by mirroring (the retargeting runs forward in time, so the padding changes no kept frame;
    it enters only the clip-level statistics -- bone-length medians, the 10th-percentile ankle
    height -- as repeated frames of the clip). -> one ``Retargeted`` per clip, (T_i, ...).
    """
    if len(clips) != len(names):
        raise ValueError(f"envs/h1_tracking.py: {len(clips)} clips, {len(names)} names")
    checked = [RT.check_joints(c, n) for c, n in zip(clips, names)]
    for c, n in zip(checked, names):
        if len(c) < ML.MIN_CLIP_FRAMES:
            raise MotionFormatError(f"envs/h1_tracking.py: clip {n!r} has {len(c)} frame(s); "
                                    f"need at least {ML.MIN_CLIP_FRAMES}")
    fn = _retarget_kernel(config)
    out: list[RT.Retargeted | None] = [None] * len(checked)
    by_len: dict[int, list[int]] = {}
    for i, c in enumerate(checked):
        by_len.setdefault(_bucket(len(c)), []).append(i)
    for L, idx in sorted(by_len.items()):
        for s in range(0, len(idx), batch):
            part = idx[s:s + batch]
            arr = np.stack([np.pad(checked[i], ((0, L - len(checked[i])), (0, 0), (0, 0)),
                                   mode="symmetric") for i in part])
            if len(part) < batch:
                arr = np.concatenate([arr, np.repeat(arr[:1], batch - len(part), 0)])
            res = jax.device_get(fn(jnp.asarray(arr)))
            for k, i in enumerate(part):
                T = len(checked[i])
                out[i] = RT.Retargeted(*(np.asarray(f[k][:T]) if np.ndim(f) > 1
                                         else np.asarray(f[k]) for f in res))
    return out  # type: ignore[return-value]


def scene_factor(joints: np.ndarray, config: RT.RetargetConfig = RT.RetargetConfig()) -> float:
    """The factor ``retarget.targets`` scales the reactor's pelvis path by (about the first
    frame's pelvis): the leg-length ratio (``bones``) or the height ratio (``height``).
    joints: (T, 22, 3) the reactor -> float."""
    j = jnp.asarray(joints, jnp.float32)
    if config.scaling == "height":
        return float(RT.scale_for(j))
    robot = RT.robot_segment_lengths(RT.default_kinematics())
    person = np.asarray(RT._segment_lengths(j))
    return float((robot[1] + robot[2]) / (person[1] + person[2]))


def scale_actor(actor: np.ndarray, reactor: np.ndarray, factor: float) -> np.ndarray:
    """The actor scaled with the scene: ``factor`` about the ground point of the reactor's
    first pelvis (z about the floor). actor, reactor: (T, 22, 3) -> (T, 22, 3) float32."""
    r0 = np.asarray(reactor, np.float32)[0, 0, :2]
    return np.asarray(RT.about_ground(np.asarray(actor, np.float32), r0, np.float32(factor)),
                      np.float32)


@functools.lru_cache(maxsize=2)
def _key_frames_fn():
    kin = RT.default_kinematics()

    @jax.jit
    def f(qpos):                     # (N, 26) -> keypoints (N, 13, 3), key quats (N, 13, 4)
        def one(q):
            pos, rot, _, _ = RT.forward_kinematics(kin, q[:3], RT.matrix_from_quat(q[3:7]), q[7:])
            kr = rot[kin.key_body]
            kp = pos[kin.key_body] + jnp.einsum("kij,kj->ki", kr,
                                                jnp.asarray(kin.key_offset, q.dtype))
            return kp, RT.quat_from_matrix(kr)
        return jax.vmap(one)(qpos)
    return f


def _library_arrays(qpos: Sequence[np.ndarray], error: Sequence[np.ndarray]) -> dict:
    """Velocities and keypoint frames of retargeted clips, computed on all frames at once (one
    compile of the keypoint FK per padded total length). qpos: (T_i, 26) per clip; error:
    (T_i, 13) per clip -> dict of the frame fields of RobotMotionLib but the actors, (F, ...)."""
    lengths = np.array([len(q) for q in qpos])
    q_all = np.concatenate(qpos, 0).astype(np.float32)                     # (F, 26)
    F = len(q_all)
    padded = np.concatenate([q_all, np.repeat(q_all[-1:], _bucket(F) - F, 0)])
    kp, kq = (np.asarray(a)[:F] for a in _key_frames_fn()(jnp.asarray(padded)))
    last = np.cumsum(lengths) - 1                                           # each clip's last row
    nxt = np.arange(F) + 1
    nxt[last] = last

    def fix(d):            # forward differences; a clip's last frame repeats the previous one's
        d = np.array(d, np.float32)
        d[last] = d[last - 1]
        return d

    fd = lambda x: fix((x[nxt] - x) * FPS)  # noqa: E731
    q = jnp.asarray(q_all[:, 3:7])
    ang_root = fix(np.asarray(R.quat_to_axis_angle(R.quat_mul(R.quat_conj(q), q[nxt]))) * FPS)
    kqj = jnp.asarray(kq)
    ang_key = fix(np.asarray(R.quat_to_axis_angle(R.quat_mul(kqj[nxt], R.quat_conj(kqj)))) * FPS)
    qvel = np.concatenate([fd(q_all[:, :3]), ang_root, fd(q_all[:, 7:])], -1)
    return dict(qpos=q_all, qvel=qvel.astype(np.float32), keypoints=kp.astype(np.float32),
                key_quats=kq.astype(np.float32), key_vel=fd(kp),
                key_angvel=ang_key.astype(np.float32),
                error=np.concatenate([np.asarray(e, np.float32).mean(-1) for e in error]))


def build(reactors: Sequence[np.ndarray], actors: Sequence[np.ndarray | None],
          names: Sequence[str], predicted_actors: Sequence[np.ndarray | None] | None = None,
          config: RT.RetargetConfig = RT.RetargetConfig(),
          retargeted: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> RobotMotionLib:
    """Library of retargeted clips. reactors: (T_i, 22, 3) joints at 30 fps; actors: (T_i, 22,
    3) or None (a single-person clip: absent actor); predicted_actors: optional, same shapes
    (default: the actor), all in the reactor's world frame; names: one per clip; retargeted:
    optional, per clip the (qpos (T_i, 26), error (T_i, 13)) that :func:`retarget_clips` gave
    for these reactors under ``config`` (skips the inverse kinematics)."""
    n = len(reactors)
    if not (len(actors) == len(names) == n) or (predicted_actors is not None
                                                   and len(predicted_actors) != n):
        raise ValueError("envs/h1_tracking.py: reactors, actors, names (and predicted actors) "
                         "must have one entry per clip")
    if n == 0:
        raise MotionFormatError("envs/h1_tracking.py: no clips given")
    if retargeted is None:
        retargeted = [(rt.qpos, rt.error) for rt in retarget_clips(reactors, names, config)]
    if len(retargeted) != n or any(len(q) != len(r) or len(e) != len(r)
                                   for (q, e), r in zip(retargeted, reactors)):
        raise ValueError("envs/h1_tracking.py: retargeted must hold one (qpos, error) pair per "
                         "clip, as long as its reactor")
    frames = _library_arrays([q for q, _ in retargeted], [e for _, e in retargeted])
    bounds = np.concatenate([[0], np.cumsum([len(r) for r in reactors])])
    per, present = [], []
    for i, r in enumerate(reactors):
        T = len(r)
        arr = {k: v[bounds[i]:bounds[i + 1]] for k, v in frames.items()}
        a = actors[i]
        if a is None:
            a = p = ML.absent_actor(T, 1.0)
        else:
            p = a if predicted_actors is None or predicted_actors[i] is None \
                else predicted_actors[i]
            for what, x in (("actor", a), ("predicted actor", p)):
                x = np.asarray(x)
                if x.shape != (T, S.NUM_JOINTS, 3) or not np.all(np.isfinite(x)):
                    raise MotionFormatError(f"envs/h1_tracking.py: clip {names[i]!r}: {what} "
                                            f"must be finite ({T}, 22, 3), got {x.shape}")
            k = scene_factor(r, config)
            a, p = scale_actor(a, r, k), scale_actor(p, r, k)
        arr.update(actor=np.asarray(a, np.float32), pred_actor=np.asarray(p, np.float32))
        per.append(arr)
        present.append(actors[i] is not None)
    return _assemble(per, present, list(names))


def _assemble(per: list[dict], present: list[bool], names: list[str]) -> RobotMotionLib:
    lengths = np.array([len(c["qpos"]) for c in per], np.int32)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int32)
    cat = {k: jnp.asarray(np.concatenate([c[k] for c in per], 0)) for k in _FRAME_FIELDS}
    return RobotMotionLib(**cat, offsets=jnp.asarray(offsets), lengths=jnp.asarray(lengths),
                          present=jnp.asarray(np.array(present, bool)),
                          clip_of_frame=jnp.asarray(np.repeat(np.arange(len(lengths)), lengths)
                                                    .astype(np.int32)),
                          names=tuple(names))


def _check_fps(fps: float, name: str) -> None:
    if abs(fps - FPS) > 1e-3:
        raise MotionFormatError(f"envs/h1_tracking.py: clip {name!r} is at {fps} fps; the "
                                f"tracking env needs {FPS} (data.loaders.to_fps)")


def from_interactions(items: Sequence[Interaction],
                      predicted_actors: Sequence[np.ndarray] | None = None,
                      config: RT.RetargetConfig = RT.RetargetConfig()) -> RobotMotionLib:
    """Two-person clips (the built-in set, planner outputs): the reactor retargeted onto the H1,
    the actor scaled with the scene. predicted_actors: optional (T_i, 22, 3) per item."""
    names = [it.name or f"interaction {i}" for i, it in enumerate(items)]
    for it, n in zip(items, names):
        _check_fps(it.reactor.fps, n)
    return build([it.reactor.joints for it in items], [it.actor.joints for it in items], names,
                 predicted_actors, config)


def from_motions(motions: Sequence[Motion],
                 config: RT.RetargetConfig = RT.RetargetConfig()) -> RobotMotionLib:
    """Single-person clips (e.g. CMU captures), actor absent."""
    names = [m.name or f"motion {i}" for i, m in enumerate(motions)]
    for m, n in zip(motions, names):
        _check_fps(m.fps, n)
    return build([m.joints for m in motions], [None] * len(motions), names, None, config)


def _per_clip(lib: RobotMotionLib) -> tuple[list[dict], list[bool]]:
    off, n = np.asarray(lib.offsets), np.asarray(lib.lengths)
    arrays = {k: np.asarray(getattr(lib, k)) for k in _FRAME_FIELDS}
    per = [{k: v[o:o + m] for k, v in arrays.items()} for o, m in zip(off, n)]
    return per, [bool(p) for p in np.asarray(lib.present)]


def concatenate(libs: Sequence[RobotMotionLib]) -> RobotMotionLib:
    """One library of several, clips in order."""
    if not libs:
        raise ValueError("envs/h1_tracking.py: concatenate needs >= 1 library")
    per, present, names = [], [], []
    for lb in libs:
        p, pr = _per_clip(lb)
        per += p
        present += pr
        names += list(lb.names)
    return _assemble(per, present, names)


def select(lib: RobotMotionLib, clips: Sequence[int]) -> RobotMotionLib:
    """The library of the given clips (indices into ``lib``), in that order."""
    per, present = _per_clip(lib)
    idx = [int(c) for c in clips]
    if not idx or min(idx) < 0 or max(idx) >= len(per):
        raise ValueError(f"envs/h1_tracking.py: select needs clip indices in [0, {len(per)})")
    return _assemble([per[i] for i in idx], [present[i] for i in idx],
                     [lib.names[i] for i in idx])


def save_lib(lib: RobotMotionLib, path) -> None:
    """Write a library to an ``.npz`` (atomically; retargeting is slow on a CPU: cache it)."""
    from humanx_jax.motion import atomic_write

    arrays = {k: np.asarray(getattr(lib, k)) for k in _ARRAY_FIELDS}
    arrays["names"] = np.array(lib.names, dtype=str)
    arrays["version"] = np.int64(LIB_VERSION)
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


def load_lib(path) -> RobotMotionLib:
    """Inverse of :func:`save_lib`; MotionFormatError for another file or library version."""
    with np.load(path) as z:
        missing = [k for k in _ARRAY_FIELDS if k not in z]
        if missing or int(z.get("version", -1)) != LIB_VERSION:
            raise MotionFormatError(f"{path}: not an H1 motion library of version "
                                    f"{LIB_VERSION} (missing {missing})")
        return RobotMotionLib(**{k: jnp.asarray(z[k]) for k in _ARRAY_FIELDS},
                              names=tuple(str(n) for n in z["names"]))


# --------------------------------------------------------------------------------------------
# Reading the robot
def robot_kinematics(kin: RT.Kinematics, data, pelvis_body: int) -> TR.Kinematics:
    """The robot's keypoints as the env reads them (world frame; unbatched ``mjx.Data``).

    Positions and body rotations: ``retarget.forward_kinematics`` of ``data.qpos`` (current
    after a step). Velocities: from ``data.cvel`` (the last forward pass MJX ran) of the
    keypoints' bodies, at the keypoints. kin: the env model's ``retarget.Kinematics``;
    pelvis_body: MuJoCo id of the pelvis (whose subtree com ``cvel`` refers to).
    -> ``tracking.Kinematics`` with joints (13, 3), quats (13, 4), lin_vel, ang_vel (13, 3).
    """
    q = data.qpos
    pos, rot, _, _ = RT.forward_kinematics(kin, q[:3], RT.matrix_from_quat(q[3:7]), q[7:])
    kr = rot[kin.key_body]
    kp = pos[kin.key_body] + jnp.einsum("kij,kj->ki", kr, jnp.asarray(kin.key_offset, q.dtype))
    cv = data.cvel[jnp.asarray(kin.body_ids[kin.key_body])]
    ang = cv[:, :3]
    lin = cv[:, 3:] + jnp.cross(ang, kp - data.subtree_com[pelvis_body])
    return TR.Kinematics(kp, RT.quat_from_matrix(kr), lin, ang)


def observation(sim: TR.Kinematics, qpos, qvel, ref: RobotFrame, actor_obs, pred_obs, present):
    """The observation vector (layout in the module docstring).

    sim: the robot's keypoints now; qpos: (26,), qvel: (25,) the robot's state; ref: the goal
    frame (ref[t+1]); actor_obs, pred_obs: (22, 3) real (noisy) and predicted actor joints,
    world; present: () bool. -> (OBS_SIZE,) float32.
    """
    hq = TR.heading_quat_inv(R.quat_normalize(qpos[3:7]))
    rot = lambda v: R.quat_rotate(jnp.broadcast_to(hq, v.shape[:-1] + (4,)), v)  # noqa: E731
    qrot = lambda q: R.quat_mul(jnp.broadcast_to(hq, q.shape), q)  # noqa: E731
    six = lambda q: R.quat_to_6d(q).reshape(-1)  # noqa: E731
    root = sim.joints[0]
    diff = R.quat_mul(R.quat_mul(qrot(ref.key_quats), R.quat_conj(sim.quats)),
                      jnp.broadcast_to(R.quat_conj(hq), sim.quats.shape))
    parts = [
        qpos[2:3],
        rot(sim.joints[1:] - root).reshape(-1),
        six(qrot(sim.quats)),
        rot(sim.lin_vel).reshape(-1),
        rot(sim.ang_vel).reshape(-1),
        qpos[7:],
        qvel[6:],
        rot(ref.keypoints - sim.joints).reshape(-1),
        rot(ref.keypoints - root).reshape(-1),
        six(diff),
        ref.qpos[7:] - qpos[7:],
        rot(ref.key_vel - sim.lin_vel).reshape(-1),
        TR._clip_len(rot(actor_obs - root), TR.ACTOR_OBS_RANGE).reshape(-1),
        TR._clip_len(rot(pred_obs - root), TR.ACTOR_OBS_RANGE).reshape(-1),
        jnp.asarray(present, jnp.float32)[None],
    ]
    return jnp.concatenate([jnp.asarray(p, jnp.float32) for p in parts])


def _keys(fr: RobotFrame) -> _Keys:
    return _Keys(fr.keypoints, fr.key_quats, fr.key_vel, fr.key_angvel)


def default_keypoints(stand_rel, root_quat, root):
    """The standing keypoints at the robot's ground position and heading. stand_rel: (13, 3)
    standing keypoints facing +X, root at the origin's ground point; root_quat: (4,); root: (3,)
    root body position -> (13, 3)."""
    yaw_q = R.quat_conj(TR.heading_quat_inv(root_quat))
    p = R.quat_rotate(jnp.broadcast_to(yaw_q, (NK, 4)), jnp.asarray(stand_rel))
    return p + jnp.array([1.0, 1.0, 0.0]) * root


def reward_terms(sim: TR.Kinematics, qpos, ref: RobotFrame, real_obs, pred_obs, actor_root,
                 present, power, stand_rel, cfg: EnvConfig):
    """Total reward and its pieces. sim: the robot's keypoints; qpos: (26,); ref: the frame being
    tracked; real_obs, pred_obs: (22, 3) observed real / predicted actor; actor_root: (3,) the
    true actor's pelvis; present: (); power: () W; stand_rel: (13, 3) -> (reward (), dict)."""
    r_phc, err = TR.phc_reward(sim, _keys(ref), power, cfg)
    w = (TR.actor_weight(pred_obs, real_obs, present, cfg.w_distance) if cfg.actor_aware
         else jnp.zeros(()))
    dflt = default_keypoints(stand_rel, R.quat_normalize(qpos[3:7]), qpos[:3])
    r_def = cfg.default_weight * jnp.exp(
        -cfg.k_default * jnp.mean(jnp.sum((dflt - sim.joints) ** 2, -1)))
    r_root = TR.root_penalty(sim.joints[0], actor_root, present, cfg.root_radius)
    r = (1.0 - w) * r_phc + w * (r_def + r_root)
    return r, dict(r_phc=r_phc, w=w, r_default=r_def, r_root=r_root, **err)


def check_config(cfg: EnvConfig) -> None:
    """ValueError for the SMPL-only EnvConfig settings the robot env does not implement."""
    bad = {k: getattr(cfg, k) for k, ok in (("scale", 1.0), ("collide_prob", 0.0),
                                             ("slip_weight", 0.0))
           if getattr(cfg, k) != ok}
    if bad:
        raise ValueError(f"envs/h1_tracking.py: {bad} not supported by the H1 env (SMPL-only "
                         "settings; leave them at their defaults)")


def sim_model(cfg: EnvConfig, backend: str | None = None) -> mujoco.MjModel:
    """The meshless H1 with the env's physics settings (timestep from ``substeps``, solver
    iterations, foot-floor friction, friction cone, impratio).

    backend: the JAX backend the env runs on (default ``jax.default_backend()``). On "cpu" the
    mass matrix is factorised the sparse way (``mjJAC_SPARSE``, MJX's own JAX code) instead of
    MJX's default for 25 dofs, dense (``jax.scipy.linalg.cho_factor``: jaxlib's batched LAPACK
    Cholesky). That kernel splits a batch over XLA's intra-op thread pool and blocks its thread
    until the pieces are done; with the mass matrix's and the Newton solver's factorisations in
    flight at once, on a 2-core machine both pool threads block and nothing runs the pieces: a
    Brax PPO run of 128 envs hung in its first epoch every time (benchmarks/NOTES.md, session
    22). The factorisation is the same, only its algorithm differs; GPUs keep the dense one.

    With ``root_assist`` > 0 (training only, as the SMPL env's ``envs.tracking.sim_model``) the
    pelvis is welded softly to the mocap body ``tracking.ASSIST_BODY`` (placed at the pelvis'
    rest pose, so the weld holds the two frames together), time constant
    ``tracking.ASSIST_TIMECONST / sqrt(root_assist)``, critically damped; ``step`` moves that
    body onto the reference's root pose."""
    spec = h1.build_spec(meshes=False)
    if cfg.root_assist > 0:
        pelvis = spec.body("pelvis")
        spec.worldbody.add_body(name=TR.ASSIST_BODY, pos=list(pelvis.pos),
                                quat=list(pelvis.quat), mocap=True)
        tc = TR.ASSIST_TIMECONST / float(np.sqrt(cfg.root_assist))
        spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1="pelvis", name2=TR.ASSIST_BODY,
                          objtype=mujoco.mjtObj.mjOBJ_BODY, solref=[tc, 1.0])
    model = spec.compile()
    if (backend or jax.default_backend()) == "cpu":
        model.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE
    model.opt.timestep = h1.CONTROL_DT / int(cfg.substeps)
    model.opt.iterations = int(cfg.solver_iterations)
    model.opt.ls_iterations = int(cfg.ls_iterations)
    model.opt.cone = (mujoco.mjtCone.mjCONE_ELLIPTIC if cfg.cone == "elliptic"
                      else mujoco.mjtCone.mjCONE_PYRAMIDAL)
    model.opt.impratio = float(cfg.impratio)
    model.pair_friction[:, :2] = float(cfg.foot_friction)
    return model


# --------------------------------------------------------------------------------------------
class H1TrackingEnv(brax_base.Env):
    """Brax Env: the MJX Unitree H1 tracking a RobotMotionLib's clips, actor-aware."""

    def __init__(self, lib: RobotMotionLib, config: EnvConfig = EnvConfig(), clip_weights=None):
        """clip_weights: optional (C,) sampling weight per clip (``motion_lib.sample``)."""
        check_config(config)
        self.cfg = config
        self.lib = lib
        model = sim_model(config)
        self.mj_model = model
        self.mx = mjx.put_model(model)
        self.kin = RT.kinematics_from_model(model)
        self.pelvis_body = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis"))
        rng = h1.joint_range(model)
        self.lower = jnp.asarray(rng[:, 0], jnp.float32)
        self.upper = jnp.asarray(rng[:, 1], jnp.float32)
        q0 = h1.default_qpos(model)
        stand = np.array(RT.keypoints_from_qpos(self.kin, jnp.asarray(q0, jnp.float32)))
        stand[:, :2] -= q0[:2]
        self.stand_rel = jnp.asarray(stand, jnp.float32)                # (13, 3)
        self.absent_actor = jnp.asarray(ML.absent_actor(1, 1.0)[0])    # (22, 3)
        self.clip_weights = ML.clip_weights(clip_weights, lib.num_clips)

    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        return ACTION_SIZE

    @property
    def backend(self) -> str:
        return "mjx"

    # helpers --------------------------------------------------------------------------------
    def _refresh(self, data):
        data = mjx.kinematics(self.mx, data)
        data = mjx.com_pos(self.mx, data)
        return mjx.com_vel(self.mx, data)

    def _actor_obs(self, info, fr: RobotFrame, t, key):
        """(observed real actor, predicted actor, true real actor), each (22, 3)."""
        lib = self.lib
        other = lib.pred_actor[ML.frame_index(lib, info["pred_clip"],
                                              info["pred_t0"] + (t - info["start"]))]
        moved = other + jnp.array([1.0, 1.0, 0.0]) * (fr.actor[0] - other[0])
        pred = jnp.where(info["mismatch"], moved, fr.pred_actor)
        true = fr.actor
        if self.cfg.absent_prob > 0:   # static
            true = jnp.where(info["absent"], self.absent_actor, true)
            pred = jnp.where(info["absent"], self.absent_actor, pred)
        noise = self.cfg.actor_noise_std * jax.random.normal(key, (S.NUM_JOINTS, 3))
        return true + noise, pred, true

    def control(self, data, ref: RobotFrame, action):
        """PD targets: ref's hinges + action_scale * clip(action), inside the joint ranges,
        low-passed by ctrl_smoothing. action: (19,) -> ctrl (19,)."""
        cfg = self.cfg
        ctrl = jnp.clip(ref.qpos[7:] + cfg.action_scale * jnp.clip(action, -1.0, 1.0),
                        self.lower, self.upper)
        if cfg.ctrl_smoothing > 0:   # static
            ctrl = (1.0 - cfg.ctrl_smoothing) * ctrl + cfg.ctrl_smoothing * data.ctrl
        return ctrl.astype(data.ctrl.dtype)

    def _obs(self, info, sim, data, real, pred, present):
        goal = frame(self.lib, info["clip"], info["t"] + 1)
        return observation(sim, data.qpos, data.qvel, goal, real, pred, present)

    # brax interface -------------------------------------------------------------------------
    def reset_to(self, rng, clip, start) -> brax_base.State:
        """Reset onto (clip, start) of the library. rng: key; clip, start: () int."""
        lib, cfg = self.lib, self.cfg
        k_mis, k_clip, k_noise, k_next = jax.random.split(rng, 4)
        fr = frame(lib, clip, start)
        data = mjx.make_data(self.mx).replace(qpos=fr.qpos, qvel=fr.qvel,
                                              ctrl=jnp.clip(fr.qpos[7:], self.lower, self.upper))
        if cfg.reset_kinematics:
            data = self._refresh(data)
            sim = robot_kinematics(self.kin, data, self.pelvis_body)
        else:   # no forward pass yet: the reference's velocities
            sim = robot_kinematics(self.kin, data, self.pelvis_body)
            sim = TR.Kinematics(sim.joints, sim.quats, fr.key_vel, fr.key_angvel)
        pclip, pt0 = ML.sample(lib, k_clip)
        absent = (jax.random.uniform(jax.random.fold_in(rng, 1)) < cfg.absent_prob) & fr.present
        info = dict(clip=jnp.asarray(clip, jnp.int32), start=jnp.asarray(start, jnp.int32),
                    t=jnp.asarray(start, jnp.int32),
                    mismatch=jax.random.uniform(k_mis) < cfg.mismatch_prob, absent=absent,
                    pred_clip=pclip, pred_t0=pt0, success=jnp.ones(()), rng=k_next,
                    prev_action=jnp.zeros(ACTION_SIZE))
        real, pred, true = self._actor_obs(info, fr, info["t"], k_noise)
        obs = self._obs(info, sim, data, real, pred, fr.present & ~absent)
        zero = jnp.zeros(())
        err = jnp.mean(jnp.linalg.norm(sim.joints - fr.keypoints, axis=-1))
        metrics = dict(tracking_error_mm=1000.0 * err, success=jnp.ones(()), fail=zero,
                       mpjpe_mm_per_step=zero,
                       actor_contacts=TR.actor_contacts(sim.joints, true, cfg.contact_distance),
                       r_phc=zero, w=zero, r_root=zero, action_rate=zero)
        return brax_base.State(pipeline_state=data, obs=obs, reward=zero, done=zero,
                               metrics=metrics, info=info)

    def reset(self, rng) -> brax_base.State:
        k1, k2 = jax.random.split(rng)
        clip, start = ML.sample(self.lib, k1, self.cfg.start_min_remaining,
                                self.cfg.sample_by_frames, self.cfg.solo_share, self.clip_weights)
        return self.reset_to(k2, clip, start)

    def step(self, state: brax_base.State, action) -> brax_base.State:
        cfg, lib, info = self.cfg, self.lib, state.info
        t = info["t"] + 1
        ref = frame(lib, info["clip"], t)
        data = state.pipeline_state
        action = jnp.clip(action, -1.0, 1.0)
        data = data.replace(ctrl=self.control(data, ref, action))
        if cfg.root_assist > 0:   # static: the training-only assist's target, the ref root pose
            data = data.replace(
                mocap_pos=data.mocap_pos.at[0].set(ref.qpos[:3].astype(data.mocap_pos.dtype)),
                mocap_quat=data.mocap_quat.at[0].set(ref.qpos[3:7].astype(data.mocap_quat.dtype)))
        data = jax.lax.fori_loop(0, cfg.substeps, lambda _, d: mjx.step(self.mx, d), data)
        power = jnp.sum(jnp.abs(data.actuator_force * data.qvel[6:]))
        sim = robot_kinematics(self.kin, data, self.pelvis_body)
        k_noise, k_next = jax.random.split(info["rng"])
        info = {**info, "t": t, "rng": k_next}
        real, pred, true = self._actor_obs(info, ref, t, k_noise)
        present = ref.present & ~info["absent"]
        reward, parts = reward_terms(sim, data.qpos, ref, real, pred, true[0], present, power,
                                     self.stand_rel, cfg)
        rate = TR.action_rate_penalty(action, info["prev_action"])
        reward = reward - cfg.action_rate_weight * rate

        mean_d = jnp.mean(jnp.linalg.norm(sim.joints - ref.keypoints, axis=-1))
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        fail = TR.failed(sim.joints, ref.keypoints, cfg, parts["w"]) | ~finite
        at_end = t >= lib.lengths[info["clip"]] - 1
        done = (fail | at_end).astype(jnp.float32)
        success = info["success"] * (mean_d <= cfg.eval_threshold) * finite
        info = {**info, "success": success.astype(jnp.float32)}

        obs = self._obs(info, sim, data, real, pred, present)
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        if cfg.restart_on_done:   # the wrapper puts the first pipeline_state/obs back
            ends = (done > 0) | (t - info["start"] >= cfg.episode_length)
            info = {**info, "t": jnp.where(ends, info["start"], t),
                    "success": jnp.where(ends, 1.0, info["success"]).astype(jnp.float32),
                    "prev_action": jnp.where(ends, 0.0, action)}
        else:
            info = {**info, "prev_action": action}
        reward = jnp.where(finite, reward, 0.0)
        metrics = dict(state.metrics)
        metrics.update(tracking_error_mm=1000.0 * mean_d, success=success.astype(jnp.float32),
                       fail=fail.astype(jnp.float32), mpjpe_mm_per_step=1000.0 * mean_d,
                       actor_contacts=TR.actor_contacts(sim.joints, true, cfg.contact_distance),
                       r_phc=parts["r_phc"], w=parts["w"], r_root=parts["r_root"],
                       action_rate=rate)
        return state.replace(pipeline_state=data, obs=obs, reward=reward, done=done,
                             metrics=metrics, info=info)

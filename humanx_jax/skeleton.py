"""The project skeleton: the 22 SMPL body joints in HumanML3D order, a neutral rest pose,
forward kinematics and heading.

World frame (everywhere in the project): Z up, metres, 30 fps. A body in its canonical
("facing forward") frame faces **+X** with its left side towards **+Y**.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from humanx_jax import rotations as R

FPS = 30.0   # frames per second of every motion in the project (loaders resample to it)

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "L_hip", "R_hip", "spine1", "L_knee", "R_knee", "spine2", "L_ankle", "R_ankle",
    "spine3", "L_foot", "R_foot", "neck", "L_collar", "R_collar", "head", "L_shoulder",
    "R_shoulder", "L_elbow", "R_elbow", "L_wrist", "R_wrist",
)
NUM_JOINTS = 22
JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17,
                            18, 19)

# Foot joints used for contact labels, in the order of the 4 contact features:
# L_ankle, L_foot, R_ankle, R_foot.
FOOT_JOINTS: tuple[int, ...] = (7, 10, 8, 11)
LEFT_FOOT: tuple[int, ...] = (7, 10)
RIGHT_FOOT: tuple[int, ...] = (8, 11)
# Joints of the 6x6 interaction (contact) field: pelvis, head, L/R ankle, L/R wrist.
CONTACT_JOINTS: tuple[int, ...] = (0, 15, 7, 8, 20, 21)
# Joints whose left/right swap mirrors the body (used for handedness and mirroring).
MIRROR: tuple[int, ...] = (0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18,
                           21, 20)

# Neutral rest pose (T-pose), world positions in metres at scale 1: Z up, facing +X, left is +Y,
# the sole on z = 0. Values follow the SMPL neutral template's joint locations, symmetrised;
# standing height (sole to crown) is about 1.68 m.
REST_POSITIONS = np.array(
    [
        [0.000, 0.000, 0.947],   # pelvis
        [-0.005, 0.069, 0.857],  # L_hip
        [-0.005, -0.069, 0.857],  # R_hip
        [-0.027, 0.000, 1.056],  # spine1
        [-0.011, 0.105, 0.478],  # L_knee
        [-0.011, -0.105, 0.478],  # R_knee
        [-0.026, 0.000, 1.190],  # spine2
        [-0.055, 0.090, 0.080],  # L_ankle
        [-0.055, -0.090, 0.080],  # R_ankle
        [-0.000, 0.000, 1.244],  # spine3
        [0.060, 0.118, 0.024],   # L_foot
        [0.060, -0.118, 0.024],  # R_foot
        [-0.040, 0.000, 1.455],  # neck
        [-0.045, 0.075, 1.372],  # L_collar
        [-0.045, -0.075, 1.372],  # R_collar
        [0.010, 0.000, 1.555],   # head
        [-0.050, 0.174, 1.398],  # L_shoulder
        [-0.050, -0.174, 1.398],  # R_shoulder
        [-0.070, 0.434, 1.386],  # L_elbow
        [-0.070, -0.434, 1.386],  # R_elbow
        [-0.075, 0.698, 1.398],  # L_wrist
        [-0.075, -0.698, 1.398],  # R_wrist
    ],
    dtype=np.float32,
)
# Crown of the head above the head joint (for standing height).
HEAD_TOP = 0.125


def rest_offsets(scale: float = 1.0) -> np.ndarray:
    """Parent-relative bone offsets of the rest pose. -> (22, 3); row 0 is the pelvis position."""
    off = REST_POSITIONS.copy()
    for j in range(1, NUM_JOINTS):
        off[j] = REST_POSITIONS[j] - REST_POSITIONS[PARENTS[j]]
    return (off * scale).astype(np.float32)


def offsets_from_joints(joints) -> np.ndarray:
    """Bone offsets measured from positions (directions of the rest pose, lengths from the data).

    joints: (T, 22, 3) or (22, 3). Uses the median bone length over frames, so a few bad frames do
    not change it. -> (22, 3) offsets with the rest pose's directions; row 0 is the rest pelvis.
    """
    j = np.asarray(joints, np.float64).reshape(-1, NUM_JOINTS, 3)
    rest = rest_offsets()
    out = rest.copy().astype(np.float64)
    for c in range(1, NUM_JOINTS):
        length = np.median(np.linalg.norm(j[:, c] - j[:, PARENTS[c]], axis=-1))
        out[c] = rest[c] / np.linalg.norm(rest[c]) * length
    return out.astype(np.float32)


def forward_kinematics(local_quats, root_pos, offsets):
    """Joint positions and global rotations from local joint rotations.

    local_quats: (..., 22, 4) rotation of each joint relative to its parent (joint 0: global root
        orientation), in the rest pose's frame (identity everywhere gives the T-pose).
    root_pos: (..., 3) pelvis position in world.
    offsets: (22, 3) or (..., 22, 3) parent-relative rest offsets (row 0 ignored).
    Returns (positions (..., 22, 3), global_quats (..., 22, 4)).
    """
    local_quats = jnp.asarray(local_quats)
    offsets = jnp.broadcast_to(jnp.asarray(offsets, local_quats.dtype),
                               local_quats.shape[:-1] + (3,))
    pos = [jnp.asarray(root_pos, local_quats.dtype)]
    glob = [local_quats[..., 0, :]]
    for j in range(1, NUM_JOINTS):  # static unroll over the tree (22 joints): traced once
        p = PARENTS[j]
        pos.append(pos[p] + R.quat_rotate(glob[p], offsets[..., j, :]))
        glob.append(R.quat_mul(glob[p], local_quats[..., j, :]))
    return jnp.stack(pos, axis=-2), jnp.stack(glob, axis=-2)


def heading_direction(joints):
    """Unit facing direction in the ground plane from hips and shoulders.

    joints: (..., 22, 3) -> (..., 3) with zero z. The body's left is across = L - R of hips and
    shoulders; forward = across x up.
    """
    j = jnp.asarray(joints)
    across = (j[..., 1, :] - j[..., 2, :]) + (j[..., 16, :] - j[..., 17, :])
    up = jnp.array([0.0, 0.0, 1.0], j.dtype)
    fwd = jnp.cross(across, up)
    fwd = fwd * jnp.array([1.0, 1.0, 0.0], j.dtype)
    return fwd / jnp.maximum(jnp.linalg.norm(fwd, axis=-1, keepdims=True), 1e-8)


def heading_yaw(joints):
    """Yaw about +Z of the facing direction (0 = facing +X). joints: (..., 22, 3) -> (...,)."""
    f = heading_direction(joints)
    return jnp.arctan2(f[..., 1], f[..., 0])


def standing_height(joints) -> float:
    """Approximate standing height in metres from bone lengths (sole to crown).

    joints: (T, 22, 3). Sums median leg, spine and neck chains, so it does not depend on posture.
    """
    j = np.asarray(joints, np.float64).reshape(-1, NUM_JOINTS, 3)

    def seg(a, b):
        return float(np.median(np.linalg.norm(j[:, a] - j[:, b], axis=-1)))

    leg = 0.5 * (seg(1, 4) + seg(4, 7) + seg(2, 5) + seg(5, 8))
    hip_drop = float(np.median(j[:, 0, 2] - 0.5 * (j[:, 1, 2] + j[:, 2, 2])))
    torso = seg(0, 3) + seg(3, 6) + seg(6, 9) + seg(9, 12) + seg(12, 15)
    ankle_height = REST_POSITIONS[7, 2] * (leg / _REST_LEG)
    return leg + max(hip_drop, 0.0) + torso + ankle_height + HEAD_TOP * (torso / _REST_TORSO)


def _rest_chain(idx):
    return float(sum(np.linalg.norm(REST_POSITIONS[a] - REST_POSITIONS[b]) for a, b in idx))


_REST_LEG = _rest_chain([(1, 4), (4, 7)])
_REST_TORSO = _rest_chain([(0, 3), (3, 6), (6, 9), (9, 12), (12, 15)])


# Where the waiting reactor stands before the first plan (the paper's "masked prefix"): this far
# (m, pelvis to pelvis) in front of the actor, facing it. A planner trained now records its
# training data's median first-frame distance (``representation.warmup_distance``, see
# :func:`warmup_distance`); this is the fallback for checkpoints that do not: 1.9 m, the median of
# the built-in set's training split (10-90 %: 0.73-2.97 m). The planner carries the relative
# motion of its first windows over from there: from 1.2 m (the earlier default) it ended 0.3 m
# closer than the ground truth and walked into the actor in half the test interactions
# (interpenetration 3,430 cm^3 against 415 from 1.9 m; benchmarks/NOTES.md, "Session 11").
WARMUP_DISTANCE = 1.9


def warmup_distance(cfg) -> float:
    """The waiting distance (m) of a model built from ``cfg`` (a config.Config): its
    ``representation.warmup_distance``, or WARMUP_DISTANCE where that is unset."""
    d = cfg.representation.warmup_distance
    return WARMUP_DISTANCE if d is None else float(d)


def first_frame_distance(pairs) -> float:
    """Median pelvis-to-pelvis ground distance (m) at the first frame of ``pairs``: an iterable
    of (reactor (T, 22, 3), actor (T, 22, 3)) joint arrays (each T >= 1)."""
    d = [float(np.linalg.norm(np.asarray(r)[0, 0, :2] - np.asarray(a)[0, 0, :2])) for r, a in pairs]
    if not d:
        raise ValueError("first_frame_distance: no clips")
    return float(np.median(d))


_STANDING_QUATS = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (NUM_JOINTS, 1))
_ARM = np.deg2rad(80.0)
_STANDING_QUATS[16] = [np.cos(-_ARM / 2), np.sin(-_ARM / 2), 0.0, 0.0]  # left arm down (about +X)
_STANDING_QUATS[17] = [np.cos(_ARM / 2), np.sin(_ARM / 2), 0.0, 0.0]    # right arm down


def standing_pose_jnp(root_xy, yaw, scale: float = 1.0):
    """:func:`standing_pose` as a traceable JAX function. root_xy: (2,); yaw: () -> (22, 3)."""
    yaw = jnp.asarray(yaw, jnp.float32)
    q = jnp.asarray(_STANDING_QUATS).at[0].set(
        jnp.stack([jnp.cos(yaw / 2), 0.0 * yaw, 0.0 * yaw, jnp.sin(yaw / 2)]))
    xy = jnp.asarray(root_xy, jnp.float32)
    root = jnp.concatenate([xy, jnp.full((1,), REST_POSITIONS[0, 2] * scale, jnp.float32)])
    pos, _ = forward_kinematics(q, root, rest_offsets(scale))
    return pos


def standing_pose(root_xy=(0.0, 0.0), yaw: float = 0.0, scale: float = 1.0) -> np.ndarray:
    """A relaxed standing pose (arms down at the sides), feet on the floor. -> (22, 3).

    root_xy: pelvis position in the ground plane; yaw: facing direction about +Z (0 = +X).
    """
    q = _STANDING_QUATS.copy()
    q[0] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    off = rest_offsets(scale)
    root = np.array([root_xy[0], root_xy[1], REST_POSITIONS[0, 2] * scale], np.float32)
    pos, _ = forward_kinematics(q, root, off)
    return np.asarray(pos, np.float32)


def warmup_placement(actor_frame, distance: float = WARMUP_DISTANCE):
    """Where the waiting reactor stands: ``distance`` m in front of the actor, facing it.
    actor_frame: (22, 3) -> (pelvis ground position xy (2,), facing yaw ()). Traceable."""
    a = jnp.asarray(actor_frame, jnp.float32)
    yaw = heading_yaw(a)
    xy = a[0, :2] + distance * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    return xy, yaw + jnp.pi


def warmup_pose(actor_frame, scale: float = 1.0, distance: float = WARMUP_DISTANCE):
    """The warm-up pose (the paper's "masked prefix"): until h actor frames exist the reactor
    stands :func:`standing_pose` ``distance`` m in front of ``actor_frame`` (22, 3), facing it.
    The one definition, used by the online planner, the interaction step, the live loop and the
    sweep. Traceable (jit/vmap); returns a JAX array (22, 3)."""
    xy, yaw = warmup_placement(actor_frame, distance)
    return standing_pose_jnp(xy, yaw, scale)


# ----------------------------------------------------------------------------------------------
# The capsule body: one capsule per bone parent -> child (named by the child joint) plus a head
# sphere. Capsule k spans ``J[a] + s * (J[b] - J[a])`` for s in [sa, sb]; sa == sb is a sphere.
# Radii in metres for an adult (standing height ~1.7 m); torso capsules overlap each other, which
# does not matter because a point counts once however many capsules of one body contain it.
_BONE_RADIUS = {
    "L_hip": 0.09, "R_hip": 0.09,             # pelvis -> hip: the pelvis / buttocks
    "spine1": 0.11, "spine2": 0.11, "spine3": 0.11,   # lower and mid torso
    "L_knee": 0.07, "R_knee": 0.07,           # thighs
    "L_ankle": 0.05, "R_ankle": 0.05,         # shins
    "L_foot": 0.04, "R_foot": 0.04,           # feet (ankle -> ball)
    "neck": 0.07,                             # spine3 -> neck: upper chest
    "L_collar": 0.07, "R_collar": 0.07,       # spine3 -> collar: upper chest, sideways
    "head": 0.05,                             # neck -> head joint: the neck
    "L_shoulder": 0.05, "R_shoulder": 0.05,   # collar -> shoulder
    "L_elbow": 0.045, "R_elbow": 0.045,       # upper arms
    "L_wrist": 0.04, "R_wrist": 0.04,         # forearms (no hand joints in SMPL-22)
}
HEAD_RADIUS = 0.10
HEAD_CENTRE = 1.3   # head sphere centre: neck + 1.3 * (head - neck), i.e. above the head joint
_NAMES = tuple(n for n in JOINT_INDEX if n != "pelvis")
CAPSULE_NAMES: tuple[str, ...] = _NAMES + ("head_sphere",)
# (a, b, sa, sb) per capsule; 22 capsules: bones of joints 1..21, then the head sphere.
CAPSULES = np.array(
    [[PARENTS[j], j, 0.0, 1.0] for j in range(1, NUM_JOINTS)]
    + [[JOINT_INDEX["neck"], JOINT_INDEX["head"], HEAD_CENTRE, HEAD_CENTRE]], np.float32)
BODY_RADII = np.array([_BONE_RADIUS[n] for n in _NAMES] + [HEAD_RADIUS], np.float32)


def body_capsules(joints):
    """Capsule segments of the SMPL-22 body. joints: (..., 22, 3) -> (..., 22, 2, 3) endpoints
    in the order of :data:`CAPSULE_NAMES` (radii: :data:`BODY_RADII`)."""
    j = jnp.asarray(joints)
    if j.ndim < 2 or j.shape[-2:] != (NUM_JOINTS, 3):
        raise ValueError(f"body_capsules: expected joints of shape (..., {NUM_JOINTS}, 3), "
                         f"got {tuple(j.shape)}")
    a = j[..., CAPSULES[:, 0].astype(np.int32), :]
    b = j[..., CAPSULES[:, 1].astype(np.int32), :]
    sa = jnp.asarray(CAPSULES[:, 2:3])
    sb = jnp.asarray(CAPSULES[:, 3:4])
    return jnp.stack([a + sa * (b - a), a + sb * (b - a)], axis=-2)

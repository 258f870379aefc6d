"""Human motion (22 SMPL joints) -> Unitree H1 joint angles and root pose, as a pure JAX function.

:func:`retarget` maps a clip ``joints (T, 22, 3)`` (project frame: Z up, metres) to H1 ``qpos
(T, 26)`` (root position, root quaternion (w, x, y, z), the 19 hinges in ``envs.h1`` order). It
is jit-compiled, vmap-able over clips, and written with ``lax`` control flow only.

1. **Scale.** ``s = robot height / person height`` (:func:`robot_height`, the H1's sole-to-
   helmet height with straight legs, 1.80 m; :func:`person_height`, the person's from bone
   lengths as ``skeleton.standing_height``). Two ways to use it (:func:`targets`,
   ``config.scaling``): ``"height"`` scales the whole person by ``s`` about ``center`` (a ground
   point, default the first frame's pelvis); ``"bones"`` (the default) keeps the person's bone
   directions at the robot's proportions: each limb segment (pelvis-hip, thigh, shank, trunk to
   the shoulder, upper arm, forearm) scaled by its robot/person length ratio, the pelvis path
   by the leg-length ratio, the toes by ``s``. Why the default is not the plain height scale:
   at equal height the H1's legs are ~15 % shorter and its trunk ~25 % longer than the CMU
   subjects', so no pose of the robot gets near the height-scaled person (5.9 cm mean
   keypoint error on the CMU captures, feet 7 cm in the air; mink on the same targets does no
   better; benchmarks/NOTES.md). Either way the targets are lifted so that the person's
   standing ankle height (10th percentile over the clip) is the robot's ankle height over its
   flat sole. These are the *targets*; every error this module reports is a distance to them
   ("keypoint error after scaling").
2. **Keypoints.** Thirteen points of the robot (``KEYPOINTS``: pelvis, hips, knees, ankles,
   shoulders, elbows, wrists; each a body of the H1 and a point in it) are matched to the scaled
   joints, plus three directions (``DIRECTIONS``: neck->head on the torso, ankle->toe on each foot)
   and the body heading (``skeleton.heading_direction``) on the pelvis' forward axis. Six sole
   points (``SOLES``: heel and toe-bar ends of each foot) are kept above the floor (one-sided),
   pulled onto it where the person's foot is planted (:func:`contact_weights`), and held in
   place on the ground while planted in consecutive frames (against foot skating).
3. **IK.** Damped Gauss-Newton (Levenberg-Marquardt with a fixed damping ``config.damping``) on
   the 25 coordinates (root translation, root rotation as a world-frame increment, 19 hinges).
   The forward kinematics is this module's own JAX function of the MjModel's body tree
   (:class:`Kinematics`, :func:`forward_kinematics`; equal to ``mujoco.mj_kinematics``, tested)
   and the Jacobian is analytic (hinge j moves point p by ``axis_j x (p - anchor_j)``), so one
   iteration costs one FK pass and a 25 x 25 solve. Chosen over MJX's ``kinematics`` because it
   computes only the 20 robot bodies and no inertia/geom quantities, and gives the Jacobian
   without autodiff. Joint limits: every step is clipped into ``jnt_range`` (projected
   Gauss-Newton), so no output violates them.
4. **Time.** ``lax.scan`` over frames: each frame starts from the previous frame's solution
   (``config.iters`` iterations; the first frame ``config.iters_first`` from the standing pose
   turned to the person's heading), and a temporal term ``config.smooth * (x - x_prev)`` in the
   least squares smooths the solution causally. The per-frame pieces are functions of their own
   (:func:`first_solve`, :func:`next_solve`), so the same solve works online, frame by frame
   (:func:`online_start`, :func:`online_step`: the live server's robot), with the scene's
   scaling (:class:`Scaling`) fixed at the stream's first frame and the person's proportions
   measured on each frame (:func:`online_scaling`) instead of taken from the whole clip.

Use :func:`check_joints` (host side) before :func:`retarget` to reject clips that cannot be
retargeted (NaN/inf frames, wrong shapes, a degenerate height); inside jit a NaN input gives NaN
output, never an error.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs import h1
from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.motion import MotionFormatError

# Robot keypoints: (name, H1 body, point in that body's frame (m), project joint it matches).
# Hips: the hip roll link origin, where the yaw, roll and pitch axes (nearly) meet. Knees,
# ankles, elbows: the link origins (the joint axes). Shoulders: the shoulder roll link origin.
# Wrists: the end of the forearm (the hand sphere of the elbow link; the H1 has no wrist).
# Pelvis: the hips' midpoint raised by the human rest pelvis-above-hips height (x 1.07).
KEYPOINTS: tuple[tuple[str, str, tuple[float, float, float], int], ...] = (
    ("pelvis", "pelvis", (0.0445, 0.0, -0.078), 0),
    ("L_hip", "left_hip_roll_link", (0.0, 0.0, 0.0), 1),
    ("R_hip", "right_hip_roll_link", (0.0, 0.0, 0.0), 2),
    ("L_knee", "left_knee_link", (0.0, 0.0, 0.0), 4),
    ("R_knee", "right_knee_link", (0.0, 0.0, 0.0), 5),
    ("L_ankle", "left_ankle_link", (0.0, 0.0, 0.0), 7),
    ("R_ankle", "right_ankle_link", (0.0, 0.0, 0.0), 8),
    ("L_shoulder", "left_shoulder_roll_link", (0.0, 0.0, 0.0), 16),
    ("R_shoulder", "right_shoulder_roll_link", (0.0, 0.0, 0.0), 17),
    ("L_elbow", "left_elbow_link", (0.0, 0.0, 0.0), 18),
    ("R_elbow", "right_elbow_link", (0.0, 0.0, 0.0), 19),
    ("L_wrist", "left_elbow_link", (0.28, 0.0, -0.015), 20),
    ("R_wrist", "right_elbow_link", (0.28, 0.0, -0.015), 21),
)
KEYPOINT_NAMES = tuple(k[0] for k in KEYPOINTS)
KEYPOINT_JOINTS = np.array([k[3] for k in KEYPOINTS], np.int32)       # (13,)
NUM_KEYPOINTS = len(KEYPOINTS)
# Directions: (name, H1 body, project joint from, project joint to). On the robot, the human rest
# pose's direction of that bone, fixed in the body (so the robot's rest matches the human's).
DIRECTIONS: tuple[tuple[str, str, int, int], ...] = (
    ("head", "torso_link", 12, 15),
    ("L_foot", "left_ankle_link", 7, 10),
    ("R_foot", "right_ankle_link", 8, 11),
)
NUM_DIRECTIONS = len(DIRECTIONS)
DIRECTION_FROM = np.array([d[2] for d in DIRECTIONS], np.int32)     # (3,)
DIRECTION_TO = np.array([d[3] for d in DIRECTIONS], np.int32)       # (3,)
# Sole points: the bottoms of the foot capsules (Unitree's classes foot1..foot3: radius 0.014,
# lowest axis points at z = -0.056 in the ankle frame): heel, and the two ends of the toe bar.
SOLES: tuple[tuple[str, tuple[float, float, float], int], ...] = tuple(
    (body, off, part) for body, part0 in (("left_ankle_link", 0), ("right_ankle_link", 1))
    for off, part in (((-0.035, 0.0, -0.07), part0), ((0.14, -0.03, -0.07), part0 + 2),
                      ((0.14, 0.03, -0.07), part0 + 2)))
# Which planted-ness each sole point follows: 0/1 the left/right heel (ankle), 2/3 the toes.
SOLE_PART = np.array([s[2] for s in SOLES], np.int32)                  # (6,)
CONTACT_HEIGHT = 0.03     # m above its planted height: a foot part counts as planted below this
CONTACT_RAMP = 0.02       # m over which the contact weight falls from 1 to 0
NUM_COORDS = 6 + h1.NUM_HINGES    # 25: root translation, root rotation, hinges
HELMET_GEOM = "helmet"


@dataclasses.dataclass(frozen=True)
class RetargetConfig:
    """Weights (residual units: m for positions, unit-vector differences for directions, rad for
    the temporal term) and iteration counts of :func:`retarget`."""
    iters_first: int = 40         # Gauss-Newton iterations on the first frame
    iters: int = 4                # per later frame (warm-started from the previous one)
    damping: float = 1e-4         # LM damping added to the normal equations' diagonal
    w_keypoint: tuple[float, ...] = (1.0,) * NUM_KEYPOINTS
    w_direction: tuple[float, ...] = (0.1, 0.1, 0.1)   # head, L_foot, R_foot
    w_heading: float = 0.05
    smooth: float = 0.1           # temporal term on the hinges (rad) and root rotation
    smooth_root: float = 0.3      # temporal term on the root translation (m)
    max_step: float = 0.5         # largest hinge change per iteration (rad)
    w_floor: float = 1.0          # sole points below the floor (one-sided)
    w_contact: float = 0.3        # sole points onto the floor where the person's foot is planted
    w_stick: float = 0.3          # planted sole points keep the previous frame's ground position
    scaling: str = "bones"        # "bones" or "height": see :func:`targets`


class Kinematics(NamedTuple):
    """The H1's body tree as arrays (from :func:`kinematics_from_model`). nb = 20 robot bodies,
    the pelvis first, parents before children; K keypoints, D directions."""
    parent: np.ndarray        # (nb,) int, index into these arrays (-1 for the pelvis)
    body_pos: np.ndarray      # (nb, 3) body offset in its parent's frame
    body_rot: np.ndarray      # (nb, 3, 3) body rotation in its parent's frame
    hinge: np.ndarray         # (nb,) index of the body's hinge in the 19 (-1: none)
    axis: np.ndarray          # (nb, 3) hinge axis in the body frame
    anchor: np.ndarray        # (nb, 3) hinge anchor (jnt_pos) in the body frame
    hinge_body: np.ndarray    # (19,) body index of each hinge
    lower: np.ndarray         # (19,) hinge lower limit (rad)
    upper: np.ndarray         # (19,) hinge upper limit (rad)
    key_body: np.ndarray      # (K,) body index of each keypoint
    key_offset: np.ndarray    # (K, 3) keypoint in its body's frame
    key_mask: np.ndarray      # (K, 19) 1 where the hinge moves the keypoint
    dir_body: np.ndarray      # (D,) body index of each direction
    dir_local: np.ndarray     # (D, 3) unit direction in its body's frame
    dir_mask: np.ndarray      # (D, 19)
    sole_body: np.ndarray     # (S,) body index of each sole point
    sole_offset: np.ndarray   # (S, 3) sole point in its body's frame
    sole_mask: np.ndarray     # (S, 19)
    rest_keypoints: np.ndarray  # (K, 3) keypoints at qpos0 (pelvis at the origin)
    body_ids: np.ndarray      # (nb,) MuJoCo body ids of the rows


def kinematics_from_model(model: mujoco.MjModel) -> Kinematics:
    """The robot's tree, keypoints and directions as arrays. model: the H1 (envs.h1.build_model;
    extra bodies such as the mocap actor are ignored). Raises ValueError for a joint that is not
    a hinge (below the free root) or a body with more than one joint."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    if root < 0 or model.body_jntnum[root] != 1 or \
            model.jnt_type[model.body_jntadr[root]] != mujoco.mjtJoint.mjJNT_FREE:
        raise ValueError("envs/retarget.py: the model has no free-floating 'pelvis' body")
    ids = [root]
    for b in range(root + 1, model.nbody):   # MuJoCo numbers a subtree after its root
        if model.body_parentid[b] in ids:
            ids.append(b)
    row = {b: i for i, b in enumerate(ids)}
    hinge_names = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n): k
                   for k, n in enumerate(h1.JOINT_NAMES)}
    nb = len(ids)
    parent = np.array([row.get(model.body_parentid[b], -1) for b in ids], np.int32)
    parent[0] = -1
    hinge = np.full(nb, -1, np.int32)
    axis = np.tile(np.array([0.0, 0.0, 1.0]), (nb, 1))
    anchor = np.zeros((nb, 3))
    for i, b in enumerate(ids[1:], 1):
        n = model.body_jntnum[b]
        if n > 1:
            raise ValueError(f"envs/retarget.py: body {model.body(b).name} has {n} joints")
        if n == 1:
            j = model.body_jntadr[b]
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or j not in hinge_names:
                raise ValueError(f"envs/retarget.py: joint {model.jnt(j).name} is not one of "
                                 f"the H1's hinges")
            hinge[i] = hinge_names[j]
            axis[i] = model.jnt_axis[j]
            anchor[i] = model.jnt_pos[j]
    if sorted(hinge[hinge >= 0].tolist()) != list(range(h1.NUM_HINGES)):
        raise ValueError("envs/retarget.py: the model's hinges are not the H1's 19")
    hinge_body = np.array([int(np.where(hinge == k)[0][0]) for k in range(h1.NUM_HINGES)],
                          np.int32)
    rot = np.stack([_quat_to_mat_np(model.body_quat[b]) for b in ids])
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in h1.JOINT_NAMES]
    lower, upper = model.jnt_range[jid, 0].copy(), model.jnt_range[jid, 1].copy()

    def ancestors(i):
        out = set()
        while i >= 0:
            out.add(i)
            i = parent[i]
        return out

    def mask(bodies):
        return np.array([[1.0 if hinge_body[k] in ancestors(b) else 0.0
                          for k in range(h1.NUM_HINGES)] for b in bodies], np.float32)

    name_row = {model.body(b).name: i for i, b in enumerate(ids)}
    key_body = np.array([name_row[k[1]] for k in KEYPOINTS], np.int32)
    key_offset = np.array([k[2] for k in KEYPOINTS], np.float64)
    dir_body = np.array([name_row[d[1]] for d in DIRECTIONS], np.int32)
    sole_body = np.array([name_row[b] for b, _, _ in SOLES], np.int32)
    sole_offset = np.array([o for _, o, _ in SOLES], np.float64)
    # The body's world rotation at qpos0 (root identity) turns the human rest direction local.
    d = mujoco.MjData(model)
    d.qpos[:] = 0.0
    d.qpos[3] = 1.0
    mujoco.mj_kinematics(model, d)
    dir_local = []
    for name, body, a, b in DIRECTIONS:
        v = S.REST_POSITIONS[b].astype(np.float64) - S.REST_POSITIONS[a]
        v /= np.linalg.norm(v)
        dir_local.append(d.xmat[ids[name_row[body]]].reshape(3, 3).T @ v)
    rest_kp = [d.xpos[ids[k]] + d.xmat[ids[k]].reshape(3, 3) @ o
               for k, o in zip(key_body, key_offset)]
    rest_kp = np.asarray(rest_kp) - d.xpos[ids[0]]
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    return Kinematics(parent, f32(model.body_pos[ids]), f32(rot), hinge, f32(axis), f32(anchor),
                      hinge_body, f32(lower), f32(upper), key_body, f32(key_offset),
                      mask(key_body), dir_body, f32(dir_local), mask(dir_body),
                      sole_body, f32(sole_offset), mask(sole_body), f32(rest_kp),
                      np.array(ids, np.int32))


def _quat_to_mat_np(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)


def robot_height(model: mujoco.MjModel) -> float:
    """Sole-to-helmet-top height (m) of the H1 standing with straight legs (qpos0)."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, HELMET_GEOM)
    if g < 0:
        raise ValueError(f"envs/retarget.py: the H1 model has no '{HELMET_GEOM}' geom")
    return float(d.geom_xpos[g, 2] + model.geom_size[g, 0] - h1.foot_bottom(model, d))


def robot_ankle_height(model: mujoco.MjModel) -> float:
    """Height (m) of the ankle joint over the lowest foot point with the foot flat (qpos0)."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "left_ankle_link")
    return float(d.xpos[b, 2] - h1.foot_bottom(model, d))


@functools.lru_cache(maxsize=1)
def default_model() -> mujoco.MjModel:
    """The meshless H1 (envs.h1.build_model(meshes=False)), built once."""
    return h1.build_model(meshes=False)


def keypoint_model() -> mujoco.MjModel:
    """The meshless H1 with a site ``kp_<name>`` at each of the 13 keypoints (for mink and for
    checking :func:`keypoints_from_qpos` against MuJoCo; same bodies and kinematics)."""
    spec = h1.build_spec(meshes=False)
    for name, body, off, _ in KEYPOINTS:
        spec.body(body).add_site(name=f"kp_{name}", pos=list(off), size=[0.01, 0, 0])
    return spec.compile()


@functools.lru_cache(maxsize=1)
def default_kinematics() -> Kinematics:
    """:func:`kinematics_from_model` of :func:`default_model`, built once."""
    return kinematics_from_model(default_model())


@functools.lru_cache(maxsize=1)
def _robot_constants() -> tuple[float, float]:
    m = default_model()
    return robot_height(m), robot_ankle_height(m)


# --------------------------------------------------------------------------------------------
# Forward kinematics (JAX)
def _rodrigues(axis, angle):
    """Rotation matrices about unit axes. axis: (..., 3), angle: (...) -> (..., 3, 3)."""
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = jnp.cos(angle), jnp.sin(angle)
    t = 1.0 - c
    return jnp.stack([
        jnp.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s], -1),
        jnp.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s], -1),
        jnp.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t], -1),
    ], -2)


def _skew(v):
    """Cross-product matrices. v: (..., 3) -> (..., 3, 3) with skew(v) @ u = v x u."""
    z = jnp.zeros_like(v[..., 0])
    return jnp.stack([
        jnp.stack([z, -v[..., 2], v[..., 1]], -1),
        jnp.stack([v[..., 2], z, -v[..., 0]], -1),
        jnp.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


def _exp_so3(w):
    """Rotation matrix of a rotation vector. w: (3,) -> (3, 3)."""
    angle = jnp.sqrt(jnp.sum(w * w) + 1e-20)
    return _rodrigues(w / angle, angle)


def forward_kinematics(kin: Kinematics, root_pos, root_rot, hinges):
    """World frames of the robot bodies (one pose; vmap for batches).

    root_pos: (3,) pelvis position; root_rot: (3, 3) pelvis rotation; hinges: (19,) radians.
    -> (xpos (nb, 3), xmat (nb, 3, 3), hinge world axes (nb, 3), hinge world anchors (nb, 3)),
    rows in ``kin.body_ids`` order; equal to mujoco's ``data.xpos`` / ``data.xmat``.
    """
    dtype = jnp.asarray(root_pos).dtype
    nb = kin.parent.shape[0]
    q = jnp.where(kin.hinge >= 0, jnp.asarray(hinges)[jnp.maximum(kin.hinge, 0)], 0.0)
    consts = (jnp.arange(1, nb), jnp.asarray(kin.parent[1:]), jnp.asarray(kin.body_pos[1:], dtype),
              jnp.asarray(kin.body_rot[1:], dtype), jnp.asarray(kin.axis[1:], dtype),
              jnp.asarray(kin.anchor[1:], dtype), q[1:])
    pos0 = jnp.zeros((nb, 3), dtype).at[0].set(root_pos)
    rot0 = jnp.zeros((nb, 3, 3), dtype).at[0].set(root_rot)

    def body(carry, c):
        pos, rot, axw, anc = carry
        i, p, bpos, brot, ax, jpos, qi = c
        x = pos[p] + rot[p] @ bpos
        m = rot[p] @ brot
        a_w = m @ ax
        anchor = x + m @ jpos
        m2 = m @ _rodrigues(ax, qi)
        x2 = anchor - m2 @ jpos
        return (pos.at[i].set(x2), rot.at[i].set(m2), axw.at[i].set(a_w),
                anc.at[i].set(anchor)), None

    init = (pos0, rot0, jnp.zeros((nb, 3), dtype), jnp.zeros((nb, 3), dtype))
    (pos, rot, axw, anc), _ = jax.lax.scan(body, init, consts)
    return pos, rot, axw, anc


def quat_from_matrix(m):
    """(w, x, y, z) unit quaternion of a rotation matrix, w >= 0. m: (..., 3, 3) -> (..., 4)."""
    q = R.matrix_to_quat(m)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def matrix_from_quat(q):
    """Rotation matrix of (w, x, y, z) quaternions. q: (..., 4) -> (..., 3, 3)."""
    return R.quat_to_matrix(R.quat_normalize(jnp.asarray(q)))


def keypoints_from_qpos(kin: Kinematics, qpos):
    """Robot keypoints of H1 poses. qpos: (..., 26) -> (..., 13, 3) world positions."""
    qpos = jnp.asarray(qpos)
    flat = qpos.reshape((-1, qpos.shape[-1]))

    def one(q):
        pos, rot, _, _ = forward_kinematics(kin, q[:3], matrix_from_quat(q[3:7]), q[7:])
        return pos[kin.key_body] + jnp.einsum("kij,kj->ki", rot[kin.key_body],
                                              jnp.asarray(kin.key_offset, q.dtype))

    out = jax.vmap(one)(flat)
    return out.reshape(qpos.shape[:-1] + (NUM_KEYPOINTS, 3))


# --------------------------------------------------------------------------------------------
# Targets
def person_height(joints):
    """Standing height (m) of a person from bone lengths: ``skeleton.standing_height`` in JAX.
    joints: (T, 22, 3) -> scalar."""
    j = jnp.asarray(joints)

    def seg(a, b):
        return jnp.median(jnp.linalg.norm(j[:, a] - j[:, b], axis=-1))

    leg = 0.5 * (seg(1, 4) + seg(4, 7) + seg(2, 5) + seg(5, 8))
    hip_drop = jnp.median(j[:, 0, 2] - 0.5 * (j[:, 1, 2] + j[:, 2, 2]))
    torso = seg(0, 3) + seg(3, 6) + seg(6, 9) + seg(9, 12) + seg(12, 15)
    rest_leg = S._REST_LEG
    rest_torso = S._REST_TORSO
    return (leg + jnp.maximum(hip_drop, 0.0) + torso + S.REST_POSITIONS[7, 2] * (leg / rest_leg)
            + S.HEAD_TOP * (torso / rest_torso))


def scale_for(joints, height: float | None = None):
    """The scale factor robot height / person height. joints: (T, 22, 3) -> scalar."""
    rh = _robot_constants()[0] if height is None else height
    return rh / person_height(joints)


# Bone groups whose length the robot fixes in "bones" scaling: (human joint a, human joint b,
# keypoint row a, keypoint row b) of the left side (the right side is averaged in).
SEGMENTS: tuple[tuple[int, int, int, int], ...] = (
    (0, 1, 0, 1),       # pelvis -> hip
    (1, 4, 1, 3),       # thigh
    (4, 7, 3, 5),       # shank
    (0, 16, 0, 7),      # pelvis -> shoulder (the H1's rigid trunk; spine, collars, neck, head)
    (16, 18, 7, 9),     # upper arm
    (18, 20, 9, 11),    # forearm
)
_MIRROR_KP = np.array([0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11], np.int32)
# The segment setting the length of each project joint's bone (parent -> joint); -1: the toes,
# which keep the height scale.
JOINT_SEGMENT = np.array([-1, 0, 0, 3, 1, 1, 3, 2, 2, 3, -1, -1, 3, 3, 3, 3, 3, 3, 4, 4, 5, 5],
                         np.int32)


def _path_matrix() -> np.ndarray:
    """(22, 22): [c, b] = 1 where joint b (not the root) is on the path from the root to c."""
    out = np.zeros((S.NUM_JOINTS, S.NUM_JOINTS), np.float32)
    for c in range(S.NUM_JOINTS):
        b = c
        while b > 0:
            out[c, b] = 1.0
            b = S.PARENTS[b]
    return out


_PATH = _path_matrix()
SCALINGS = ("height", "bones")


def _segment_lengths(j):
    """Median human lengths of SEGMENTS (left and right averaged). j: (T, 22, 3) -> (6,)."""
    mir = np.asarray(S.MIRROR)
    a = np.array([g[0] for g in SEGMENTS])
    b = np.array([g[1] for g in SEGMENTS])
    left = jnp.median(jnp.linalg.norm(j[:, b] - j[:, a], axis=-1), axis=0)
    right = jnp.median(jnp.linalg.norm(j[:, mir[b]] - j[:, mir[a]], axis=-1), axis=0)
    return 0.5 * (left + right)


def robot_segment_lengths(kin: Kinematics) -> np.ndarray:
    """The H1's lengths of SEGMENTS at qpos0 (left and right averaged). -> (6,)."""
    p = np.asarray(kin.rest_keypoints, np.float64)
    a = np.array([g[2] for g in SEGMENTS])
    b = np.array([g[3] for g in SEGMENTS])
    return 0.5 * (np.linalg.norm(p[b] - p[a], axis=-1)
                  + np.linalg.norm(p[_MIRROR_KP[b]] - p[_MIRROR_KP[a]], axis=-1))


class Scaling(NamedTuple):
    """How the person is put at the robot's size: a clip's own (:func:`scaling_of`), or a live
    frame's (:func:`online_scaling`). Leading batch axes of a vmap in front."""
    bone: jax.Array       # (22,) factor of each joint's bone (parent -> joint)
    root: jax.Array       # (3,) factor of the pelvis path about ``center`` per axis (x, y: the
    #                       scene factor; z: the pelvis height; all equal but for a live frame)
    center: jax.Array     # (2,) ground point the scaling keeps fixed
    lift: jax.Array       # () m added to every z (the standing ankle to the robot's ankle height)
    toe_floor: jax.Array  # () m planted height of the scaled toes (:func:`contact_weights`)


def scaling_of(joints, scale, center, kin: Kinematics | None = None,
               scaling: str = "bones") -> Scaling:
    """The scaling of :func:`targets` from a clip's statistics.

    ``scaling="height"``: every bone and the pelvis path by ``scale`` (= ``scale * (joints -
    center) + center``), one factor for everything.
    ``scaling="bones"``: the pelvis path scaled by the robot/person leg-length ratio about
    ``center`` (a shorter leg takes shorter steps, the pelvis lower), every bone of the tree
    the person's bone vector times the robot/person ratio of its segment (``SEGMENTS``:
    pelvis-hip, thigh, shank, trunk to the shoulder, upper arm, forearm, median lengths over the
    clip; the toes ``scale``): the person's directions at the robot's proportions.
    Either way the lift puts the person's standing ankle height (10th percentile of the scaled
    ankle heights over the clip) at the robot's ankle height over its flat sole, and
    ``toe_floor`` is the 10th percentile of the lifted toe heights.
    joints: (T, 22, 3); scale: () height scale; center: (2,) ground point -> :class:`Scaling`.
    """
    if scaling not in SCALINGS:
        raise ValueError(f"envs/retarget.py: scaling must be one of {SCALINGS}, got {scaling!r}")
    j = jnp.asarray(joints)
    dt = j.dtype
    c = jnp.asarray(center, dt)
    s = jnp.asarray(scale, dt)
    if scaling == "height":
        bone, root = jnp.full((S.NUM_JOINTS,), s, dt), s
    else:
        kin = default_kinematics() if kin is None else kin
        robot = jnp.asarray(robot_segment_lengths(kin), dt)                       # (6,)
        person = _segment_lengths(j)                                              # (6,)
        ratio = robot / person
        root = (robot[1] + robot[2]) / (person[1] + person[2])
        bone = jnp.where(JOINT_SEGMENT >= 0, ratio[jnp.maximum(JOINT_SEGMENT, 0)], s)  # (22,)
    root = jnp.full((3,), root, dt)
    t = apply_scaling(j, Scaling(bone, root, c, jnp.zeros((), dt), jnp.zeros((), dt)))
    ankle = jnp.concatenate([t[:, 7, 2], t[:, 8, 2]])
    lift = _robot_constants()[1] - jnp.percentile(ankle, 10.0)
    toe_floor = jnp.percentile(t[:, [10, 11], 2] + lift, 10.0)
    return Scaling(bone, root, c, lift, toe_floor)


def about_ground(x, center, factor):
    """Points scaled by ``factor`` about the ground point ``(center, 0)`` (z about the floor):
    the scene scaling of the pelvis path here and of the actor moved with the robot's scene
    (``envs.h1_tracking.scale_actor``, ``humanx_jax.robot.RobotReactor``).
    x: (..., 3); center: (2,); factor: () or (3,) per axis -> (..., 3)."""
    x = jnp.asarray(x)
    c = jnp.concatenate([jnp.asarray(center, x.dtype), jnp.zeros((1,), x.dtype)])
    return factor * (x - c) + c


def apply_scaling(joints, sc: Scaling):
    """The person at the robot's size: the pelvis path scaled by ``sc.root`` (per axis) about
    ``sc.center``, each bone by its ``sc.bone`` factor, raised by ``sc.lift``.
    joints: (..., 22, 3) -> (..., 22, 3)."""
    j = jnp.asarray(joints)
    dt = j.dtype
    par = np.maximum(np.asarray(S.PARENTS), 0)
    bone = (j - j[..., par, :]) * sc.bone[:, None]                               # (..., 22, 3)
    root = about_ground(j[..., 0, :], sc.center, sc.root)                        # (..., 3)
    t = root[..., None, :] + jnp.einsum("cb,...bi->...ci", jnp.asarray(_PATH, dt), bone)
    return t + jnp.array([0.0, 0.0, 1.0], dt) * sc.lift


def targets(joints, scale, center, kin: Kinematics | None = None, scaling: str = "bones"):
    """The scaled person the robot is fitted to (every joint, though 13 are keypoints): the
    clip's own :func:`scaling_of` applied (:func:`apply_scaling`).
    joints: (T, 22, 3); scale: () height scale; center: (2,) ground point -> (T, 22, 3).
    """
    return apply_scaling(joints, scaling_of(joints, scale, center, kin, scaling))


# --------------------------------------------------------------------------------------------
# The solver
def _unit(v):
    return v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-8)


def _onehot(idx, n: int) -> np.ndarray:
    """Constant selection matrix: (len(idx), n) with a 1 at [i, idx[i]] (a gather as a matmul,
    which XLA's CPU backend runs much faster than a batched gather)."""
    out = np.zeros((len(idx), n), np.float32)
    out[np.arange(len(idx)), np.asarray(idx)] = 1.0
    return out


def _normal_equations(kin, cfg, x, frame):
    """Gauss-Newton normal equations of the weighted residuals at pose x.

    x: (root_pos (3,), root_rot (3, 3), hinges (19,)); frame: (key targets (K, 3), direction
    targets (D, 3), heading (2,), sole contact weights (S,), previous x, previous sole points
    (S, 3), previous contact weights (S,)). -> (A (25, 25) = J^T J, g (25,) = J^T r).

    Residuals (weights in :class:`RetargetConfig`): keypoint positions; directions; the pelvis
    forward axis against the heading; sole points below the floor (one-sided), onto the floor
    where planted, and kept in place on the ground where planted in the previous frame too;
    and the temporal term against the previous frame (added to A and g directly: its Jacobian
    is diagonal)."""
    root_pos, root_rot, q = x
    tk, td, th, cw, prev, sole_prev, cw_prev = frame
    dt = root_pos.dtype
    pos, rot, axw, anc = forward_kinematics(kin, root_pos, root_rot, q)
    nb = pos.shape[0]
    K, D, NS = NUM_KEYPOINTS, NUM_DIRECTIONS, len(SOLES)
    c = lambda a: jnp.asarray(a, dt)  # noqa: E731
    hsel = c(_onehot(kin.hinge_body, nb))
    a_h, c_h = hsel @ axw, hsel @ anc                                           # (19, 3)
    bodies = np.concatenate([kin.key_body, kin.sole_body, kin.dir_body])
    sel = c(_onehot(bodies, nb))
    rot_p = jnp.einsum("pb,bij->pij", sel, rot)                                 # (P, 3, 3)
    off = np.concatenate([kin.key_offset, kin.sole_offset, np.zeros((D, 3), np.float32)])
    p = sel @ pos + jnp.einsum("pij,pj->pi", rot_p, c(off))                     # (P, 3)
    mask = c(np.concatenate([kin.key_mask, kin.sole_mask, kin.dir_mask]))      # (P, 19)
    v = jnp.einsum("dij,dj->di", rot_p[K + NS:], c(kin.dir_local))              # (D, 3)
    # moving points: hinge columns axis x (p - anchor); free directions: axis x v
    lever = jnp.concatenate([p[:K + NS, None] - c_h[None],
                             jnp.broadcast_to(v[:, None], (D, h1.NUM_HINGES, 3))])
    j_h = jnp.cross(a_h[None], lever) * mask[..., None]                          # (P, 19, 3)
    arm = jnp.concatenate([p[:K + NS] - root_pos, v])                            # (P, 3)
    trans = c(np.concatenate([np.ones(K + NS), np.zeros(D)]))[:, None, None] * c(np.eye(3))
    J = jnp.concatenate([trans, -_skew(arm), jnp.moveaxis(j_h, 1, 2)], -1)       # (P, 3, 25)

    wk = c(cfg.w_keypoint)[:, None]
    wd = c(cfg.w_direction)[:, None]
    z = p[K:K + NS, 2]
    w_pen = cfg.w_floor * (z < 0.0).astype(dt)
    w_con = cfg.w_contact * cw
    w_st = cfg.w_stick * cw * cw_prev
    # (row weight (P, 3), residual (P, 3)) for the points; z rows of the soles carry the floor
    # terms (penetration and contact combined: w^2 = w_pen^2 + w_con^2 on the same residual z)
    w_sz = jnp.sqrt(w_pen ** 2 + w_con ** 2)
    w = jnp.concatenate([jnp.broadcast_to(wk, (K, 3)),
                         jnp.stack([w_st, w_st, w_sz], -1),
                         jnp.broadcast_to(wd, (D, 3))])
    r = jnp.concatenate([p[:K] - tk,
                         jnp.concatenate([p[K:K + NS, :2] - sole_prev[:, :2], z[:, None]], -1),
                         v - td])
    Jw = (J * w[..., None]).reshape(-1, NUM_COORDS)
    rw = (r * w).reshape(-1)
    A = Jw.T @ Jw
    g = Jw.T @ rw

    f = root_rot[:, 0]
    jf = (-_skew(f))[:2] * cfg.w_heading                                        # (2, 3)
    rf = (f[:2] - th) * cfg.w_heading
    A = A.at[3:6, 3:6].add(jf.T @ jf)
    g = g.at[3:6].add(jf.T @ rf)

    p_pos, p_rot, p_q = prev
    dr = p_rot.T @ root_rot
    rot_err = p_rot @ (0.5 * jnp.stack([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0],
                                        dr[1, 0] - dr[0, 1]]))      # world frame, small
    ws2 = jnp.concatenate([jnp.full((3,), cfg.smooth_root, dt), jnp.full((3,), cfg.smooth, dt),
                           jnp.full((h1.NUM_HINGES,), cfg.smooth, dt)]) ** 2
    e = jnp.concatenate([root_pos - p_pos, rot_err, q - p_q])
    A = A + jnp.diag(ws2 + cfg.damping)
    g = g + ws2 * e
    return A, g


def _orthonormal(m):
    """The nearest-by-Gram-Schmidt rotation of an almost-rotation m: (3, 3) -> (3, 3)."""
    x = _unit(m[:, 0])
    y = _unit(m[:, 1] - jnp.dot(x, m[:, 1]) * x)
    return jnp.stack([x, y, jnp.cross(x, y)], -1)


def _gn_step(kin, cfg, x, frame):
    A, g = _normal_equations(kin, cfg, x, frame)
    dx = -jnp.linalg.solve(A, g[:, None])[:, 0]
    root_pos, root_rot, q = x
    dq = jnp.clip(dx[6:], -cfg.max_step, cfg.max_step)
    w = jnp.clip(dx[3:6], -cfg.max_step, cfg.max_step)
    new_rot = _orthonormal(_exp_so3(w) @ root_rot)
    q = jnp.clip(q + dq, jnp.asarray(kin.lower, q.dtype), jnp.asarray(kin.upper, q.dtype))
    return root_pos + dx[:3], new_rot, q


def _solve(kin, cfg, x, frame, iters):
    return jax.lax.fori_loop(0, iters, lambda _, xx: _gn_step(kin, cfg, xx, frame), x)


def _sole_points(kin, x):
    """World sole points of pose x. -> (S, 3)."""
    pos, rot, _, _ = forward_kinematics(kin, *x)
    return pos[kin.sole_body] + jnp.einsum("pij,pj->pi", rot[kin.sole_body],
                                           jnp.asarray(kin.sole_offset, pos.dtype))


def contact_weights(tj, toe_floor):
    """How planted each robot sole point's foot part is, from the scaled person: heel points
    follow the ankle, toe points the toe ("foot") joint; 1 within ``CONTACT_HEIGHT`` of its
    planted height (the robot's ankle height; ``toe_floor`` for the toes), 0 from
    ``CONTACT_HEIGHT + CONTACT_RAMP``. tj: (..., 22, 3) targets; toe_floor: () m -> (..., S)."""
    heel = tj[..., [7, 8], 2] - _robot_constants()[1]                # (..., 2) ankle over planted
    toe = tj[..., [10, 11], 2] - toe_floor                           # (..., 2)
    h = jnp.concatenate([heel, toe], -1)[..., SOLE_PART]             # (..., S)
    return jnp.clip((CONTACT_HEIGHT + CONTACT_RAMP - h) / CONTACT_RAMP, 0.0, 1.0)


def frame_targets(tj, yaw, toe_floor):
    """What the solve fits per frame, from the scaled person. tj: (..., 22, 3)
    (:func:`apply_scaling`); yaw: (...) body heading (rad); toe_floor: () m.
    -> (keypoints (..., K, 3), directions (..., D, 3) unit, heading (..., 2) (cos, sin),
    contact weights (..., S))."""
    tk = tj[..., KEYPOINT_JOINTS, :]
    td = _unit(tj[..., DIRECTION_TO, :] - tj[..., DIRECTION_FROM, :])
    th = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], -1)
    return tk, td, th, contact_weights(tj, toe_floor)


class IKState(NamedTuple):
    """What the frame-by-frame solve carries from one frame to the next."""
    pose: tuple           # (root_pos (3,), root_rot (3, 3), hinges (19,)) the last solution
    soles: jax.Array      # (S, 3) its sole points (world)
    contact: jax.Array    # (S,) the contact weights it was solved with


def first_solve(kin: Kinematics, config: RetargetConfig, frame) -> IKState:
    """The first frame from a cold start: the standing pose turned to the heading, the pelvis
    keypoint on its target, ``config.iters_first`` iterations without the temporal and sliding
    terms (no previous frame). frame: one frame of :func:`frame_targets` (K, 3), (D, 3), (2,),
    (S,). -> the state :func:`next_solve` starts from (solve frame 0 again with it)."""
    tk, td, th, cw = frame
    dt = tk.dtype
    cy, sy = th[0], th[1]
    rot0 = jnp.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]], dt)
    q0 = jnp.clip(jnp.zeros(h1.NUM_HINGES, dt), kin.lower, kin.upper)
    pos0 = tk[0] - rot0 @ jnp.asarray(kin.key_offset[0], dt)
    x0 = (pos0, rot0, q0)
    no_prev = jnp.zeros_like(cw)
    cfg0 = dataclasses.replace(config, smooth=0.0, smooth_root=0.0)
    x0 = _solve(kin, cfg0, x0, (tk, td, th, cw, x0, _sole_points(kin, x0), no_prev),
                config.iters_first)
    return IKState(x0, _sole_points(kin, x0), no_prev)


def next_solve(kin: Kinematics, config: RetargetConfig, state: IKState, frame):
    """One frame warm-started from the previous one: ``config.iters`` iterations with the
    temporal term and the planted-sole terms against ``state``. frame: as :func:`first_solve`.
    -> (the next IKState, the pose (root_pos (3,), root_rot (3, 3), hinges (19,)))."""
    x = _solve(kin, config, state.pose, tuple(frame) + tuple(state), config.iters)
    return IKState(x, _sole_points(kin, x), frame[3]), x


def pose_qpos(pose):
    """H1 qpos of solver poses: (root_pos (..., 3), root_rot (..., 3, 3), hinges (..., 19)) ->
    (..., 26) (root position, quaternion (w, x, y, z), hinges)."""
    pos, rot, q = pose
    return jnp.concatenate([pos, quat_from_matrix(rot), q], -1)


class Retargeted(NamedTuple):
    """Output of :func:`retarget` (leading batch axes of a vmap in front)."""
    qpos: jax.Array         # (T, 26) root position, root quaternion (w,x,y,z), 19 hinges
    keypoints: jax.Array    # (T, 13, 3) robot keypoints (world)
    targets: jax.Array      # (T, 13, 3) the scaled human keypoints they were fitted to
    error: jax.Array        # (T, 13) keypoint distances (m)
    scale: jax.Array        # () the person -> robot scale


def retarget(joints, kin: Kinematics | None = None, config: RetargetConfig = RetargetConfig(),
             scale=None, center=None, heading=None) -> Retargeted:
    """Retarget one clip of the 22 project joints onto the H1 (jit/vmap-able; ``kin`` and
    ``config`` are static: bind them with functools.partial before jax.jit / jax.vmap).

    joints: (T, 22, 3) float32, Z up, metres, floor at z = 0 (the project convention).
    kin: robot arrays (default :func:`default_kinematics`).
    scale: () robot/person height scale (default :func:`scale_for` of the clip; with
        ``config.scaling="bones"`` it scales only the toes, the segments take their own ratios).
    center: (2,) ground point the scaling keeps fixed (default the first frame's pelvis xy).
    The floor lift comes from the clip's own ankle heights (:func:`scaling_of`): give clips of a
    second or more; a single frame has its ankles put at the robot's standing ankle height.
    heading: (T,) body heading yaw (rad; default ``skeleton.heading_yaw(joints)``).
    Returns :class:`Retargeted`; hinges always inside the joint ranges.
    """
    kin = default_kinematics() if kin is None else kin
    j = jnp.asarray(joints, jnp.float32)
    dt = j.dtype
    s = scale_for(j) if scale is None else jnp.asarray(scale, dt)
    c = j[0, 0, :2] if center is None else jnp.asarray(center, dt)
    yaw = S.heading_yaw(j) if heading is None else jnp.asarray(heading, dt)
    sc = scaling_of(j, s, c, kin, config.scaling)
    frames = frame_targets(apply_scaling(j, sc), yaw, sc.toe_floor)     # each (T, ...)
    init = first_solve(kin, config, tuple(f[0] for f in frames))
    _, pose = jax.lax.scan(functools.partial(next_solve, kin, config), init, frames)
    qpos = pose_qpos(pose)
    kp = keypoints_from_qpos(kin, qpos)
    err = jnp.linalg.norm(kp - frames[0], axis=-1)
    return Retargeted(qpos, kp, frames[0], err, s)


def retarget_fn(kin: Kinematics | None = None, config: RetargetConfig = RetargetConfig(),
                batched: bool = False):
    """``jax.jit`` of :func:`retarget` for ``kin``/``config``, taking ``joints`` (T, 22, 3) or,
    with ``batched``, (B, T, 22, 3) (jit of vmap; optional ``scale`` (B,), ``center`` (B, 2),
    ``heading`` (B, T) keyword arguments are then batched too)."""
    kin = default_kinematics() if kin is None else kin
    f = functools.partial(retarget, kin=kin, config=config)
    if batched:
        def fb(joints, scale=None, center=None, heading=None):
            axes = tuple(None if a is None else 0 for a in (scale, center, heading))
            return jax.vmap(lambda jj, s, c, h: f(jj, scale=s, center=c, heading=h),
                            in_axes=(0,) + axes)(joints, scale, center, heading)
        return jax.jit(fb)
    return jax.jit(f)


# --------------------------------------------------------------------------------------------
# Online: a stream retargeted frame by frame (the live server's robot)
class OnlineRetarget(NamedTuple):
    """State of a stream retargeted frame by frame (:func:`online_start`, :func:`online_step`):
    the scaling fixed at the start and the last frame's solution."""
    scaling: Scaling
    ik: IKState


def online_scaling(start: Scaling, joints, kin: Kinematics | None = None,
                   scaling: str = "bones") -> Scaling:
    """A live frame's scaling: the person's proportions measured on this frame (the segment
    ratios of :func:`scaling_of` on its own bone lengths, and the pelvis height by its own
    leg-length ratio), the scene fixed at the start (``start``'s centre, horizontal factor,
    lift and toe floor). A stream's reactor need not keep one size (a planner's drifts by
    10-20 % over seconds); measured per frame, the targets keep the robot's proportions and
    its pelvis height, while the scene (and the actor scaled with it) does not move.
    joints: (22, 3) -> :class:`Scaling`."""
    j = jnp.asarray(joints)[None]
    own = scaling_of(j, scale_for(j), start.center, kin, scaling)
    return own._replace(root=start.root.at[2].set(own.root[2]), lift=start.lift,
                        toe_floor=start.toe_floor)


def online_start(joints, kin: Kinematics | None = None,
                 config: RetargetConfig = RetargetConfig(),
                 scaling: Scaling | None = None) -> OnlineRetarget:
    """Start retargeting a stream at its first frame (jit-able; ``kin``/``config`` static).

    joints: (22, 3) the first frame (Z up, metres, floor at z = 0); scaling: the stream's
    :class:`Scaling` (default :func:`scaling_of` this one frame: the height scale
    :func:`scale_for` of it, the centre its pelvis ground point, the segment ratios its bone
    lengths and the lift its ankles, so give a standing frame). The first solve is
    :func:`first_solve`'s; feed the same frame to :func:`online_step` next, as :func:`retarget`
    does: with a clip's own scaling and ``adapt=False`` the steps reproduce :func:`retarget`.
    """
    kin = default_kinematics() if kin is None else kin
    j = jnp.asarray(joints, jnp.float32)[None]                               # (1, 22, 3)
    if scaling is None:
        scaling = scaling_of(j, scale_for(j), j[0, 0, :2], kin, config.scaling)
    frame = frame_targets(apply_scaling(j, scaling), S.heading_yaw(j), scaling.toe_floor)
    return OnlineRetarget(scaling, first_solve(kin, config, tuple(f[0] for f in frame)))


def online_step(state: OnlineRetarget, joints, kin: Kinematics | None = None,
                config: RetargetConfig = RetargetConfig(), adapt: bool = True):
    """One frame of the stream (jit-able; ``kin``/``config``/``adapt`` static): scaled with
    :func:`online_scaling` of ``state.scaling`` (``adapt``) or with ``state.scaling`` itself,
    solved by :func:`next_solve` (``config.iters`` Gauss-Newton iterations warm-started from the
    previous frame's solution). joints: (22, 3).
    -> (state, qpos (26,), targets (K, 3) the scaled keypoints fitted)."""
    kin = default_kinematics() if kin is None else kin
    j = jnp.asarray(joints, jnp.float32)
    sc = online_scaling(state.scaling, j, kin, config.scaling) if adapt else state.scaling
    frame = tuple(f[0] for f in frame_targets(apply_scaling(j[None], sc),
                                               S.heading_yaw(j[None]), sc.toe_floor))
    ik, pose = next_solve(kin, config, state.ik, frame)
    return OnlineRetarget(state.scaling, ik), pose_qpos(pose), frame[0]


# --------------------------------------------------------------------------------------------
# Host-side checks and metrics
def check_joints(joints, name: str = "motion") -> np.ndarray:
    """Validate a clip before retargeting. joints: (T, 22, 3) -> the same as float32.

    Raises MotionFormatError naming ``name`` for a wrong shape, NaN/inf frames (listing the
    first ones: fill short gaps with humanx_jax.data.ops.fill_nan_gaps first), or a person
    height outside 0.5-2.5 m (a unit or joint-order error)."""
    j = np.asarray(joints, np.float32)
    if j.ndim != 3 or j.shape[1:] != (S.NUM_JOINTS, 3) or len(j) < 1:
        raise MotionFormatError(f"{name}: cannot retarget: joints must be (T, 22, 3) with T >= 1,"
                                f" got {j.shape}")
    bad = np.where(~np.isfinite(j).all(axis=(1, 2)))[0]
    if len(bad):
        raise MotionFormatError(
            f"{name}: cannot retarget: {len(bad)} frame(s) with NaN/inf joints (first: "
            f"{bad[:5].tolist()}); fill short gaps with humanx_jax.data.ops.fill_nan_gaps")
    hgt = float(S.standing_height(j))
    if not 0.5 <= hgt <= 2.5:
        raise MotionFormatError(f"{name}: cannot retarget: the person's height from its bone "
                                f"lengths is {hgt:.2f} m (expected 0.5-2.5 m; metres? joint "
                                f"order?)")
    return j


def limit_violations(kin: Kinematics, qpos, tol: float = 1e-5) -> int:
    """Number of hinge values outside the joint ranges by more than ``tol`` rad.
    qpos: (..., 26)."""
    q = np.asarray(qpos)[..., 7:]
    return int(np.sum((q < kin.lower - tol) | (q > kin.upper + tol)))


def foot_metrics(model: mujoco.MjModel, qpos, fps: float = 30.0,
                 contact_height: float = 0.03) -> dict:
    """Foot height and skating of a retargeted clip, by MuJoCo's own kinematics.

    qpos: (T, 26) H1 poses (host arrays). Per frame and foot, the lowest point of its three
    capsules. Returns ``min_foot_z`` (m, lowest over the clip: < 0 is floor penetration),
    ``mean_low_foot_z`` (m, mean over frames of the lower foot's height), ``skate`` (m/s, mean
    ground speed of a foot while its lowest point is below ``contact_height``; 0 if never)."""
    q = np.asarray(qpos, np.float64)
    d = mujoco.MjData(model)
    gids = [[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_foot{k}")
             for k in (1, 2, 3)] for s in ("left", "right")]
    z = np.zeros((len(q), 2))
    xy = np.zeros((len(q), 2, 2))
    for t in range(len(q)):
        d.qpos[:] = 0.0
        d.qpos[:h1.NQ] = q[t]
        mujoco.mj_kinematics(model, d)
        for f, gs in enumerate(gids):
            lows = []
            for g in gs:
                half, r = model.geom_size[g, 1], model.geom_size[g, 0]
                ax = d.geom_xmat[g].reshape(3, 3)[:, 2]
                lows.append(d.geom_xpos[g, 2] - abs(ax[2]) * half - r)
            z[t, f] = min(lows)
            xy[t, f] = d.geom_xpos[gs, :2].mean(0)
    if len(q) > 1:
        speed = np.linalg.norm(np.diff(xy, axis=0), axis=-1) * fps          # (T-1, 2)
        low = (z[1:] < contact_height) & (z[:-1] < contact_height)
        skate = float(speed[low].mean()) if low.any() else 0.0
    else:
        skate = 0.0
    return {"min_foot_z": float(z.min()), "mean_low_foot_z": float(z.min(1).mean()),
            "skate": skate}


# --------------------------------------------------------------------------------------------
# The reference solver (mink; a dev dependency)
def mink_retarget(target_keypoints, iters: int = 3, first_iters: int = 30,
                  posture_cost: float = 1e-3, damping: float = 1e-3):
    """The same keypoint targets solved by mink's differential IK, for comparison.

    One mink ``FrameTask`` per keypoint (a site of :func:`keypoint_model`; position cost 1,
    orientation 0), a small ``PostureTask`` toward the first frame's solution, mink's
    ``ConfigurationLimit``, the daqp QP solver (the posture target is the standing start
    pose during the first frame); ``iters`` ``solve_ik`` + integrate steps per
    frame (``first_iters`` on the first), warm-started from the previous frame. No directions,
    heading, floor or temporal terms (mink has no tasks for them off the shelf).
    target_keypoints: (T, 13, 3) host array (``Retargeted.targets``).
    -> (qpos (T, 26) float64, frames per second of the loop). Raises ImportError without mink.
    """
    import time

    try:
        import mink
    except ImportError as e:
        raise ImportError("envs/retarget.py: mink_retarget needs mink (pip install mink, in "
                          "the dev extra)") from e
    tk = np.asarray(target_keypoints, np.float64)
    model = keypoint_model()
    kin = default_kinematics()
    cfg = mink.Configuration(model)
    tasks = [mink.FrameTask(f"kp_{n}", "site", position_cost=1.0, orientation_cost=0.0)
             for n in KEYPOINT_NAMES]
    posture = mink.PostureTask(model, cost=posture_cost)
    limits = [mink.ConfigurationLimit(model)]
    q = np.zeros(model.nq)
    q[3] = 1.0
    q[:3] = tk[0, 0] - np.asarray(kin.key_offset[0], np.float64)
    cfg.update(q)
    posture.set_target_from_configuration(cfg)
    out = np.zeros((len(tk), model.nq))
    t0 = time.perf_counter()
    for t in range(len(tk)):
        for task, p in zip(tasks, tk[t]):
            task.set_target(mink.SE3.from_translation(p))
        for _ in range(iters if t else first_iters):
            v = mink.solve_ik(cfg, tasks + [posture], 1.0, "daqp", damping=damping,
                              limits=limits)
            cfg.integrate_inplace(v, 1.0)
        if t == 0:
            posture.set_target_from_configuration(cfg)
        out[t] = cfg.q
    return out, len(tk) / (time.perf_counter() - t0)

"""The SMPL-like MJX humanoid, built in code with ``mujoco.MjSpec`` from the project skeleton.

Bodies: the 22 project joints (humanx_jax/skeleton.py, HumanML3D order) plus two hands welded to
the wrists -- 24 bodies. Every body frame sits at its skeleton joint and, at ``qpos0``, is
aligned with the world (the skeleton's rest pose is a T-pose with identity local rotations), so
a project joint's local rotation maps straight onto its body's three hinges.

- Root: a free joint at the pelvis. Every other project joint: three hinges about the body's
  x, y, z axes (x forward, y left, z up in the rest pose); 21 x 3 = 63 hinges, unlimited by
  default (``JOINT_LIMITS``; anatomical ranges in ``JOINT_RANGES``).
- Actuators: one position actuator per hinge (63), PD gains in the PHC range (legs 800/80,
  torso 1000/100, collars/arms/neck/head 500/50, wrists 300/30 at scale 1), in qpos order, so
  ``ctrl`` = target hinge angles = ``qpos[7:]`` of the target pose.
- Geoms: capsules for the limbs and trunk, boxes for feet, toes and hands; explicit masses
  (anthropometric fractions of ``TOTAL_MASS`` = 70 kg at scale 1, times ``scale**3``).
- Contacts: only explicit ``<pair>``s of the floor plane with the foot boxes, toe boxes, shins,
  hands and pelvis. Every geom has contype = conaffinity = 0 (no self-collision, no broadphase).
- Physics 120 Hz (``TIMESTEP`` 1/120, integrator ``implicitfast``); control 30 Hz
  (``SUBSTEPS`` = 4 physics steps per ``CONTROL_DT``).
- ``with_actor=True`` adds the actor as 22 mocap bodies (``actor_<joint>``) with capsules that
  never collide (contype = conaffinity = 0, ``ACTOR_GEOM_GROUP``): for viewing and for
  measuring interpenetration, never physics.

Floor convention (the project's motions, HumanML3D style): a planted toe ("foot", joints 10/11)
joint is on z = 0 and the ankle is ``SOLE_BELOW_ANKLE`` (5.6 cm x scale) above the floor. The
sole of the foot boxes is therefore at the height of the toe joint. skeleton.REST_POSITIONS has
the toe joints at z = ``REST_FOOT_Z`` (2.4 cm), so the model's standing rest pose is
REST_POSITIONS * scale shifted down by ``REST_FOOT_Z * scale``: the pelvis at
``standing_root_height(scale)`` = (0.947 - 0.024) * scale with the soles on z = 0. This is
the same pelvis height data.synth uses for a standing reactor.

Pose <-> qpos: a body's hinges x, y, z compose to the local rotation q_x * q_y * q_z (intrinsic
XYZ Euler); :func:`qpos_from_pose`, :func:`pose_from_qpos` and :func:`hinge_targets` convert
project poses (skeleton.forward_kinematics conventions) to qpos / actuator targets, and MuJoCo's
kinematics of that qpos equals skeleton.forward_kinematics (tested).

Solver settings (``SOLVER_ITERATIONS`` / ``SOLVER_LS_ITERATIONS``) were chosen by timing
``jax.jit(jax.vmap(mjx.step))`` on the 2-core CPU (see the module constants' comment).
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np

from humanx_jax import rotations as R
from humanx_jax import skeleton as S

# --------------------------------------------------------------------------------------------
# Timing
TIMESTEP = 1.0 / 120.0          # physics step (s)
SUBSTEPS = 4                    # physics steps per control step
CONTROL_DT = TIMESTEP * SUBSTEPS  # 1/30 s: the project's frame rate

# Solver: Newton with few iterations, chosen by measurement. jit(vmap(mjx.step)), 16 envs standing
# on their feet, on the shared 2-core CPU (load ~5, so absolute numbers are inflated; compare
# rows only), ms per batched physics step after 60 settling steps / pelvis height after 160:
#   Newton 100/50 (MuJoCo default)  16.6 ms  (1035 us/env-step)  stands (0.921 m)
#   Newton   3/5  (chosen)          13.5 ms  ( 842 us/env-step)  stands (0.921 m)
#   Newton   1/4                    10.4 ms  ( 647 us/env-step)  FALLS  (0.206 m)
#   CG       3/5                    14.3 ms  ( 893 us/env-step)  stands (0.929 m)
# Newton's early exit on convergence makes the default only ~25 % slower here; 3/5 is the
# cheapest tried setting that keeps the standing test (2 s, pelvis within 5 cm) up.
SOLVER = mujoco.mjtSolver.mjSOL_NEWTON
SOLVER_ITERATIONS = 3
SOLVER_LS_ITERATIONS = 5

# --------------------------------------------------------------------------------------------
# Geometry / floor convention
REST_FOOT_Z = float(S.REST_POSITIONS[10, 2])                  # 0.024: toe joint height in REST
SOLE_BELOW_ANKLE = float(S.REST_POSITIONS[7, 2] - S.REST_POSITIONS[10, 2])  # 0.056 (x scale)
TOTAL_MASS = 70.0               # kg at scale 1 (scales with scale**3)

NUM_BODIES = 24                 # 22 joints + 2 hands (world and actor bodies not counted)
HAND_NAMES = ("L_hand", "R_hand")
HAND_PARENT = (20, 21)          # the wrists
HAND_OFFSET = 0.09              # hand centre beyond the wrist along the forearm (m x scale)
AXES = ("x", "y", "z")
ACTOR_GEOM_GROUP = 2            # the floor is group 0, the humanoid group 1
HUMANOID_GEOM_GROUP = 1

# Fraction of the total mass carried by each project joint's body (Winter-style segment
# fractions: thigh 10 %, shank 4.65 %, foot 1.45 % (heel box + toes), trunk 49.7 %, head+neck
# 8.1 %, upper arm 2.8 %, forearm 1.6 %, hand 0.6 % (wrist + hand)); sums to 1 with the hands.
_MASS_FRACTION = np.array([
    0.142,          # pelvis
    0.100, 0.100,   # hips (thighs)
    0.070,          # spine1
    0.0465, 0.0465,  # knees (shanks)
    0.069,          # spine2
    0.012, 0.012,   # ankles (heel-to-toe box)
    0.180,          # spine3 (chest)
    0.0025, 0.0025,  # toes
    0.016,          # neck
    0.018, 0.018,   # collars
    0.065,          # head
    0.028, 0.028,   # shoulders (upper arms)
    0.016, 0.016,   # elbows (forearms)
    0.001, 0.001,   # wrists
])
_HAND_MASS_FRACTION = 0.005
assert abs(_MASS_FRACTION.sum() + 2 * _HAND_MASS_FRACTION - 1.0) < 1e-9

# PD gains (kp, kv) per project joint at scale 1; they scale with scale**4 (gravity torques
# m g L scale as scale**4, so the sag under gravity does not depend on the scale).
_LEG, _TORSO, _ARM, _WRIST = (800.0, 80.0), (1000.0, 100.0), (500.0, 50.0), (300.0, 30.0)
PD_GAINS = np.array([
    (0.0, 0.0),     # pelvis (free joint, not actuated)
    _LEG, _LEG, _TORSO, _LEG, _LEG, _TORSO, _LEG, _LEG, _TORSO, _LEG, _LEG,
    _ARM, _ARM, _ARM, _ARM, _ARM, _ARM, _ARM, _ARM, _WRIST, _WRIST,
])
# kv / kp of every joint (s): the lead of pd_targets' velocity feed-forward, and its clip (rad)
PD_LEAD = 0.1
PD_LEAD_MAX = 0.5
ARMATURE = 0.02                 # kg m^2 at scale 1 (x scale**5), every hinge

_D = np.deg2rad
# Hinge ranges (radians) of the LEFT side and the midline joints, per axis (x, y, z).
# Signs in the rest frame (x forward, y left, z up): hip flexion (thigh forward) is -y, knee
# flexion (shin back) is +y, trunk/neck flexion (lean forward) is +y, left elbow flexion
# (forearm forward) is -z. Right-side ranges are the mirror images (x and z negated).
_RANGES_LEFT = {
    "pelvis": None,
    "L_hip": ((-60, 90), (-140, 45), (-60, 60)),
    "spine1": ((-45, 45), (-30, 60), (-45, 45)),
    "L_knee": ((-10, 10), (-5, 150), (-20, 20)),
    "spine2": ((-30, 30), (-30, 45), (-30, 30)),
    "L_ankle": ((-40, 40), (-50, 50), (-40, 40)),
    "spine3": ((-30, 30), (-30, 45), (-30, 30)),
    "L_foot": ((-15, 15), (-60, 45), (-15, 15)),
    "neck": ((-45, 45), (-45, 60), (-60, 60)),
    "L_collar": ((-30, 30), (-30, 30), (-30, 30)),
    "head": ((-45, 45), (-45, 60), (-60, 60)),
    "L_shoulder": ((-180, 90), (-180, 180), (-120, 120)),
    "L_elbow": ((-30, 30), (-120, 120), (-160, 10)),
    "L_wrist": ((-80, 80), (-60, 60), (-80, 80)),
}


def _joint_ranges() -> np.ndarray:
    """-> (22, 3, 2) hinge ranges in radians (row 0, the free root, is zeros)."""
    out = np.zeros((S.NUM_JOINTS, 3, 2))
    for j, name in enumerate(S.JOINT_NAMES):
        if j == 0:
            continue
        if name in _RANGES_LEFT:
            out[j] = _D(np.array(_RANGES_LEFT[name], float))
        else:
            left = _D(np.array(_RANGES_LEFT[S.JOINT_NAMES[S.MIRROR[j]]], float))
            out[j] = left
            for ax in (0, 2):  # reflection across the x-z plane flips x- and z-rotations
                out[j, ax] = -left[ax, ::-1]
    return out


JOINT_RANGES = _joint_ranges()

# Joint limits are off by default. The references are poses of the project skeleton made by
# inverse kinematics from joint positions, which puts swing and twist where the bone directions
# allow, not where anatomy would: on the CMU held-out library 95 % of the frames have at least
# one hinge outside JOINT_RANGES (spine2 y in 53 % of the frames, knee x 36-43 %, up to 91 deg
# against +-10), so a limited model cannot reach them and PD-only tracking drifts by > 10 cm
# within 8 frames. The tracker's actions are residuals of at most ``action_scale`` around the
# reference's own targets, so the policy cannot drive a joint far outside the reference's pose
# anyway; dropping the 63 limit constraints also makes each physics step cheaper.
JOINT_LIMITS = False


# --------------------------------------------------------------------------------------------
# Index maps. MuJoCo numbers bodies in depth-first order of the kinematic tree (children in the
# order they were added), so these are computed from the same tree build_spec walks.
def _children() -> list[list[int]]:
    ch = [[] for _ in range(S.NUM_JOINTS + 2)]
    for j in range(1, S.NUM_JOINTS):
        ch[S.PARENTS[j]].append(j)
    for h, p in enumerate(HAND_PARENT):
        ch[p].append(S.NUM_JOINTS + h)
    return ch


_CHILDREN = _children()


def _dfs_order() -> list[int]:
    order, stack = [], [0]
    while stack:
        n = stack.pop()
        order.append(n)
        stack.extend(reversed(_CHILDREN[n]))
    return order


# Node ids: 0..21 project joints, 22/23 the hands. Model body id = 1 + DFS rank (0 is world).
_ORDER = _dfs_order()
BODY_NAMES: tuple[str, ...] = tuple(
    (S.JOINT_NAMES + HAND_NAMES)[n] for n in _ORDER)          # model order, bodies 1..24
BODY_OF_JOINT = np.array([1 + _ORDER.index(j) for j in range(S.NUM_JOINTS)], np.int32)  # (22,)
HAND_BODIES = np.array([1 + _ORDER.index(S.NUM_JOINTS + h) for h in range(2)], np.int32)  # (2,)
# Hinged project joints in model (qpos) order; each has three hinges x, y, z.
HINGED_JOINTS: tuple[int, ...] = tuple(n for n in _ORDER if 0 < n < S.NUM_JOINTS)
NUM_HINGES = 3 * len(HINGED_JOINTS)                           # 63
NUM_ACTUATORS = NUM_HINGES
# (22, 3) qpos / qvel / actuator index of hinge (joint, axis); row 0 (free root) is -1.
ACTUATOR_OF_JOINT = np.full((S.NUM_JOINTS, 3), -1, np.int32)
for _k, _j in enumerate(HINGED_JOINTS):
    ACTUATOR_OF_JOINT[_j] = 3 * _k + np.arange(3)
QPOS_OF_JOINT = np.where(ACTUATOR_OF_JOINT >= 0, ACTUATOR_OF_JOINT + 7, -1).astype(np.int32)
DOF_OF_JOINT = np.where(ACTUATOR_OF_JOINT >= 0, ACTUATOR_OF_JOINT + 6, -1).astype(np.int32)
# Per actuator: the project joint and axis it drives. (63,)
ACTUATOR_JOINT = np.repeat(np.array(HINGED_JOINTS, np.int32), 3)
ACTUATOR_AXIS = np.tile(np.arange(3, dtype=np.int32), len(HINGED_JOINTS))
# Geoms in contact pairs with the floor (names).
CONTACT_GEOMS: tuple[str, ...] = ("L_ankle_geom", "L_foot_geom", "R_ankle_geom", "R_foot_geom",
                                  "L_knee_geom", "R_knee_geom", "L_hand_geom", "R_hand_geom",
                                  "pelvis_geom")
FLOOR_GEOM = "floor"


def standing_root_height(scale: float = 1.0) -> float:
    """Pelvis height (m) of the rest pose standing with its soles on z = 0."""
    return float((S.REST_POSITIONS[0, 2] - REST_FOOT_Z) * scale)


def rest_joint_positions(scale: float = 1.0) -> np.ndarray:
    """World positions of the 22 joints of the model standing in the rest pose. -> (22, 3).

    = skeleton.REST_POSITIONS * scale with the toe joints (the soles) moved to z = 0.
    """
    p = S.REST_POSITIONS.astype(np.float64) * scale
    p[:, 2] -= REST_FOOT_Z * scale
    return p


# --------------------------------------------------------------------------------------------
def _capsule(body, name, a, b, radius, mass, group=HUMANOID_GEOM_GROUP, rgba=None):
    g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=np.concatenate([a, b]).tolist(), size=[radius, 0.0, 0.0],
                      contype=0, conaffinity=0, group=group)
    if mass is not None:
        g.mass = mass
    if rgba is not None:
        g.rgba = rgba
    return g


def _box(body, name, center, half, mass):
    return body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(center),
                         size=list(half), mass=mass, contype=0, conaffinity=0,
                         group=HUMANOID_GEOM_GROUP)


def _foot_box(j: int, scale: float, off: np.ndarray):
    """(center (3,), half sizes (3,)) in body j's frame of the box geom of an ankle or toe
    ("foot") body. off: (22, 3) scaled rest offsets."""
    s = scale
    if S.JOINT_NAMES[j].endswith("_ankle"):
        # Heel-to-toe-joint box; its bottom face (the sole) is SOLE_BELOW_ANKLE below the ankle.
        toe = off[S.PARENTS.index(j)]                      # ankle -> toe joint
        heel_x, h = -0.06 * s, 0.05 * s
        bottom = -SOLE_BELOW_ANKLE * s
        return (np.array([(heel_x + toe[0]) / 2, toe[1] / 2, bottom + h / 2]),
                np.array([(toe[0] - heel_x) / 2, 0.045 * s, h / 2]))
    # Toe box in front of the toe joint, sole at the toe joint's height (z = 0 planted).
    h = 0.02 * s
    return np.array([0.025 * s, 0.0, h / 2]), np.array([0.025 * s, 0.045 * s, h / 2])


FOOT_JOINTS = (7, 8, 10, 11)    # ankles and toes: the bodies with foot boxes


def sole_points(scale: float = 1.0) -> np.ndarray:
    """The four bottom corners of each foot box, in its body's frame, for FOOT_JOINTS.
    -> (4 bodies, 4 corners, 3) float32 (m)."""
    off = S.rest_offsets(scale)
    out = []
    for j in FOOT_JOINTS:
        c, h = _foot_box(j, scale, np.asarray(off))
        out.append([c + h * np.array([sx, sy, -1.0]) for sx in (-1, 1) for sy in (-1, 1)])
    return np.asarray(out, np.float32)


def _body_geoms(body, j: int, scale: float, off: np.ndarray) -> None:
    """Adds the geom(s) of project joint j's body. off: (22, 3) scaled rest offsets."""
    s = scale
    m = _MASS_FRACTION[j] * TOTAL_MASS * s ** 3
    name = S.JOINT_NAMES[j]
    gname = f"{name}_geom"
    if name == "pelvis":
        _capsule(body, gname, s * np.array([-0.01, -0.07, -0.04]),
                 s * np.array([-0.01, 0.07, -0.04]), 0.09 * s, m)
    elif name.endswith("_hip"):
        _capsule(body, gname, np.zeros(3), off[S.PARENTS.index(j)] * 0.92, 0.065 * s, m)
    elif name.endswith("_knee"):
        _capsule(body, gname, np.zeros(3), off[S.PARENTS.index(j)] * 0.92, 0.048 * s, m)
    elif name.endswith("_ankle") or name.endswith("_foot"):
        center, half = _foot_box(j, scale, off)
        _box(body, gname, center, half, m)
    elif name in ("spine1", "spine2"):
        z = 0.5 * off[S.PARENTS.index(j)][2]
        _capsule(body, gname, np.array([-0.02 * s, -0.07 * s, z]),
                 np.array([-0.02 * s, 0.07 * s, z]), 0.085 * s, m)
    elif name == "spine3":
        _capsule(body, gname, s * np.array([-0.03, -0.09, 0.09]),
                 s * np.array([-0.03, 0.09, 0.09]), 0.1 * s, m)
    elif name == "neck":
        _capsule(body, gname, np.zeros(3), off[15] * 0.8, 0.05 * s, m)
    elif name == "head":
        body.add_geom(name=gname, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                      pos=(s * np.array([0.02, 0.0, 0.06])).tolist(), size=[0.1 * s, 0, 0],
                      mass=m, contype=0, conaffinity=0, group=HUMANOID_GEOM_GROUP)
    elif name.endswith("_collar"):
        _capsule(body, gname, np.zeros(3), off[S.PARENTS.index(j)] * 0.8, 0.045 * s, m)
    elif name.endswith("_shoulder"):
        _capsule(body, gname, np.zeros(3), off[S.PARENTS.index(j)] * 0.9, 0.045 * s, m)
    elif name.endswith("_elbow"):
        _capsule(body, gname, np.zeros(3), off[S.PARENTS.index(j)] * 0.9, 0.036 * s, m)
    elif name.endswith("_wrist"):
        d = off[j] / np.linalg.norm(off[j])               # forearm direction
        _capsule(body, gname, np.zeros(3), d * 0.03 * s, 0.03 * s, m)
    else:  # pragma: no cover - every joint is handled above
        raise ValueError(f"envs/humanoid.py: no geometry for joint {j} ({name})")


def _add_actor(spec: mujoco.MjSpec, scale: float, off: np.ndarray) -> None:
    """22 mocap bodies ``actor_<joint>``, each a non-colliding capsule along its rest bone to its
    first child (set mocap_pos = joint position, mocap_quat = global rotation (w,x,y,z))."""
    rest = rest_joint_positions(scale)
    for j, name in enumerate(S.JOINT_NAMES):
        b = spec.worldbody.add_body(name=f"actor_{name}", pos=rest[j].tolist(), mocap=True)
        kids = _CHILDREN[j][:1] if j not in HAND_PARENT else []
        tip = off[kids[0]] if kids and kids[0] < S.NUM_JOINTS else np.array([0, 0, 0.0])
        if name in ("L_wrist", "R_wrist"):
            tip = off[j] / np.linalg.norm(off[j]) * HAND_OFFSET * scale
        if name == "head":
            tip = np.array([0.0, 0.0, 0.1 * scale])
        if name == "pelvis":
            tip = np.array([0.0, 0.0, 0.0])
        _capsule(b, f"actor_{name}_geom", np.zeros(3), tip + 1e-4 * scale,
                 (0.09 if name == "pelvis" else 0.04) * scale, None, group=ACTOR_GEOM_GROUP,
                 rgba=[0.9, 0.4, 0.3, 0.6])


def build_spec(scale: float = 1.0, with_actor: bool = False,
               joint_limits: bool = JOINT_LIMITS) -> mujoco.MjSpec:
    """The humanoid (and floor, and optionally the actor's mocap bodies) as an MjSpec.

    scale: body scale (1 = skeleton.REST_POSITIONS, ~1.68 m tall, 70 kg); lengths scale with
    ``scale``, masses with ``scale**3``, PD gains with ``scale**4``.
    with_actor: add 22 non-colliding mocap bodies ``actor_<joint>`` (viewing/interpenetration).
    joint_limits: limit the hinges and clip the actuator targets to ``JOINT_RANGES`` (default
        ``JOINT_LIMITS``, off: see its comment).
    """
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"envs/humanoid.py: scale must be a positive number, got {scale}")
    off = S.rest_offsets(scale).astype(np.float64)
    spec = mujoco.MjSpec()
    spec.modelname = "humanx_humanoid"
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.solver = SOLVER
    spec.option.iterations = SOLVER_ITERATIONS
    spec.option.ls_iterations = SOLVER_LS_ITERATIONS

    spec.worldbody.add_geom(name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE,
                            size=[0.0, 0.0, 0.05], contype=0, conaffinity=0, group=0,
                            rgba=[0.8, 0.8, 0.8, 1.0])
    spec.worldbody.add_light(pos=[0, 0, 4.0], dir=[0, 0, -1.0])

    bodies = {}
    rest = rest_joint_positions(scale)
    kp_scale = scale ** 4
    for n in range(S.NUM_JOINTS + 2):  # parents come first (PARENTS[j] < j)
        if n == 0:
            b = spec.worldbody.add_body(name="pelvis", pos=rest[0].tolist())
            b.add_freejoint(name="root")
        elif n < S.NUM_JOINTS:
            b = bodies[S.PARENTS[n]].add_body(name=S.JOINT_NAMES[n], pos=off[n].tolist())
            for a in range(3):
                axis = np.eye(3)[a]
                lim = mujoco.mjtLimited.mjLIMITED_TRUE if joint_limits else \
                    mujoco.mjtLimited.mjLIMITED_FALSE
                b.add_joint(name=f"{S.JOINT_NAMES[n]}_{AXES[a]}", type=mujoco.mjtJoint.mjJNT_HINGE,
                            axis=axis.tolist(), range=JOINT_RANGES[n, a].tolist(),
                            limited=lim, armature=ARMATURE * scale ** 5)
        else:
            h = n - S.NUM_JOINTS
            w = HAND_PARENT[h]
            d = off[w] / np.linalg.norm(off[w])
            b = bodies[w].add_body(name=HAND_NAMES[h], pos=(d * HAND_OFFSET * scale).tolist())
            _box(b, f"{HAND_NAMES[h]}_geom", [0.0, 0.0, 0.0],
                 [0.045 * scale, 0.06 * scale, 0.018 * scale],
                 _HAND_MASS_FRACTION * TOTAL_MASS * scale ** 3)
        if n < S.NUM_JOINTS:
            _body_geoms(b, n, scale, off)
        bodies[n] = b

    for j in HINGED_JOINTS:  # actuators in qpos order
        kp, kv = PD_GAINS[j] * kp_scale
        for a in range(3):
            jn = f"{S.JOINT_NAMES[j]}_{AXES[a]}"
            act = spec.add_actuator(name=jn, target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=float(kp), kv=float(kv))
            if joint_limits:
                act.ctrlrange = JOINT_RANGES[j, a].tolist()
                act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            else:
                act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    for g in CONTACT_GEOMS:
        spec.add_pair(name=f"floor_{g}", geomname1=FLOOR_GEOM, geomname2=g, condim=3,
                      friction=[1.0, 1.0, 0.005, 0.0001, 0.0001])

    if with_actor:
        _add_actor(spec, scale, off)
    return spec


def build_model(scale: float = 1.0, with_actor: bool = False,
                joint_limits: bool = JOINT_LIMITS) -> mujoco.MjModel:
    """Compiled :func:`build_spec`. -> mujoco.MjModel (use ``mjx.put_model`` for MJX)."""
    return build_spec(scale, with_actor, joint_limits).compile()


def default_qpos(model: mujoco.MjModel) -> np.ndarray:
    """The rest pose standing on the floor: pelvis at standing_root_height, identity rotation,
    every hinge 0. -> (nq,) float64 (= model.qpos0; the mocap actor has no qpos)."""
    q = np.zeros(model.nq)
    q[:3] = model.body_pos[BODY_OF_JOINT[0]]
    q[3] = 1.0
    return q


def joint_positions(data) -> "np.ndarray":
    """World positions of the 22 project joints (body origins).

    data: mujoco.MjData or mjx.Data, possibly batched (xpos (..., nbody, 3)).
    -> (..., 22, 3), same array type as data.xpos.
    """
    return data.xpos[..., BODY_OF_JOINT, :]


def actor_body_ids(model: mujoco.MjModel) -> np.ndarray:
    """Model body ids of the 22 actor mocap bodies (joint order). -> (22,) int."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"actor_{n}") for n in S.JOINT_NAMES]
    if min(ids) < 0:
        raise ValueError("envs/humanoid.py: model has no actor bodies (build with with_actor=True)")
    return np.array(ids, np.int32)


def actor_mocap_ids(model: mujoco.MjModel) -> np.ndarray:
    """Rows of data.mocap_pos / mocap_quat of the 22 actor joints (joint order). -> (22,) int."""
    return model.body_mocapid[actor_body_ids(model)].astype(np.int32)


# --------------------------------------------------------------------------------------------
# Project pose <-> qpos. A body's three hinges (x, then y, then z, each about the axis as moved
# by the previous hinges) compose to the local rotation q = q_x(a) * q_y(b) * q_z(c): intrinsic
# XYZ Euler angles of the project's local joint rotation (rest-pose frame, skeleton.py).
def hinge_angles_to_quats(angles):
    """Local joint rotations of hinge angles. angles: (..., 3) radians (x, y, z) -> (..., 4)."""
    a = jnp.asarray(angles)
    half = 0.5 * a
    c, s = jnp.cos(half), jnp.sin(half)
    z = jnp.zeros_like(c[..., 0])
    qx = jnp.stack([c[..., 0], s[..., 0], z, z], -1)
    qy = jnp.stack([c[..., 1], z, s[..., 1], z], -1)
    qz = jnp.stack([c[..., 2], z, z, s[..., 2]], -1)
    return R.quat_mul(R.quat_mul(qx, qy), qz)


def quats_to_hinge_angles(quats):
    """Hinge angles (intrinsic XYZ Euler) of local joint rotations. quats: (..., 4) (w,x,y,z)
    -> (..., 3) radians, y in [-pi/2, pi/2] (exact inverse of hinge_angles_to_quats there)."""
    m = R.quat_to_matrix(jnp.asarray(quats))
    # R = Rx(a) Ry(b) Rz(c): m02 = sin b, m12 = -sin a cos b, m22 = cos a cos b,
    # m01 = -cos b sin c, m00 = cos b cos c.
    b = jnp.arcsin(jnp.clip(m[..., 0, 2], -1.0, 1.0))
    a = jnp.arctan2(-m[..., 1, 2], m[..., 2, 2])
    c = jnp.arctan2(-m[..., 0, 1], m[..., 0, 0])
    return jnp.stack([a, b, c], -1)


def qpos_from_pose(local_quats, root_pos):
    """MuJoCo qpos of a project pose.

    local_quats: (..., 22, 4) local joint rotations (joint 0: global root orientation).
    root_pos: (..., 3) pelvis position in world.
    -> (..., 7 + 63): root position, root quaternion, hinge angles in qpos order. Hinge angles
    are not clipped to the joint ranges.
    """
    q = jnp.asarray(local_quats)
    ang = quats_to_hinge_angles(q[..., list(HINGED_JOINTS), :])        # (..., 21, 3)
    ang = ang.reshape(ang.shape[:-2] + (NUM_HINGES,))
    root = R.quat_normalize(q[..., 0, :])
    return jnp.concatenate([jnp.asarray(root_pos, q.dtype), root, ang], -1)


def pose_from_qpos(qpos):
    """Inverse of :func:`qpos_from_pose`. qpos: (..., 70) -> (local_quats (..., 22, 4),
    root_pos (..., 3))."""
    qpos = jnp.asarray(qpos)
    if qpos.shape[-1] != 7 + NUM_HINGES:
        raise ValueError(f"envs/humanoid.py: qpos must have {7 + NUM_HINGES} entries, "
                         f"got shape {qpos.shape}")
    hq = hinge_angles_to_quats(qpos[..., 7:].reshape(qpos.shape[:-1] + (len(HINGED_JOINTS), 3)))
    lq = jnp.zeros(qpos.shape[:-1] + (S.NUM_JOINTS, 4), qpos.dtype)
    lq = lq.at[..., 0, :].set(R.quat_normalize(qpos[..., 3:7]))
    lq = lq.at[..., list(HINGED_JOINTS), :].set(hq)
    return lq, qpos[..., :3]


def wrap_angle(x):
    """Angles wrapped to [-pi, pi). x: (...) radians -> (...)."""
    return jnp.mod(jnp.asarray(x) + jnp.pi, 2.0 * jnp.pi) - jnp.pi


_FLIP_SIGN = np.array([1.0, -1.0, 1.0], np.float32)   # d(angles)/dt of the other Euler branch


def nearest_branch(angles, near):
    """The Euler branch of each hinged joint's angles nearest to ``near``.

    Intrinsic XYZ angles (x, y, z) and (x + pi, pi - y, z + pi) are one rotation. At y = +-pi/2
    (gimbal lock: a knee or hip flexed 90 deg about its y hinge) :func:`quats_to_hinge_angles`
    jumps from one to the other while the rotation moves smoothly, so a PD target taken from it
    would send two hinges half a turn round. This picks, per joint, the branch whose angles
    (each wrapped to the nearest turn) are closer to ``near`` -- the current qpos, or the previous
    frame -- so targets and finite differences stay continuous.
    angles: (..., 63) from :func:`hinge_targets`; near: (..., 63) ->
    (angles (..., 63) on the chosen branch, not wrapped, flipped (..., 21) bool).
    """
    a = jnp.asarray(angles).reshape(jnp.shape(angles)[:-1] + (len(HINGED_JOINTS), 3))
    r = jnp.asarray(near).reshape(a.shape)
    b = jnp.stack([a[..., 0] + jnp.pi, jnp.pi - a[..., 1], a[..., 2] + jnp.pi], -1)
    dist = lambda x: jnp.sum(wrap_angle(x - r) ** 2, -1)  # noqa: E731
    flipped = dist(b) < dist(a)
    out = jnp.where(flipped[..., None], b, a)
    return out.reshape(jnp.shape(angles)), flipped


def pd_targets(hinge_qpos, local_quats, residual=0.0, hinge_vel=None):
    """Actuator targets for a reference pose plus a residual.

    Each joint's target is the reference rotation's Euler branch nearest to the current hinge
    angles (:func:`nearest_branch`), each angle the one nearest to the current hinge angle (so a
    reference crossing +-pi on an unlimited hinge, or the gimbal lock at y = +-pi/2, does not
    send the body the long way round). ``residual`` and ``hinge_vel`` are in the reference's own
    branch (:func:`hinge_targets`'s; motion_lib's velocities are taken there), so on a flipped
    joint their y component changes sign. With ``hinge_vel`` (the reference's hinge velocities)
    the target leads by ``PD_LEAD * hinge_vel``: a position actuator's force kp (ctrl - q) - kv
    qdot then equals kp (q_ref - q) + kv (qdot_ref - qdot), PD tracking of the reference's
    velocity instead of damping toward rest (which lags a moving reference by kv / kp = 0.1 s: 40
    cm for a foot at 4 m/s). The lead is clipped to ``PD_LEAD_MAX``.
    hinge_qpos: (..., 63) current ``qpos[7:]``; local_quats: (..., 22, 4) reference pose;
    residual: (..., 63) or scalar radians; hinge_vel: (..., 63) rad/s or None -> (..., 63).
    """
    hinge_qpos = jnp.asarray(hinge_qpos)
    target, flipped = nearest_branch(hinge_targets(local_quats), hinge_qpos)
    shape = flipped.shape + (3,)
    sign = jnp.where(flipped[..., None], jnp.asarray(_FLIP_SIGN), 1.0)       # (..., 21, 3)
    in_branch = lambda x: (jnp.broadcast_to(jnp.asarray(x, hinge_qpos.dtype),  # noqa: E731
                                            hinge_qpos.shape).reshape(shape) * sign
                           ).reshape(hinge_qpos.shape)
    ctrl = hinge_qpos + wrap_angle(target + in_branch(residual) - hinge_qpos)
    if hinge_vel is not None:
        ctrl = ctrl + jnp.clip(PD_LEAD * in_branch(hinge_vel), -PD_LEAD_MAX, PD_LEAD_MAX)
    return ctrl


def hinge_velocities(hinge, fps: float):
    """Forward-difference hinge velocities of a pose sequence, each frame's in that frame's own
    branch (:func:`hinge_targets`): frame t+1 is taken on the branch nearest frame t, so a gimbal
    flip or a +-pi crossing gives no spurious spike. hinge: (T, 63) from hinge_targets ->
    (T, 63) rad/s (the last row repeats the one before; zeros for T = 1)."""
    hinge = jnp.asarray(hinge)
    if hinge.shape[0] < 2:
        return jnp.zeros_like(hinge)
    nxt, _ = nearest_branch(hinge[1:], hinge[:-1])
    d = wrap_angle(nxt - hinge[:-1]) * fps
    return jnp.concatenate([d, d[-1:]], 0)


def hinge_targets(local_quats):
    """Position-actuator targets (ctrl) that hold a pose. local_quats: (..., 22, 4) -> (..., 63)."""
    return qpos_from_pose(local_quats, jnp.zeros(jnp.shape(local_quats)[:-2] + (3,)))[..., 7:]

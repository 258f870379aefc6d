"""The Unitree H1 as an MJX reactor body, built with ``mujoco.MjSpec`` from Unitree's MJCF.

The model files are read from ``../shared/models/unitree_h1/`` (``h1.xml`` and its ``assets/``
meshes, BSD-3-Clause, copyright Unitree Robotics: see the folder's LICENSE and README), or from the
folder ``$HUMANX_H1_DIR`` names. Where neither is there, ``envs/unitree_h1/`` (``BUNDLED_DIR``:
Unitree's ``h1.xml`` and LICENSE, copied unchanged, without the 14 MB of meshes) serves: every
simulation, retargeting and training path builds the model without meshes, and
``humanx_jax.render`` draws the collision capsules instead (:func:`has_meshes`).

What :func:`build_spec` changes on Unitree's MJCF, and what it keeps:

- Kept: the kinematic tree (free-floating pelvis, 19 hinges: per leg hip yaw, roll, pitch, knee,
  ankle pitch; the torso yaw; per arm shoulder pitch, roll, yaw, elbow), the link inertias, the
  joint ranges (``jnt_range``), joint damping 1 and armature 0.1, the visual meshes (optional:
  ``meshes=False`` drops them for a lighter model, same kinematics and dynamics).
- Actuators: Unitree's torque motors become position servos (``ctrl`` = target hinge angle)
  with the PD gains of ``PD_GAINS`` (chosen in the range legged-robot trackers use for the H1;
  not tuned here), ``ctrlrange`` = the joint's range and ``forcerange`` = the motor's torque
  limit from the MJCF (``ctrlrange`` of its ``<motor>``: 200 N m hips/torso, 300 knees, 40
  ankles and shoulder pitch/roll, 18 shoulder yaw and elbows). Actuators are in qpos order, so
  ``ctrl`` = ``qpos[7:]`` of a target pose.
- Contacts: every geom gets contype = conaffinity = 0 (no self-collision, no broadphase); the
  only contacts are explicit ``<pair>``s of the floor plane with the three capsules of each foot
  (``FOOT_GEOMS``), with the SMPL humanoid's pair settings.
- Floor, timestep, integrator and solver: the SMPL humanoid's (``envs.humanoid``: 120 Hz
  implicitfast, Newton 3/5, control at 30 Hz in ``SUBSTEPS`` = 4 physics steps).
- ``with_actor=True`` adds the actor as the SMPL humanoid's 22 non-colliding mocap capsules
  (``actor_<joint>``, ``humanoid.ACTOR_GEOM_GROUP``), sized for ``actor_scale``; use
  ``humanoid.actor_mocap_ids`` to address them.

Frames: Z up, metres, the robot faces +X with its left towards +Y at qpos0 (the project's
canonical frame). :func:`default_qpos` is the standing pose of Unitree's scene keyframe (knees
bent 0.8 rad) with the lowest foot-capsule point on z = 0.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from envs import humanoid as H
from humanx_jax import skeleton as S

ENV_VAR = "HUMANX_H1_DIR"
DEFAULT_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "models" / "unitree_h1"
BUNDLED_DIR = Path(__file__).resolve().parent / "unitree_h1"    # h1.xml + LICENSE, no meshes
MODEL_FILE = "h1.xml"

TIMESTEP = H.TIMESTEP
SUBSTEPS = H.SUBSTEPS
CONTROL_DT = H.CONTROL_DT

# Hinges in qpos order (= Unitree's MJCF order; checked against the compiled model).
JOINT_NAMES: tuple[str, ...] = (
    "left_hip_yaw", "left_hip_roll", "left_hip_pitch", "left_knee", "left_ankle",
    "right_hip_yaw", "right_hip_roll", "right_hip_pitch", "right_knee", "right_ankle",
    "torso",
    "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
    "right_shoulder_pitch", "right_shoulder_roll", "right_shoulder_yaw", "right_elbow",
)
NUM_HINGES = len(JOINT_NAMES)           # 19
NQ = 7 + NUM_HINGES                     # 26
NV = 6 + NUM_HINGES                     # 25

# PD gains (kp N m/rad, kv N m s/rad) per hinge kind, chosen in the range H1 trackers use
# (legs 100-300, arms 20-100, damping a few N m s/rad); not tuned in this project yet.
_GAINS = {
    "hip_yaw": (200.0, 5.0), "hip_roll": (200.0, 5.0), "hip_pitch": (200.0, 5.0),
    "knee": (300.0, 6.0), "ankle": (40.0, 2.0), "torso": (300.0, 6.0),
    "shoulder_pitch": (80.0, 2.0), "shoulder_roll": (80.0, 2.0), "shoulder_yaw": (40.0, 1.5),
    "elbow": (60.0, 1.5),
}


def _kind(name: str) -> str:
    return name.removeprefix("left_").removeprefix("right_")


PD_GAINS = np.array([_GAINS[_kind(n)] for n in JOINT_NAMES])        # (19, 2)

# The three foot capsules of each ankle link (Unitree's classes foot1..foot3), named here.
FOOT_GEOMS: tuple[str, ...] = tuple(f"{side}_foot{k}" for side in ("left", "right")
                                    for k in (1, 2, 3))
FOOT_BODIES = ("left_ankle_link", "right_ankle_link")
FLOOR_GEOM = H.FLOOR_GEOM
# Unitree's scene keyframe "home": hips/knees/ankles (0, 0, -0.4, 0.8, -0.4), arms and torso 0.
STAND_HINGES = np.array([0, 0, -0.4, 0.8, -0.4, 0, 0, -0.4, 0.8, -0.4, 0, 0, 0, 0, 0, 0, 0, 0, 0],
                        np.float64)


def model_dir() -> Path:
    """The folder holding ``h1.xml``: ``$HUMANX_H1_DIR`` if set, else ``DEFAULT_DIR`` when it
    holds the model, else ``BUNDLED_DIR`` (the meshless copy in the package).

    Raises FileNotFoundError saying where it looked and how to point at another folder."""
    env = os.environ.get(ENV_VAR)
    d = Path(env).expanduser() if env else DEFAULT_DIR
    if not env and not (d / MODEL_FILE).is_file() and (BUNDLED_DIR / MODEL_FILE).is_file():
        d = BUNDLED_DIR
    how = (f"set {ENV_VAR} to the folder of Unitree's H1 MJCF (h1.xml and assets/ with its "
           f"meshes, e.g. mujoco_menagerie/unitree_h1)")
    src = f"${ENV_VAR}" if env else "the default location"
    if not d.is_dir():
        raise FileNotFoundError(f"envs/h1.py: no Unitree H1 model folder at {d} ({src}); {how}")
    if not (d / MODEL_FILE).is_file():
        raise FileNotFoundError(f"envs/h1.py: {d} ({src}) has no {MODEL_FILE}; {how}")
    return d


def _missing_meshes(spec: mujoco.MjSpec, path: Path) -> list[str]:
    """The mesh files ``spec`` (read from ``path``) names that are not on disk."""
    return [m.file for m in spec.meshes
            if not (path.parent / (spec.meshdir or "") / m.file).is_file()]


def strip_meshes(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Delete the visual mesh geoms and mesh assets of ``spec`` (in place; returned)."""
    for g in [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH]:
        spec.delete(g)
    for m in list(spec.meshes):
        spec.delete(m)
    return spec


def has_meshes() -> bool:
    """Whether :func:`model_dir` has every visual mesh ``h1.xml`` names (what drawing the robot
    with ``build_spec(meshes=True)`` needs)."""
    path = model_dir() / MODEL_FILE
    return path.is_file() and not _missing_meshes(mujoco.MjSpec.from_file(str(path)), path)


def build_spec(with_actor: bool = False, actor_scale: float = 1.0,
               meshes: bool = True) -> mujoco.MjSpec:
    """The H1 with floor, position servos and foot-floor contact pairs as an MjSpec.

    with_actor: add the 22 non-colliding mocap capsules ``actor_<joint>`` of the SMPL humanoid.
    actor_scale: body scale of those capsules (1 = skeleton.REST_POSITIONS).
    meshes: keep Unitree's visual meshes (group 2); False drops them (and their 14 MB of STL
        reading) for training/retargeting models that are never rendered.
    """
    path = model_dir() / MODEL_FILE
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as e:  # mujoco raises ValueError with its parser's message
        raise ValueError(f"envs/h1.py: cannot read {path}: {e}") from e
    spec.modelname = "humanx_h1"
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.solver = H.SOLVER
    spec.option.iterations = H.SOLVER_ITERATIONS
    spec.option.ls_iterations = H.SOLVER_LS_ITERATIONS

    if not meshes:
        strip_meshes(spec)
    else:
        missing = _missing_meshes(spec, path)
        if missing:
            raise FileNotFoundError(
                f"envs/h1.py: {path.parent / (spec.meshdir or '')} lacks {len(missing)} of the "
                f"H1's {len(spec.meshes)} visual meshes (first: {missing[0]}); drawing the robot "
                f"needs them (simulating and retargeting do not): point ${ENV_VAR} at Unitree's "
                f"full folder, h1.xml with assets/")
    for g in spec.geoms:
        g.contype = 0
        g.conaffinity = 0
    for body in FOOT_BODIES:
        caps = [g for g in spec.body(body).geoms if g.type == mujoco.mjtGeom.mjGEOM_CAPSULE]
        if len(caps) != 3:
            raise ValueError(f"envs/h1.py: {path}: expected 3 foot capsules on {body}, "
                             f"found {len(caps)}")
        side = body.split("_")[0]
        for k, g in enumerate(caps, 1):
            g.name = f"{side}_foot{k}"

    spec.worldbody.add_geom(name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE,
                            size=[0.0, 0.0, 0.05], contype=0, conaffinity=0, group=0,
                            rgba=[0.8, 0.8, 0.8, 1.0])

    # Torque motors -> position servos, keeping the torque limits as force limits.
    hinge_range = {j.name: np.array(j.range, float) for j in spec.joints
                   if j.type == mujoco.mjtJoint.mjJNT_HINGE}
    acts = list(spec.actuators)
    names = tuple(a.target for a in acts)
    if names != JOINT_NAMES:
        raise ValueError(f"envs/h1.py: {path}: actuated joints {names} are not the expected "
                         f"{JOINT_NAMES}")
    for a, (kp, kv) in zip(acts, PD_GAINS):
        torque = np.array(a.ctrlrange, float)
        if not (torque[0] < 0 < torque[1]):
            raise ValueError(f"envs/h1.py: {path}: motor {a.name} has no torque range "
                             f"(ctrlrange {torque})")
        a.set_to_position(kp=float(kp), kv=float(kv))
        a.gear = [1.0, 0, 0, 0, 0, 0]
        a.ctrlrange = hinge_range[a.target].tolist()
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = torque.tolist()
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE

    for g in FOOT_GEOMS:
        spec.add_pair(name=f"floor_{g}", geomname1=FLOOR_GEOM, geomname2=g, condim=3,
                      friction=[1.0, 1.0, 0.005, 0.0001, 0.0001])
    for k in list(spec.keys):   # Unitree's keyframe has no mocap entries; default_qpos replaces it
        spec.delete(k)

    if with_actor:
        H._add_actor(spec, float(actor_scale), S.rest_offsets(float(actor_scale)).astype(float))
    return spec


def build_model(with_actor: bool = False, actor_scale: float = 1.0,
                meshes: bool = True) -> mujoco.MjModel:
    """Compiled :func:`build_spec`. -> mujoco.MjModel (``mjx.put_model`` for MJX)."""
    return build_spec(with_actor, actor_scale, meshes).compile()


def joint_range(model: mujoco.MjModel) -> np.ndarray:
    """Ranges of the 19 hinges in qpos order (radians). -> (19, 2) float64."""
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
    return model.jnt_range[jid].copy()


def torque_limit(model: mujoco.MjModel) -> np.ndarray:
    """Actuator force limits (N m) in qpos order. -> (19, 2) float64."""
    return model.actuator_forcerange.copy()


def foot_bottom(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Lowest point (z, m) of the six foot capsules of a computed ``data`` (mj_kinematics)."""
    z = []
    for g in FOOT_GEOMS:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g)
        half, r = model.geom_size[gid, 1], model.geom_size[gid, 0]
        axis = data.geom_xmat[gid].reshape(3, 3)[:, 2]
        z.append(data.geom_xpos[gid, 2] - abs(axis[2]) * half - r)
    return float(min(z))


def default_qpos(model: mujoco.MjModel) -> np.ndarray:
    """Standing pose (``STAND_HINGES``) at the origin facing +X, lowest foot point on z = 0.
    -> (26,) float64."""
    q = np.zeros(model.nq)
    q[3] = 1.0
    q[7:] = STAND_HINGES
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    q[2] = -foot_bottom(model, d)
    return q

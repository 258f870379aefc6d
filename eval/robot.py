"""``humanx eval --robot h1``: the physical and interaction metrics of the Unitree H1 as the
reactor, rows beside the human rows of the results table.

The planner's reactions on the test split (the same plans as the human kinematic row, seed by
seed) are retargeted onto the H1 in batches (``humanx_jax.robot.retarget_reactions``: a
jit-compiled vmap of the Gauss-Newton IK over 32 clips at a time) and, with an H1 tracking
policy, also simulated on MJX (``humanx_jax.robot.simulator``: one compiled vmap of the rollout
over all clips). Each actor is moved with its scene (``envs.h1_tracking.scene_factor`` /
``scale_actor``: scaled by the factor ``k`` of the reactor's pelvis path about the ground point
of the reactor's first pelvis), and every interaction metric is computed in that scaled scene,
on the robot's own body:

* **Body volume** (:func:`robot_body`): the union of the H1's collision geoms in Unitree's MJCF
  (the meshless model, ``envs.retarget.default_model``), each as capsules: capsules and spheres
  as they are, a cylinder as the capsule of its radius whose segment is ``max(half height -
  radius, 0)`` long on each side (the hip cylinders become spheres), the torso box as
  ``ceil(middle half-size / smallest)`` capsules of the smallest half-size as radius along its
  longest axis, side by side. 33 capsules on 17 links. These are Unitree's collision shapes,
  thinner than the visual meshes (thigh: two capsules of 3 cm radius; the person's proxy thigh
  7 cm), so the robot's IV is that of its collision model. The actor is ``body_capsules`` of
  its scaled joints with ``BODY_RADII * k`` (the person's capsule body, ``eval.metrics``).
* **IV** (cm^3): ``eval.metrics.capsule_overlap_volume`` of the two capsule sets on the
  person's grid (``iv_grid``: 32 cells per axis), every ``iv_every``-th frame, the maximum over
  frames averaged over interactions (as the human rows).
* **Cross-distance** (FID_cd, Div_cd): ``eval.metrics.cross_distance_points`` of the robot's
  points for the person's ``CROSS_DISTANCE_JOINTS`` (:data:`POINT_GEOMS`: the keypoints for the
  pelvis, ankles, shoulders and wrists, the toe-bar capsule's centre for each foot joint, the
  helmet sphere's centre for the head) against the scaled actor's joints. The reference features
  are the *ground truth's reactor retargeted onto the H1 the same way* (the row
  :data:`GT_ROW`), so FID_cd compares robot with robot.
* **Feet**: penetration and floating (mm, ``eval.metrics.penetration_of`` / ``floating_of``) of
  the lowest point of the six foot capsules (exact: an endpoint's height minus the radius);
  skating (mm per contact frame, ``eval.metrics.skating_of``) of the ankle keypoints and the
  toe-bar centres with the person's contact rule (below 12 / 6 cm, slower than 0.5 m/s).
* **Keypoint error** (mm): mean distance of the 13 robot keypoints to the scaled human
  reference the retargeting fits (``envs.retarget``); **limit violations**: hinge values beyond
  the joint ranges by more than 1e-3 rad (``envs.retarget.limit_violations``), per interaction
  (the IK clips into the ranges: 0; a simulated robot can press past MuJoCo's soft limits).
* **Time**: ``robot_ms_per_frame_batch{N}`` the robot stage (retargeting in vmapped batches of
  32, plus the rollout of all N at once with a policy) of the N interactions per frame;
  ``robot_ms_per_frame_batch1`` one interaction's retargeting per frame (kinematic rows); the
  planner's window latency is the human row's (the same plans).

Left out of the robot rows: FID, R-precision, Diversity and MMDist. They are distances in the
text-motion evaluator's embedding of SMPL-22 joint motion (``eval.evaluator``); the robot has 13
keypoints at other proportions, so its motion is outside what the evaluator was trained on, and
the retargeted human reference (the scaled targets) would only repeat the human row's numbers.

The default robot row is kinematic (:data:`ROW`, the retargeted qpos;
``humanx_jax.robot.KINEMATIC_NOTE``); ``--robot-tracker CKPT`` (or ``shipped``, the H1 policy in
``humanx_jax/assets/h1_tracker``) adds :data:`PHYSICS_ROW`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from eval import metrics as M
from humanx_jax.skeleton import FOOT_JOINTS, JOINT_INDEX

ROW = "H1 (kinematic retarget)"
GT_ROW = "H1 (ground truth, kinematic retarget)"
PHYSICS_ROW = "H1 (physics, H1 tracker)"
LIMIT_TOL = 1e-3          # rad beyond a joint range that counts as a violation
# The person's joints the robot has no keypoint for, and the geom whose centre stands in for it.
POINT_GEOMS = {"L_foot": "left_foot3", "R_foot": "right_foot3", "head": "helmet"}
NOTES = (
    f"{ROW}: the planner's reactions (the human kinematic row's, seed by seed) retargeted "
    "onto the Unitree H1 (kinematic robot: the retargeted qpos, not simulated). Physics and "
    "interaction metrics on the robot's collision geoms and points in the scene scaled to the "
    "robot (eval/robot.py); FID_cd and Div_cd against the ground truth retargeted the same way "
    f"({GT_ROW}). Reaction metrics (-) need the SMPL body the evaluator was trained on. "
    "ms / window: the planner's (the same plans); ms / frame: retargeting one interaction, "
    "per frame.")


class RobotBody(NamedTuple):
    """The robot's volume and measuring points in its body frames (rows of an
    ``envs.retarget.Kinematics``). C capsules, P points."""
    capsule_body: np.ndarray    # (C,) body row of each capsule
    capsule_ends: np.ndarray    # (C, 2, 3) segment endpoints in that body's frame (m)
    radii: np.ndarray           # (C,) m
    foot: np.ndarray            # (C,) True for the capsules of the feet (h1.FOOT_BODIES)
    point_body: np.ndarray      # (10,) body row of the cross-distance points
    point_offset: np.ndarray    # (10, 3) in that body's frame (CROSS_DISTANCE_JOINTS order)
    foot_points: np.ndarray     # (4,) rows of point_* for FOOT_JOINTS (L_ankle, L_foot, ...)


def geom_capsules(model: mujoco.MjModel, geom: int) -> list[tuple[np.ndarray, float]]:
    """Capsules covering one geom, in its body's frame: [(ends (2, 3), radius)]. Capsules and
    spheres exactly; a cylinder as the capsule of its radius, segment ``max(h - r, 0)`` each
    side; a box as ``ceil(mid / small)`` capsules of radius ``small`` along its longest axis,
    spread over the middle one (the half-sizes sorted: long, mid, small). ValueError for other
    geom types."""
    pos, size = model.geom_pos[geom].astype(np.float64), model.geom_size[geom]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom])
    rot = rot.reshape(3, 3)
    kind = mujoco.mjtGeom(int(model.geom_type[geom]))
    G = mujoco.mjtGeom
    if kind in (G.mjGEOM_CAPSULE, G.mjGEOM_CYLINDER, G.mjGEOM_SPHERE):
        r = float(size[0])
        half = 0.0 if kind == G.mjGEOM_SPHERE else float(size[1])
        if kind == G.mjGEOM_CYLINDER:
            half = max(half - r, 0.0)
        return [(np.stack([pos - half * rot[:, 2], pos + half * rot[:, 2]]), r)]
    if kind == G.mjGEOM_BOX:
        long, mid, small = np.argsort(-size[:3], kind="stable")
        r = float(size[small])
        n = max(1, math.ceil(float(size[mid]) / r - 1e-9))
        half = max(float(size[long]) - r, 0.0)
        out = []
        for o in np.linspace(-(size[mid] - r), size[mid] - r, n) if n > 1 else [0.0]:
            c = pos + o * rot[:, mid]
            out.append((np.stack([c - half * rot[:, long], c + half * rot[:, long]]), r))
        return out
    raise ValueError(f"eval/robot.py: geom {model.geom(geom).name or geom} of type {kind}: no "
                     f"capsule cover for it")


def robot_body(model: mujoco.MjModel, kin) -> RobotBody:
    """:class:`RobotBody` of the H1 from its geoms (the meshless model's: Unitree's collision
    geoms and the feet) and keypoints. model: ``envs.retarget.default_model()``; kin: its
    ``envs.retarget.Kinematics``."""
    from envs import h1
    from envs import retarget as RT

    row = {int(b): i for i, b in enumerate(kin.body_ids)}
    feet = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in h1.FOOT_BODIES}
    body, ends, radii, foot = [], [], [], []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b not in row:                       # the floor, or bodies that are not the robot's
            continue
        for e, r in geom_capsules(model, g):
            body.append(row[b])
            ends.append(e)
            radii.append(r)
            foot.append(b in feet)
    kp = {n: i for i, n in enumerate(RT.KEYPOINT_NAMES)}
    names = {v: k for k, v in JOINT_INDEX.items()}
    p_body, p_off = [], []
    for j in M.CROSS_DISTANCE_JOINTS:
        name = names[j]
        if name in kp:
            p_body.append(int(kin.key_body[kp[name]]))
            p_off.append(np.asarray(kin.key_offset[kp[name]], np.float64))
        else:
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, POINT_GEOMS[name])
            p_body.append(row[int(model.geom_bodyid[g])])
            p_off.append(model.geom_pos[g].astype(np.float64))
    cross = list(M.CROSS_DISTANCE_JOINTS)
    return RobotBody(np.array(body, np.int32), np.array(ends, np.float32),
                     np.array(radii, np.float32), np.array(foot, bool),
                     np.array(p_body, np.int32), np.array(p_off, np.float32),
                     np.array([cross.index(j) for j in FOOT_JOINTS], np.int32))


@functools.lru_cache(maxsize=1)
def default_body() -> RobotBody:
    """:func:`robot_body` of the default H1 model, built once."""
    from envs import retarget as RT

    return robot_body(RT.default_model(), RT.default_kinematics())


def body_geometry(body: RobotBody, kin, qpos):
    """The robot's capsules, points and keypoints at poses qpos (..., 26) -> (capsules
    (..., C, 2, 3), cross-distance points (..., 10, 3), keypoints (..., K, 3), world)."""
    from envs import retarget as RT

    q = jnp.asarray(qpos, jnp.float32)
    flat = q.reshape((-1, q.shape[-1]))

    def one(x):
        pos, rot, _, _ = RT.forward_kinematics(kin, x[:3], RT.matrix_from_quat(x[3:7]), x[7:])

        def place(rows, local):      # points given in body frames -> world
            return pos[rows] + jnp.einsum("...ij,...j->...i", rot[rows], jnp.asarray(local))

        caps = place(body.capsule_body[:, None], body.capsule_ends)
        return (caps, place(body.point_body, body.point_offset),
                place(kin.key_body, np.asarray(kin.key_offset, np.float32)))

    caps, pts, kp = jax.vmap(one)(flat)
    lead = q.shape[:-1]
    return (caps.reshape(lead + caps.shape[1:]), pts.reshape(lead + pts.shape[1:]),
            kp.reshape(lead + kp.shape[1:]))


def lowest_foot_point(body: RobotBody, capsules):
    """Height of the lowest point of the foot capsules. capsules: (..., C, 2, 3) world ->
    (...,) m (an endpoint's z minus its capsule's radius, the lowest over the feet)."""
    feet = np.nonzero(body.foot)[0]
    z = jnp.min(capsules[..., 2][..., feet, :], axis=-1) - jnp.asarray(body.radii[feet])
    return jnp.min(z, axis=-1)


def robot_metrics(qpos, targets, actor, scene, iv_every: int, reference=None):
    """The physics and interaction metrics of N H1 reactions (see the module docstring), on
    :func:`default_body` and ``envs.retarget.default_kinematics``.

    qpos: (N, T, 26) the robot; targets: (N, T, K, 3) the scaled human keypoints it follows;
    actor: (N, T, 22, 3) the actors scaled with their scenes; scene: (N,) the scene factors;
    iv_every: IV on every ``iv_every``-th frame; reference: the reference cross-distance
    features (M, 100) FID_cd and Div_cd are measured against (None: these reactions' own).
    -> (dict of floats: penetration_mm, floating_mm, skating_mm, iv_cm3, fid_cd, div_cd,
    keypoint_error_mm, limit_violations (per interaction); the features (N, 100)).
    """
    from envs import retarget as RT

    out = _metrics_fn(int(iv_every))(
        jnp.asarray(qpos, jnp.float32), jnp.asarray(targets, jnp.float32),
        jnp.asarray(actor, jnp.float32), jnp.asarray(scene, jnp.float32))
    cd = out.pop("features")
    ref = cd if reference is None else jnp.asarray(reference)
    m = {k: float(v) for k, v in out.items()}
    m["fid_cd"] = float(M.fid_cd(cd, ref))
    m["div_cd"] = float(M.div_cd(cd, M.feature_stats(ref)))
    m["limit_violations"] = RT.limit_violations(RT.default_kinematics(), qpos,
                                                tol=LIMIT_TOL) / len(qpos)
    return m, cd


@functools.lru_cache(maxsize=4)
def _metrics_fn(iv_every: int):
    """The jit-compiled body of :func:`robot_metrics` (one per ``iv_every``)."""
    from envs import retarget as RT

    body, kin = default_body(), RT.default_kinematics()
    idx = jnp.asarray(M.CROSS_DISTANCE_JOINTS)

    @jax.jit
    def f(qpos, targets, actor, scene):
        caps, pts, kp = body_geometry(body, kin, qpos)
        low = lowest_foot_point(body, caps)                                       # (N, T)
        a = actor[:, ::iv_every]
        iv = M.capsule_overlap_volume(caps[:, ::iv_every], body.radii, M.body_capsules(a),
                                      M.BODY_RADII * scene[:, None, None], M.iv_grid())
        return {"penetration_mm": M.penetration_of(low).mean(),
                "floating_mm": M.floating_of(low).mean(),
                "skating_mm": M.skating_of(pts[..., body.foot_points, :]).mean(),
                "iv_cm3": jnp.max(iv, axis=-1).mean(),
                "keypoint_error_mm": jnp.linalg.norm(kp - targets, axis=-1).mean() * M.MM,
                "features": M.cross_distance_points(pts, actor[..., idx, :])}
    return f


# --------------------------------------------------------------------------------------------
# The rows
class RobotReference(NamedTuple):
    """The ground truth retargeted onto the robot: the cross-distance features the robot rows'
    FID_cd and Div_cd are measured against, ``feats`` (M, 100), and its own row."""
    feats: jax.Array
    row: dict


def _retarget(reactors, actors, config=None) -> dict:
    """``humanx_jax.robot.retarget_reactions`` of (N, T, 22, 3) reactors and actors."""
    from humanx_jax import robot as RB

    return RB.retarget_reactions(list(reactors), list(actors), config=config)


def robot_reference(test: dict, iv_every: int, config=None) -> RobotReference:
    """Retarget the test split's ground-truth reactors (``test``: ``eval.sweep.load_test_split``'s
    dict) and measure them: the reference features and the :data:`GT_ROW` row (deterministic:
    intervals 0)."""
    rt = _retarget(test["reactor"], test["actor"], config)
    m, feats = robot_metrics(rt["qpos"], rt["targets"], rt["actor"], rt["scene_factor"],
                             iv_every)
    return RobotReference(feats, {k: {"mean": v, "ci95": 0.0} for k, v in m.items()})


def retarget_latency(reactor, actor, config=None, repeats: int = 3) -> float:
    """Seconds per frame of retargeting one interaction (batch 1): the median of ``repeats``
    timed runs after a compiling one. reactor, actor: (T, 22, 3)."""
    from humanx_jax import robot as RB

    RB.retarget_reactions([reactor], [actor], config=config, batch=1)
    times = [RB.retarget_reactions([reactor], [actor], config=config, batch=1)["seconds"]
             for _ in range(repeats)]
    return float(np.median(times)) / len(reactor)


def sweep_robot(reactors: list, test: dict, ref: RobotReference, iv_every: int, tracker=None,
                config=None, compiler_options=None, progress: bool = True) -> dict:
    """The robot rows' per-seed metrics for one planner's reactions: {row name: [one dict per
    seed]} (``eval.sweep.summarise`` them).

    reactors: one (N, T, 22, 3) array per seed (the planner's reactions to ``test["actor"]``,
    ``eval.sweep.sweep_model(..., keep_reactors=True)``); ref: :func:`robot_reference`;
    tracker: None (the kinematic row :data:`ROW`) or a loaded H1 tracker
    (``humanx_jax.robot.load_robot_tracker``: also :data:`PHYSICS_ROW`, simulated on MJX, with
    ``resets`` = physics events per interaction); compiler_options: the rollout's XLA options.
    ``robot_ms_per_frame_batch{N}``: the retargeting (plus the rollout, compile excluded) of
    all N interactions per frame.
    """
    from tqdm.auto import tqdm

    N, T = test["actor"].shape[:2]
    sim = None
    if tracker is not None:
        from humanx_jax import robot as RB

        sim = RB.simulator(tracker, N, T, config, compiler_options)
    rows: dict[str, list] = {ROW: []} | ({PHYSICS_ROW: []} if sim else {})
    per_frame = f"robot_ms_per_frame_batch{N}"
    for s, reactor in enumerate(tqdm(reactors, desc="robot seeds", disable=not progress)):
        rt = _retarget(reactor, test["actor"], config)
        scene = (rt["targets"], rt["actor"], rt["scene_factor"], iv_every, ref.feats)
        rows[ROW].append({**robot_metrics(rt["qpos"], *scene)[0],
                          per_frame: 1000 * rt["seconds"] / T})
        if sim:
            out = sim(list(reactor), list(test["actor"]), seed=s)
            rows[PHYSICS_ROW].append({**robot_metrics(out["qpos"], *scene)[0],
                                      "resets": float(out["fell"].sum(-1).mean()),
                                      per_frame: 1000 * (rt["seconds"] + out["seconds"]) / T})
    return rows

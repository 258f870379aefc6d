"""Actor-aware motion-tracking environment on the MJX humanoid (pure JAX, Brax ``Env`` interface).

``TrackingEnv(lib, config)`` implements ``brax.envs.base.Env`` (``reset``, ``step``,
``observation_size``, ``action_size``, ``backend``) without brax's pipeline classes: the
``pipeline_state`` is the ``mjx.Data`` of the humanoid. Use it with brax PPO after
``train.brax_compat.apply()``.

Episode. ``reset(rng)`` samples a clip and a start frame (``motion_lib.sample``), puts the
humanoid on the reference (``qpos = humanoid.qpos_from_pose(local rotations, root)``, ``qvel``
from the reference's forward finite differences), and with probability
``config.mismatch_prob`` replaces the predicted actor by another clip's/time's predicted actor
(its pose, moved in the ground plane so its root is at the real actor's root: a plausible place,
the wrong motion -- the paper's "huge observation noise via mismatching"). With probability
``config.collide_prob`` (off by default) the episode is instead a *collide* episode: the real
actor is another clip's actor, moved every frame so that its pelvis stands ``info["gap"]`` m
from the reference reactor's pelvis (``config.collide_gap``, drawn per episode), ``info["angle"]``
off the reference heading (within +-``config.collide_angle``), while the predicted actor stays
the clip's own -- the safety case: following the reference walks through someone the plan did
not expect (``envs.motion_lib.collision_course`` is the fixed-gap evaluation version). With
probability ``config.absent_prob`` (off by default) a two-person episode hides its actor instead:
the observation and the reward see the absent actor of a single-person clip (``present`` 0).
``info["t"]`` is the reference frame the humanoid is on.

``step(state, action)``: ``action`` in [-1, 1]^63 (clipped) is a residual around the *next
reference frame's* hinge targets: ``ctrl = humanoid.pd_targets(qpos[7:], ref[t+1],
config.action_scale * action)`` (radians, each the angle nearest the current hinge angle; the
hinges are unlimited, see ``humanoid.JOINT_LIMITS``); ``config.substeps`` (4) MJX
substeps (``lax.fori_loop``), and ``t <- t+1``. The env reads the humanoid through
:func:`kinematics_of` (positions/rotations current, velocities from the last substep).
Reward and termination compare the humanoid with ``ref[t]``; the observation's goal is ``ref[t+1]``.

Observation (``OBS_SIZE`` = 989 floats), everything in the reactor's heading frame (origin
at the simulated pelvis, rotated by minus the yaw of the pelvis' x axis; z stays up), so a
rotation of the whole scene about Z leaves it unchanged:

====================  =====  ===============================================================
slice                 size   content
====================  =====  ===============================================================
[0:1]                   1    pelvis height (m)
[1:64]                 63    joints 1..21 relative to the pelvis
[64:196]              132    22 body (joint) global rotations, 6D
[196:262]              66    22 joint linear velocities (m/s)
[262:328]              66    22 joint angular velocities (rad/s)
[328:394]              66    goal: ref[t+1] joints - simulated joints
[394:460]              66    goal: ref[t+1] joints relative to the simulated pelvis
[460:592]             132    goal: rotation differences ref * sim^-1 (heading frame), 6D
[592:724]             132    goal: ref[t+1] global rotations, 6D
[724:790]              66    goal: ref[t+1] joint velocities - simulated
[790:856]              66    goal: ref[t+1] joint angular velocities - simulated
[856:922]              66    real (captured, noisy) actor joints relative to the pelvis
[922:988]              66    planner's predicted actor joints relative to the pelvis
[988:989]               1    actor present (1) / absent (0)
====================  =====  ===============================================================

Actor vectors longer than ``ACTOR_OBS_RANGE`` (5 m) are shortened to that length (an absent
actor, 100 m away, reads as "5 m away"). ``OBS_SLICES`` names the slices.

Reward (see :func:`reward_terms`), with ``pos`` the mean over the 22 joints of the squared
position error (m^2), ``rot`` the mean squared geodesic angle of the global rotations (rad^2),
``vel``/``angvel`` mean squared velocity errors:

    r_phc = 0.5 exp(-100 pos) + 0.3 exp(-10 rot) + 0.1 exp(-0.1 vel) + 0.1 exp(-0.1 angvel)
            - power_weight * sum |actuator_force * hinge qvel|
    w = present * (1 - S) / 2,  S = mean over joints 1..21 of the cosine similarity of the
        predicted and the (noisy) real actor's joint positions relative to their own pelvis
        (the paper's S_C at the current frame; T = 1 in its average). w = 0 when they agree,
        1/2 for orthogonal, 1 for opposite. With ``w_distance`` > 0 (ours, off by default):
        w = present * min(1, max((1 - S) / 2, d / w_distance)), d the ground-plane distance of
        the two pelvises -- the pose term alone cannot see an actor in the right pose at the
        wrong place.
    r_default = 0.5 exp(-100 mean_j |p_default_j - p_j|^2): p_default the standing pose
        (arms down) at the simulated pelvis' ground position and heading, pelvis at standing
        height. (The paper writes exp(-100 |.|); we square it like PHC's position term --
        with the plain norm the term is ~0 for any error above a few cm.)
    r_root = -present * max(0, 0.4 - d) / 0.4, d = ground-plane distance of the reactor's and
        the real actor's pelvis: our reading of the paper's max(|p_real_root - p_root|, 0.4) as
        "no reward (zero) beyond 0.4 m", a penalty growing linearly to -1 at contact.
    reward = (1 - w) r_phc + w (r_default + r_root)
             - action_rate_weight * mean_i (a_t,i - a_t-1,i)^2
        (the last term: clipped actions, 0 by default, not in PHC or the paper -- a smoothness
        term on frame-to-frame action changes; :func:`action_rate_penalty`).

Termination: training (``config.eval_mode`` False): any joint more than ``termination_distance``
(0.25 m) + ``aware_slack`` * w (0 by default) from ``ref[t]``, so that an actor-aware policy may
leave the reference where the reward asks it to; eval: the mean joint distance above
``eval_threshold`` (0.5 m, eval.metrics.success). Also done at the clip's last frame and on
non-finite physics. ``state.metrics``: ``tracking_error_mm`` (mean joint error), ``success`` (1
while the mean error has stayed <= 0.5 m this episode), ``fail`` (1 on the step that terminates
by the rule or non-finite physics: summed over an episode, as Brax's evaluator does, it is 1 for
a failed episode), ``mpjpe_mm_per_step`` (the same mean error; Brax's evaluator divides
``*_per_step`` sums by the episode length), ``actor_contacts`` (reactor joints within
``contact_distance`` of the actor's bone segments: a cheap interpenetration proxy), and
``r_phc``, ``w``, ``r_root``.

Episodes and Brax's wrappers: ``AutoResetWrapper`` resets a finished env by restoring the
``pipeline_state`` and ``obs`` its episode started from -- not ``info``. So on a step that ends
the episode (failure, clip end, or ``episode_length`` steps: ``EpisodeWrapper``'s cap, which the
env cannot see) the env itself returns the episode's first ``info`` (reference time back to the
start frame, success 1) when ``restart_on_done`` is set. Without this the reference time ran on
after the first reset while the body went back to the start pose, and every later episode failed
on its first step. New clips and start frames come from Brax's ``num_resets_per_eval``
(``tracker.resets_per_epoch``) and the number of parallel envs. Whole-clip evaluation
(``eval.tracking``) steps the env without the wrappers and sets ``restart_on_done`` False.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_base
from mujoco import mjx

from humanx_jax import rotations as R
from humanx_jax import skeleton as S

from envs import clearance as CL
from envs import humanoid as H
from envs import motion_lib as ML

ACTOR_OBS_RANGE = 5.0
NJ = S.NUM_JOINTS
_BONES = np.array([(j, S.PARENTS[j]) for j in range(1, NJ)], np.int32)   # (21, 2)

OBS_SLICES: dict[str, slice] = {}
_o = 0
for _name, _n in (("root_height", 1), ("joints", 63), ("rotations", 132), ("lin_vel", 66),
                  ("ang_vel", 66), ("goal_pos_diff", 66), ("goal_pos", 66),
                  ("goal_rot_diff", 132), ("goal_rot", 132), ("goal_vel_diff", 66),
                  ("goal_angvel_diff", 66), ("actor_real", 66), ("actor_pred", 66),
                  ("actor_present", 1)):
    OBS_SLICES[_name] = slice(_o, _o + _n)
    _o += _n
OBS_SIZE = _o
PROPRIO_SIZE = OBS_SLICES["ang_vel"].stop


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Tracking env settings (plain data)."""

    scale: float = 1.0                  # humanoid body scale (must equal the library's)
    episode_length: int = 300           # control steps (brax's EpisodeWrapper truncates)
    start_min_remaining: int = 60       # random starts leave >= this many frames of the clip
    sample_by_frames: bool = True       # training clips drawn in proportion to their length
    # P(a training episode's clip is a single-person one: the CMU captures, ~5 % of the default
    # library's frames), clips by length within each group; None: no groups (sample_by_frames)
    solo_share: float | None = None
    # P(a two-person training episode hides its actor: the observation and reward then see the
    # absent actor of a single-person clip, ``present`` 0). An actor far away is an input the
    # plain tracker rarely met (the CMU captures only), and it tracked the built-in clips far
    # worse that way (benchmarks/NOTES.md, "Session 15"); 0: never (and in all evaluation).
    absent_prob: float = 0.0
    termination_distance: float = 0.25  # m, any joint (training)
    eval_mode: bool = False             # terminate on the 0.5 m mean-joint rule instead
    eval_threshold: float = 0.5         # m
    action_scale: float = 0.3           # rad per unit action around the reference targets
    pd_velocity_lead: bool = True       # PD tracks the reference's hinge velocities (pd_targets)
    actor_noise_std: float = 0.01       # m, Gaussian noise on the observed real actor
    mismatch_prob: float = 0.1          # P(predicted actor from another clip/time)
    # P(the real actor is another clip's actor standing in the reference reactor's way: the
    # safety case; the predicted actor stays the clip's own). Its pelvis is held collide_gap m
    # from the reference pelvis, collide_angle rad off the reference heading (both drawn
    # uniformly per episode). 0: never (the plain tracker, and all evaluation).
    collide_prob: float = 0.0
    collide_gap: tuple = (0.2, 0.5)     # m
    collide_angle: float = 0.8          # rad, +-
    # w's position term: the predicted and real actor's pelvis this far apart (ground plane)
    # counts as a full mismatch (w = 1); 0 turns it off (the paper's pose-only weight)
    w_distance: float = 0.0             # m
    # training termination distance grows by this much times w, so that stepping away from a
    # real actor the plan did not expect (w high) is not cut off as a tracking failure
    aware_slack: float = 0.0            # m
    # reward
    w_pos: float = 0.5
    w_rot: float = 0.3
    w_vel: float = 0.1
    w_angvel: float = 0.1
    k_pos: float = 100.0
    k_rot: float = 10.0
    k_vel: float = 0.1
    k_angvel: float = 0.1
    power_weight: float = 1e-5          # per W of sum |tau * qdot|
    action_rate_weight: float = 0.0     # per unit of mean (a_t - a_{t-1})^2, clipped actions
    default_weight: float = 0.5
    k_default: float = 100.0
    root_radius: float = 0.4            # m
    actor_aware: bool = True            # False: reward = r_phc only
    contact_distance: float = 0.1       # m, actor-contact proxy metric
    # an episode-ending step returns the episode's first info (Brax's AutoResetWrapper restores
    # only pipeline_state and obs; see the module docstring). False: info runs on (whole clips).
    restart_on_done: bool = True
    # reset: run MJX kinematics on the initial qpos (pipeline_state fully valid, obs from the
    # simulated bodies). False: skip it (a cheaper reset graph, ~12 s less XLA compile on CPU);
    # the reset obs is then computed from the reference frame the humanoid is placed on, and
    # the pipeline_state's derived fields (xpos, ...) are filled from the first step on.
    reset_kinematics: bool = True
    # physics
    solver_iterations: int = H.SOLVER_ITERATIONS
    ls_iterations: int = H.SOLVER_LS_ITERATIONS
    # physics steps per 30 Hz control step: 4 = 120 Hz (default), 2 = the paper's 60 Hz (half
    # the cost of every step); the physics timestep is CONTROL_DT / substeps
    substeps: int = H.SUBSTEPS
    # floor contact of the foot boxes (and the other floor pairs): sliding friction, friction
    # cone ("pyramidal", MuJoCo's default, or "elliptic") and impratio (> 1 makes friction
    # harder relative to the normal force; see sim_model). The shipped tracker was trained on
    # the defaults and tracks nothing on an elliptic cone (benchmarks/NOTES.md)
    foot_friction: float = 1.0
    cone: str = "pyramidal"
    impratio: float = 1.0
    # PD targets low-passed: ctrl = (1 - s) * new + s * previous ctrl (0: off). Needs no state
    # besides the mjx.Data, so the interaction step applies it the same way (control()).
    ctrl_smoothing: float = 0.0
    # foot-slip penalty (PHC-style contact consistency): slip_weight * mean over the four foot
    # boxes of contact * |horizontal velocity|^2 (m^2/s^2), contact = the box's lowest sole
    # corner within slip_height of the floor. 0: off.
    slip_weight: float = 0.0
    slip_height: float = 0.02           # m (x scale)
    # curriculum of assistance (training only, never in evaluation or the product: a loaded
    # tracker reads it as 0, policy.Tracker.env_config): a virtual spring-damper holding the
    # pelvis on the reference pelvis (position and rotation), as residual force control does;
    # its stiffness grows with root_assist (sim_model); annealed to 0 by train/campaign.py.
    root_assist: float = 0.0
    # clearance from the actor (envs.clearance; 0: off): the reference reactor moved on the ground
    # away from a real actor it would overlap, by the least shift that keeps the capsule bodies
    # clear_margin m apart, gated by the actor weight w (with its pelvis-distance term at
    # clear_w_distance m) between clear_gate[0] and clear_gate[1], at most clear_speed m/s
    clear_margin: float = 0.0           # m
    clear_speed: float = 1.5            # m/s
    clear_release: float = 0.3          # m/s, back toward a smaller shift
    clear_gate: tuple = (0.1, 0.3)      # w
    clear_w_distance: float = 0.5       # m

    def __post_init__(self):   # a config read back from JSON/YAML holds a list
        object.__setattr__(self, "collide_gap", tuple(float(g) for g in self.collide_gap))
        object.__setattr__(self, "clear_gate", tuple(float(g) for g in self.clear_gate))
        if self.solo_share is not None and not 0.0 <= self.solo_share <= 1.0:
            raise ValueError(f"envs/tracking.py: solo_share {self.solo_share} is not in [0, 1]")
        if not 0.0 <= self.absent_prob <= 1.0:
            raise ValueError(f"envs/tracking.py: absent_prob {self.absent_prob} is not in [0, 1]")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"envs/tracking.py: cone {self.cone!r} is not 'pyramidal' or "
                             f"'elliptic'")
        if int(self.substeps) < 1:
            raise ValueError(f"envs/tracking.py: substeps {self.substeps} must be >= 1")
        if not 0.0 <= self.ctrl_smoothing < 1.0:
            raise ValueError(f"envs/tracking.py: ctrl_smoothing {self.ctrl_smoothing} is not in "
                             f"[0, 1)")
        if self.root_assist < 0 or self.slip_weight < 0 or self.impratio < 1.0 \
                or self.foot_friction <= 0:
            raise ValueError("envs/tracking.py: root_assist and slip_weight must be >= 0, "
                             "impratio >= 1 and foot_friction > 0")


# the pelvis assist (see EnvConfig.root_assist): a soft weld of the pelvis to a mocap body that
# follows the reference pelvis, solved by MuJoCo's constraint solver (implicitly, so stable at any
# level -- an explicit spring-damper force on the light pelvis body, tried first, diverged to NaN
# within 30 steps at 30 Hz). Its time constant is ASSIST_TIMECONST / sqrt(root_assist) (the
# stiffness grows with root_assist), critically damped.
ASSIST_TIMECONST = 0.05   # s at root_assist = 1 (>= 2 physics steps at 120 Hz: 0.017 s)
ASSIST_BODY = "assist_target"


def sim_model(cfg: EnvConfig) -> mujoco.MjModel:
    """The humanoid MjModel with the env's physics settings (timestep, solver iterations, floor
    friction, friction cone, impratio; with ``root_assist`` > 0 also the assist's mocap body
    ``ASSIST_BODY`` welded softly to the pelvis): the one model the training env and the
    interaction step share."""
    spec = H.build_spec(cfg.scale)
    if cfg.root_assist > 0:
        rest = H.rest_joint_positions(cfg.scale)[0]
        spec.worldbody.add_body(name=ASSIST_BODY, pos=rest.tolist(), mocap=True)
        tc = ASSIST_TIMECONST / float(np.sqrt(cfg.root_assist))
        spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1="pelvis", name2=ASSIST_BODY,
                          objtype=mujoco.mjtObj.mjOBJ_BODY, solref=[tc, 1.0])
    model = spec.compile()
    model.opt.timestep = H.CONTROL_DT / int(cfg.substeps)
    model.opt.iterations = int(cfg.solver_iterations)
    model.opt.ls_iterations = int(cfg.ls_iterations)
    model.opt.cone = (mujoco.mjtCone.mjCONE_ELLIPTIC if cfg.cone == "elliptic"
                      else mujoco.mjtCone.mjCONE_PYRAMIDAL)
    model.opt.impratio = float(cfg.impratio)
    model.pair_friction[:, :2] = float(cfg.foot_friction)
    return model


def control(cfg: EnvConfig, data, ref: ML.Frame, action):
    """PD targets for one control step: the residual ``action`` around ``ref``'s hinge
    targets, low-passed with the previous targets by ``cfg.ctrl_smoothing``.

    data: mjx.Data (qpos, ctrl of the last step); ref: the reference Frame being tracked;
    action: (63,) policy output (clipped to [-1, 1] here). -> ctrl (63,).
    """
    ctrl = H.pd_targets(data.qpos[7:], ref.local_quats,
                        cfg.action_scale * jnp.clip(action, -1.0, 1.0),
                        ref.hinge_vel if cfg.pd_velocity_lead else None)
    if cfg.ctrl_smoothing > 0:   # static
        ctrl = (1.0 - cfg.ctrl_smoothing) * ctrl + cfg.ctrl_smoothing * data.ctrl
    return ctrl.astype(data.ctrl.dtype)


_SOLE = H.sole_points(1.0)   # (4 foot bodies, 4 corners, 3) at scale 1


def foot_slip(sim: Kinematics, cfg: EnvConfig):
    """Foot-slip penalty pieces: (mean over the 4 foot boxes of contact * |v_xy|^2 (),
    contact (4,) float). sim: the humanoid now."""
    fj = jnp.asarray(H.FOOT_JOINTS)
    q = sim.quats[fj]                                                    # (4, 4)
    corners = sim.joints[fj][:, None] + R.quat_rotate(
        jnp.broadcast_to(q[:, None], (4, 4, 4)), jnp.asarray(_SOLE) * cfg.scale)
    contact = (jnp.min(corners[..., 2], -1) < cfg.slip_height * cfg.scale).astype(jnp.float32)
    v2 = jnp.sum(sim.lin_vel[fj, :2] ** 2, -1)
    return jnp.mean(contact * v2), contact


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class Kinematics:
    """The humanoid's joints as the env reads them (world frame)."""

    joints: jax.Array    # (22, 3)
    quats: jax.Array     # (22, 4) global rotations
    lin_vel: jax.Array   # (22, 3) m/s
    ang_vel: jax.Array   # (22, 3) rad/s


def kinematics_of(data, scale: float = 1.0) -> Kinematics:
    """The humanoid's joints from an mjx.Data (unbatched).

    Positions and global rotations: skeleton.forward_kinematics of ``data.qpos`` with the
    model's rest offsets -- equal to MuJoCo's kinematics of that qpos (tests/test_humanoid.py)
    and far cheaper to compile than ``mjx.kinematics``, so they are current after a step.
    Velocities: from ``data.cvel`` (rows [angular; linear at the subtree com of the root body]),
    i.e. from the last forward pass MJX ran (after ``mjx.step``: the last substep's start, 1/120 s
    old; after a reset with ``reset_kinematics``: current).
    """
    lq, root = H.pose_from_qpos(data.qpos)
    jp, glob = S.forward_kinematics(lq, root, S.rest_offsets(scale))
    b = jnp.asarray(H.BODY_OF_JOINT)
    cv = data.cvel[b]
    ang = cv[:, :3]
    lin = cv[:, 3:] + jnp.cross(ang, data.xpos[b] - data.subtree_com[H.BODY_OF_JOINT[0]])
    return Kinematics(jp, R.quat_normalize(glob), lin, ang)


def heading_quat_inv(root_quat):
    """Rotation taking world vectors into the heading frame of a pelvis rotation.
    root_quat: (4,) -> (4,) = yaw_to_quat(-yaw of the pelvis' x axis)."""
    fwd = R.quat_rotate(root_quat, jnp.array([1.0, 0.0, 0.0], root_quat.dtype))
    yaw = jnp.arctan2(fwd[1], fwd[0])
    return R.yaw_to_quat(-yaw)


def _clip_len(v, r):
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v * jnp.minimum(1.0, r / jnp.maximum(n, 1e-9))


def observation(sim: Kinematics, ref: ML.Frame, actor_obs, pred_obs, present):
    """The observation vector (layout in the module docstring).

    sim: the humanoid now; ref: the goal frame (ref[t+1]); actor_obs, pred_obs: (22, 3) real
    (noisy) and predicted actor joints, world; present: () bool. -> (OBS_SIZE,) float32.
    """
    hq = heading_quat_inv(sim.quats[0])
    rot = lambda v: R.quat_rotate(jnp.broadcast_to(hq, v.shape[:-1] + (4,)), v)  # noqa: E731
    qrot = lambda q: R.quat_mul(jnp.broadcast_to(hq, q.shape), q)  # noqa: E731
    root = sim.joints[0]
    six = lambda q: R.quat_to_6d(q).reshape(-1)  # noqa: E731
    diff = R.quat_mul(R.quat_mul(qrot(ref.global_quats), R.quat_conj(sim.quats)),
                      jnp.broadcast_to(R.quat_conj(hq), sim.quats.shape))
    parts = [
        root[2:3],
        rot(sim.joints[1:] - root).reshape(-1),
        six(qrot(sim.quats)),
        rot(sim.lin_vel).reshape(-1),
        rot(sim.ang_vel).reshape(-1),
        rot(ref.joints - sim.joints).reshape(-1),
        rot(ref.joints - root).reshape(-1),
        six(diff),
        six(qrot(ref.global_quats)),
        rot(ref.joint_vel - sim.lin_vel).reshape(-1),
        rot(ref.joint_angvel - sim.ang_vel).reshape(-1),
        _clip_len(rot(actor_obs - root), ACTOR_OBS_RANGE).reshape(-1),
        _clip_len(rot(pred_obs - root), ACTOR_OBS_RANGE).reshape(-1),
        jnp.asarray(present, jnp.float32)[None],
    ]
    return jnp.concatenate([jnp.asarray(p, jnp.float32) for p in parts])


# --------------------------------------------------------------------------------------------
# Reward pieces (pure)
def phc_reward(sim: Kinematics, ref: ML.Frame, power, cfg: EnvConfig):
    """PHC imitation reward. sim vs ref (same frame); power: () W. -> (r_phc (), errors dict)."""
    pos = jnp.mean(jnp.sum((sim.joints - ref.joints) ** 2, -1))
    rot = jnp.mean(R.quat_angle(sim.quats, ref.global_quats) ** 2)
    vel = jnp.mean(jnp.sum((sim.lin_vel - ref.joint_vel) ** 2, -1))
    ang = jnp.mean(jnp.sum((sim.ang_vel - ref.joint_angvel) ** 2, -1))
    r = (cfg.w_pos * jnp.exp(-cfg.k_pos * pos) + cfg.w_rot * jnp.exp(-cfg.k_rot * rot)
         + cfg.w_vel * jnp.exp(-cfg.k_vel * vel) + cfg.w_angvel * jnp.exp(-cfg.k_angvel * ang)
         - cfg.power_weight * power)
    return r, dict(pos=pos, rot=rot, vel=vel, angvel=ang)


def actor_weight(pred, real, present, w_distance: float = 0.0):
    """Adaptive weight w = present * max((1 - S) / 2, d / w_distance), at most 1;
    S = mean over joints 1..21 of the cosine similarity of pelvis-relative joint positions
    (the paper's pose term), d = the ground-plane distance of the two pelvises (our position
    term, off when w_distance is 0). pred, real: (22, 3); present: () -> ()."""
    a = pred[1:] - pred[0]
    b = real[1:] - real[0]
    cos = jnp.sum(a * b, -1) / jnp.maximum(
        jnp.linalg.norm(a, axis=-1) * jnp.linalg.norm(b, axis=-1), 1e-9)
    w = 0.5 * (1.0 - jnp.mean(cos))
    if w_distance > 0:
        d = jnp.linalg.norm((pred[0] - real[0])[:2])
        w = jnp.minimum(jnp.maximum(w, d / w_distance), 1.0)
    return jnp.where(present, w, 0.0)


@functools.lru_cache(maxsize=8)
def _standing_rel(scale: float) -> np.ndarray:
    """Standing pose joints (22, 3) facing +X with the pelvis at (0, 0, standing height)."""
    return ML.standing_motion(1, scale).joints[0]


def default_pose(root, root_quat, scale: float):
    """The standing pose (motion_lib.standing_local_quats) at the pelvis' ground position and
    heading, pelvis at standing height. root: (3,), root_quat: (4,) -> (22, 3)."""
    yaw_q = R.quat_conj(heading_quat_inv(root_quat))
    p = R.quat_rotate(jnp.broadcast_to(yaw_q, (NJ, 4)), jnp.asarray(_standing_rel(float(scale))))
    return p + jnp.array([1.0, 1.0, 0.0]) * root


def root_penalty(root, actor_root, present, radius: float = 0.4):
    """-(radius - d)_+ / radius, d the ground-plane distance; 0 when absent. root, actor_root:
    (3,) -> ()."""
    d = jnp.linalg.norm((root - actor_root)[:2])
    return jnp.where(present, -jnp.maximum(radius - d, 0.0) / radius, 0.0)


def reward_terms(sim: Kinematics, ref: ML.Frame, real_obs, pred_obs, actor_root, present,
                 power, cfg: EnvConfig):
    """Total reward and its pieces. real_obs, pred_obs: (22, 3) observed real / predicted actor;
    actor_root: (3,) true actor pelvis; present: (); power: () W. -> (reward (), dict)."""
    r_phc, err = phc_reward(sim, ref, power, cfg)
    w = (actor_weight(pred_obs, real_obs, present, cfg.w_distance) if cfg.actor_aware
         else jnp.zeros(()))
    dflt = default_pose(sim.joints[0], sim.quats[0], cfg.scale)
    r_def = cfg.default_weight * jnp.exp(
        -cfg.k_default * jnp.mean(jnp.sum((dflt - sim.joints) ** 2, -1)))
    r_root = root_penalty(sim.joints[0], actor_root, present, cfg.root_radius)
    r = (1.0 - w) * r_phc + w * (r_def + r_root)
    return r, dict(r_phc=r_phc, w=w, r_default=r_def, r_root=r_root, **err)


def action_rate_penalty(action, prev_action):
    """Mean squared change of the clipped action, in [0, 4]. action, prev_action: (63,) -> ()."""
    a = jnp.clip(action, -1.0, 1.0)
    return jnp.mean((a - prev_action) ** 2)


def actor_contacts(joints, actor, dist: float):
    """Number of reactor joints within ``dist`` of any actor bone segment. joints, actor:
    (22, 3) -> () float."""
    a, b = actor[_BONES[:, 0]], actor[_BONES[:, 1]]                    # (21, 3)
    ab = b - a
    ap = joints[:, None, :] - a[None]                                   # (22, 21, 3)
    u = jnp.clip(jnp.sum(ap * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-9), 0.0, 1.0)
    d = jnp.linalg.norm(ap - u[..., None] * ab, axis=-1)
    return jnp.sum(jnp.any(d < dist, -1)).astype(jnp.float32)


def failed(joints, ref_joints, cfg: EnvConfig, w=0.0):
    """Termination rule. Training: any joint farther than cfg.termination_distance +
    cfg.aware_slack * w from the reference (w: the actor-aware weight, 0 for a plain tracker);
    cfg.eval_mode: the mean joint distance above cfg.eval_threshold.
    joints, ref_joints: (..., 22, 3); w: () or (...,) -> (...,) bool."""
    dist = jnp.linalg.norm(joints - ref_joints, axis=-1)
    if cfg.eval_mode:
        return jnp.mean(dist, -1) > cfg.eval_threshold
    limit = cfg.termination_distance + cfg.aware_slack * jnp.asarray(w)
    return jnp.any(dist > limit[..., None], -1)


def shifted(fr: ML.Frame, shift) -> ML.Frame:
    """The frame moved on the ground by ``shift`` (3,) m: its joint positions (velocities and
    rotations unchanged: giving the reference the shift's velocity made the shipped policy fall,
    benchmarks/NOTES.md, session 20)."""
    return fr.replace(joints=fr.joints + shift)


def clearance_target(cfg: EnvConfig, ref_joints, real, pred, present):
    """The shift (3,) of the reference (22, 3) that clears the real actor (22, 3), gated by the
    actor weight of the predicted (22, 3) one (envs.clearance); zeros when cfg.clear_margin is 0
    or the actor is absent (present: () bool)."""
    if cfg.clear_margin <= 0:   # static
        return jnp.zeros(3)
    w = actor_weight(pred, real, present, cfg.clear_w_distance)
    g = CL.gate(w, *cfg.clear_gate) * present
    return g * CL.needed_shift(ref_joints, real, cfg.clear_margin)


def clearance_step(cfg: EnvConfig, prev, ref_joints, real, pred, present):
    """The applied shift (3,) one control step on: prev (3,) moved toward clearance_target by
    at most cfg.clear_speed * CONTROL_DT (cfg.clear_release * CONTROL_DT toward a smaller one)."""
    if cfg.clear_margin <= 0:   # static
        return prev
    target = clearance_target(cfg, ref_joints, real, pred, present)
    return CL.step_shift(prev, target, cfg.clear_speed * H.CONTROL_DT,
                         cfg.clear_release * H.CONTROL_DT)


# --------------------------------------------------------------------------------------------
class TrackingEnv(brax_base.Env):
    """Brax Env: the MJX humanoid tracking a MotionLib's reactor clips, actor-aware."""

    def __init__(self, lib: ML.MotionLib, config: EnvConfig = EnvConfig(), clip_weights=None):
        """clip_weights: optional (C,) sampling weight per clip of ``lib`` (hard-negative
        mining, ``motion_lib.sample``'s ``weights``); None: the config's sampling alone."""
        if abs(lib.scale - config.scale) > 1e-6:
            raise ValueError(f"envs/tracking.py: library scale {lib.scale} != config scale "
                             f"{config.scale}")
        self.cfg = config
        self.lib = lib
        model = sim_model(config)
        self.mj_model = model
        self.mx = mjx.put_model(model)
        self.absent_actor = jnp.asarray(ML.absent_actor(1, config.scale)[0])   # (22, 3)
        self.clip_weights = ML.clip_weights(clip_weights, lib.num_clips)

    # brax interface ---------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        return H.NUM_ACTUATORS

    @property
    def backend(self) -> str:
        return "mjx"

    # helpers ----------------------------------------------------------------------------
    def _refresh(self, data):
        """Kinematics (positions, com, velocities) of data's current qpos/qvel."""
        data = mjx.kinematics(self.mx, data)
        data = mjx.com_pos(self.mx, data)
        return mjx.com_vel(self.mx, data)

    def _pred_actor(self, info, fr: ML.Frame, t):
        lib = self.lib
        other_t = info["pred_t0"] + (t - info["start"])
        other = lib.pred_actor[ML.frame_index(lib, info["pred_clip"], other_t)]
        moved = other + jnp.array([1.0, 1.0, 0.0]) * (fr.actor[0] - other[0])
        return jnp.where(info["mismatch"], moved, fr.pred_actor)

    def _real_actor(self, info, fr: ML.Frame, t):
        """The true real actor at frame t: the clip's own, or in a collide episode another clip's
        actor (the clip/time a mismatch would use) moved on the ground so that its pelvis is
        ``info["gap"]`` m from the reference pelvis, ``info["angle"]`` off its heading.
        -> (22, 3)"""
        if self.cfg.collide_prob <= 0:   # static: no collide episodes, nothing to compute
            return fr.actor
        lib = self.lib
        other_t = info["pred_t0"] + (t - info["start"])
        donor = lib.actor[ML.frame_index(lib, info["pred_clip"], other_t)]
        yaw = R.quat_mul(R.quat_conj(heading_quat_inv(fr.global_quats[0])),
                         R.yaw_to_quat(info["angle"]))
        fwd = R.quat_rotate(yaw, jnp.array([1.0, 0.0, 0.0], jnp.float32))
        target = fr.joints[0] + info["gap"] * fwd
        moved = donor + jnp.array([1.0, 1.0, 0.0]) * (target - donor[0])
        return jnp.where(info["collide"], moved, fr.actor)

    def _actor_obs(self, info, fr: ML.Frame, t, key):
        """(observed real actor = true one + noise, predicted actor, true real actor), each
        (22, 3)."""
        true, pred = self._real_actor(info, fr, t), self._pred_actor(info, fr, t)
        if self.cfg.absent_prob > 0:   # static: without it no episode hides its actor
            true = jnp.where(info["absent"], self.absent_actor, true)
            pred = jnp.where(info["absent"], self.absent_actor, pred)
        noise = self.cfg.actor_noise_std * jax.random.normal(key, (NJ, 3))
        return true + noise, pred, true

    def _present(self, info, fr: ML.Frame):
        """() bool: the episode's clip has an actor and the episode does not hide it."""
        return fr.present & ~info["absent"]

    def reset_to(self, rng, clip, start) -> brax_base.State:
        """Reset onto (clip, start) of the library. rng: key; clip, start: () int."""
        lib, cfg = self.lib, self.cfg
        k_mis, k_clip, k_noise, k_next, k_col = jax.random.split(rng, 5)
        fr = ML.frame(lib, clip, start)
        pclip, pt0 = ML.sample(lib, k_clip)
        kc1, kc2, kc3 = jax.random.split(k_col, 3)
        collide = (jax.random.uniform(kc1) < cfg.collide_prob) & fr.present & lib.present[pclip]
        absent = (jax.random.uniform(jax.random.fold_in(rng, 1)) < cfg.absent_prob) & fr.present
        collide = collide & ~absent
        lo, hi = (float(g) for g in cfg.collide_gap)
        info = dict(clip=jnp.asarray(clip, jnp.int32), start=jnp.asarray(start, jnp.int32),
                    t=jnp.asarray(start, jnp.int32),
                    mismatch=(jax.random.uniform(k_mis) < cfg.mismatch_prob) & ~collide,
                    collide=collide, absent=absent,
                    gap=jax.random.uniform(kc2, (), jnp.float32, lo, hi),
                    angle=jax.random.uniform(kc3, (), jnp.float32, -cfg.collide_angle,
                                             cfg.collide_angle),
                    pred_clip=pclip, pred_t0=pt0, success=jnp.ones(()), rng=k_next,
                    prev_action=jnp.zeros(H.NUM_ACTUATORS))
        real, pred, true = self._actor_obs(info, fr, info["t"], k_noise)
        present = self._present(info, fr)
        # clearance: a reset stands on the reference already moved clear of the actor
        shift0 = clearance_target(cfg, fr.joints, real, pred, present)
        fr = shifted(fr, shift0)
        qpos = H.qpos_from_pose(fr.local_quats, fr.joints[0])
        qvel = jnp.concatenate([fr.root_vel, fr.root_angvel_local, fr.hinge_vel])
        data = mjx.make_data(self.mx).replace(qpos=qpos, qvel=qvel,
                                              ctrl=H.hinge_targets(fr.local_quats))
        if cfg.reset_kinematics:
            data = self._refresh(data)
            sim = kinematics_of(data, cfg.scale)
        else:  # no forward pass yet: velocities of the reference the humanoid is placed on
            sim = kinematics_of(data, cfg.scale)
            sim = Kinematics(sim.joints, sim.quats, fr.joint_vel, fr.joint_angvel)
        obs, info = self._obs({**info, "shift": shift0}, sim, real, pred, present)
        info = {**info, "shift_first": info["shift"]}
        zero = jnp.zeros(())
        metrics = dict(tracking_error_mm=1000.0 * jnp.mean(jnp.linalg.norm(sim.joints - fr.joints,
                                                                           axis=-1)),
                       success=jnp.ones(()), fail=zero, mpjpe_mm_per_step=zero,
                       actor_contacts=actor_contacts(sim.joints, true, cfg.contact_distance),
                       r_phc=zero, w=zero, r_root=zero, action_rate=zero, foot_slip=zero)
        return brax_base.State(pipeline_state=data, obs=obs, reward=zero, done=zero,
                               metrics=metrics, info=info)

    def _obs(self, info, sim, real, pred, present):
        """(observation with goal ref[t+1], info with ``shift`` the clearance shift (3,) of that
        goal). info["shift"] comes in as frame t's; real, pred: (22, 3) observed actors at t."""
        goal = ML.frame(self.lib, info["clip"], info["t"] + 1)
        shift = clearance_step(self.cfg, info["shift"], goal.joints, real, pred, present)
        obs = observation(sim, shifted(goal, shift), real, pred, present)
        return obs, {**info, "shift": shift}

    def reset(self, rng) -> brax_base.State:
        k1, k2 = jax.random.split(rng)
        clip, start = ML.sample(self.lib, k1, self.cfg.start_min_remaining,
                                self.cfg.sample_by_frames, self.cfg.solo_share, self.clip_weights)
        return self.reset_to(k2, clip, start)

    def step(self, state: brax_base.State, action) -> brax_base.State:
        cfg, lib, info = self.cfg, self.lib, state.info
        t = info["t"] + 1
        ref = shifted(ML.frame(lib, info["clip"], t), info["shift"])
        data = state.pipeline_state
        action = jnp.clip(action, -1.0, 1.0)
        data = data.replace(ctrl=control(cfg, data, ref, action))
        if cfg.root_assist > 0:   # static: the training-only assist's target, the ref pelvis
            data = data.replace(
                mocap_pos=data.mocap_pos.at[0].set(ref.joints[0].astype(data.mocap_pos.dtype)),
                mocap_quat=data.mocap_quat.at[0].set(
                    ref.global_quats[0].astype(data.mocap_quat.dtype)))
        data = jax.lax.fori_loop(0, cfg.substeps, lambda _, d: mjx.step(self.mx, d), data)
        power = jnp.sum(jnp.abs(data.actuator_force * data.qvel[6:]))
        sim = kinematics_of(data, cfg.scale)
        k_noise, k_next = jax.random.split(info["rng"])
        info = {**info, "t": t, "rng": k_next}
        real, pred, true = self._actor_obs(info, ref, t, k_noise)   # one noisy capture per frame
        present = self._present(info, ref)
        reward, parts = reward_terms(sim, ref, real, pred, true[0], present, power, cfg)
        rate = action_rate_penalty(action, info["prev_action"])
        reward = reward - cfg.action_rate_weight * rate
        slip, _ = foot_slip(sim, cfg)
        if cfg.slip_weight > 0:   # static
            reward = reward - cfg.slip_weight * slip

        mean_d = jnp.mean(jnp.linalg.norm(sim.joints - ref.joints, axis=-1))
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        fail = failed(sim.joints, ref.joints, cfg, parts["w"]) | ~finite
        at_end = t >= lib.lengths[info["clip"]] - 1
        done = (fail | at_end).astype(jnp.float32)
        success = info["success"] * (mean_d <= cfg.eval_threshold) * finite
        info = {**info, "success": success.astype(jnp.float32)}

        obs, info = self._obs(info, sim, real, pred, present)
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        if cfg.restart_on_done:   # the wrapper puts the first pipeline_state/obs back: match them
            ends = (done > 0) | (t - info["start"] >= cfg.episode_length)
            info = {**info, "t": jnp.where(ends, info["start"], t),
                    "success": jnp.where(ends, 1.0, info["success"]).astype(jnp.float32),
                    "prev_action": jnp.where(ends, 0.0, action),
                    "shift": jnp.where(ends, info["shift_first"], info["shift"])}
        else:
            info = {**info, "prev_action": action}
        reward = jnp.where(finite, reward, 0.0)
        metrics = dict(state.metrics)   # keep keys wrappers added (Brax's EvalWrapper: reward)
        metrics.update(tracking_error_mm=1000.0 * mean_d, success=success.astype(jnp.float32),
                       fail=fail.astype(jnp.float32), mpjpe_mm_per_step=1000.0 * mean_d,
                       actor_contacts=actor_contacts(sim.joints, true, cfg.contact_distance),
                       r_phc=parts["r_phc"], w=parts["w"], r_root=parts["r_root"], action_rate=rate,
                       foot_slip=slip)
        return state.replace(pipeline_state=data, obs=obs, reward=reward, done=done,
                             metrics=metrics, info=info)

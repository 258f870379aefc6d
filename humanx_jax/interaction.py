"""The one jit-compiled interaction step: planner + tracker + MJX humanoid, as a pure function.

    state, out = system.step(params, state, actor_frame, text_embedding)

``system`` (:class:`InteractionSystem`) holds the static pieces -- the :class:`Planner`, the
tracker's Brax networks, the MJX model, the tracking-env config, ``replan_every``, physics on or
off -- and ``step`` closes over them, so ``jax.jit(system.step)`` compiles once and never
retraces (``system.step_jit`` is that function; ``system.traces`` counts its traces).
``params`` is the dict ``{"planner", "stats", "tracker"}`` of :meth:`InteractionSystem.params`.

Per call (frame ``n = state.t``; the actor frame that arrives is frame n):

1. **Replan** (:meth:`InteractionSystem.replan` under ``lax.cond``) when ``n >= h`` and ``(n - h) %
   replan_every == 0``: the planner (``Planner.sample_window``, batch 1) sees the last h frames of
   the real actor and of the reactor (frames n-h .. n-1; in physics mode the *simulated* reactor)
   and plans frames n .. n+k-1 of both people. The plan's reactor rotations (local; joint 0 global)
   become the tracking reference (:func:`reference_from_plan`): forward kinematics with the
   humanoid's own bone offsets (``skeleton.rest_offsets(scale)``) from the plan's pelvis, the
   lowest corner of the model's foot boxes put on the floor as ``envs.motion_lib`` does for clips,
   velocities by forward finite differences inside the plan -- so the reference is what the tracker
   was trained on. Plan i samples its noise with ``fold_in(state.rng, i)`` (as ``OnlinePlanner``'s
   window i, so the kinematic mode with ``replan_every = k`` is Algorithm 1 exactly); a non-finite
   plan is replaced by holding the current target (``plan_bad``).
2. **Target**: the reference frame for n (``plan[n - plan_start]``, held at the plan's last
   frame if it runs out). **Warm-up**: before h actor frames exist there is no plan; the
   reactor stands the planner checkpoint's ``skeleton.warmup_distance`` in front of the first
   actor frame, facing it (``skeleton.warmup_pose``) and the tracker holds that pose.
3. **Physics** (``use_physics=True``; :meth:`TrackerPhysics.track`): observation
   ``envs.tracking.observation(sim, goal=ref[n], real actor, predicted actor, present)``, where the
   humanoid is at frame n-1 and the actors are those of frame n-1 (as in training, where the
   observation pairs the humanoid with the actor of its own frame); deterministic policy action;
   ``ctrl = pd_targets(qpos[7:], ref[n], action_scale * clip(action))``; ``env_cfg.substeps`` MJX
   steps (``lax.fori_loop``). With ``env_cfg.clear_margin`` > 0 (the actor-aware tracker) ref[n]
   is first moved on the ground clear of the real actor (``envs.clearance``; the shift is
   ``state.shift``), exactly as ``envs.tracking.TrackingEnv`` moves it in training and
   ``eval.tracking``. The simulated joints are the reactor of frame n (in warm-up the
   humanoid's own standing pose, pelvis at ``humanoid.standing_root_height``).
   ``use_physics=False``: the reactor is the kinematic plan frame (the same code path without the
   tracker; for evaluation against the physics rows).
4. **Failure** (physics): non-finite qpos/qvel, the pelvis more than ``fall_drop`` (0.4 m x
   scale) below the reference's, or the mean joint distance to the reference above
   ``fail_distance`` (0.5 m, PHC's evaluation rule) resets the humanoid to the standing pose at
   the last good reactor's pelvis (ground position and heading; 0.5 mm into the floor,
   ``PLACE_LIFT``), zero velocity; ``out["reset"]`` flags it and ``state.events`` counts it. The
   output is never NaN (a non-finite actor frame is replaced by the previous one and flagged
   ``actor_bad``).
5. Append the actor, the predicted actor and the reactor of frame n to the histories.
6. **Robot** (``InteractionSystem(robot=humanx_jax.robot.RobotReactor())``, kinematic only): the
   reactor of frame n is put on the Unitree H1 by one warm-started IK step (the scene fixed at
   the interaction's first frame; ``RobotReactor``), inside the same compiled step; the outputs
   ``robot_qpos``, ``robot_keypoints``, ``robot_actor`` (the actor in the robot's scene) and
   ``robot_error``. ``humanx serve --robot h1`` is this step at 30 Hz.

Batched rollouts for sweeps: :meth:`InteractionSystem.rollout` runs B interactions of T frames
(``lax.scan`` over frames of ``jax.vmap(step)`` over interactions). The frame counter and the
plan start are the same for every interaction, so they stay unbatched inside the ``vmap`` and the
replan ``lax.cond`` stays a real branch (a batched predicate would turn it into a select that
runs the planner on every frame). Use it from eval/ like this::

    planner, p_params, stats, _ = humanx_jax.planner.checkpoint.load_planner(planner_dir)
    tracker = humanx_jax.policy.load_tracker(tracker_dir)
    system = InteractionSystem(planner, tracker_physics(tracker), replan_every=10)
    params = system.params(p_params, stats, tracker.params)
    out = system.rollout_jit(params, actor (B, T, 22, 3), text (B, E), has_text (B,), rng)
    out["reactor"]  # (B, T, 22, 3) simulated reactor; out["plan"] the kinematic plan frames

(:func:`load_interaction` does the loading, shipped checkpoints by default, and returns the
prompt embedder too.) ``use_physics=False`` gives the kinematic rows from the same code.

**The two halves.** ``step`` is :meth:`InteractionSystem.replan` (the planner: state -> a new
:class:`Plan`) under the replan ``lax.cond``, then :meth:`InteractionSystem.track_frame` (one
frame given a plan: steps 2-5 above). The batch rollout calls both inside its ``lax.scan``; a
live loop runs ``replan_jit`` in its planner thread and ``track_frame_jit`` at 30 Hz, so that
the live reactor is the reactor measured here (``humanx_jax.live.loop``).

Shapes: h = ``planner.h`` (20), k = ``planner.k`` (40), E = the text embedding size.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.config import DEFAULT_REPLAN_EVERY
from humanx_jax.planner.model import Planner

from envs import humanoid as H
from envs import motion_lib as ML
from envs import tracking as T

NJ = S.NUM_JOINTS
FPS = S.FPS
FLOOR_SHIFT_MAX = 0.15      # m: a plan's floor correction is clipped to +-this (garbage plans)


# --------------------------------------------------------------------------------------------
# References (motion_lib.Frame pytrees, with or without a leading frame axis)
def _standing_quats(yaw):
    """Local rotations of the relaxed standing pose facing ``yaw`` (jnp). yaw: () -> (22, 4)."""
    q = jnp.asarray(ML.standing_local_quats(0.0))
    return q.at[0].set(R.yaw_to_quat(jnp.asarray(yaw, jnp.float32)))


# The humanoid is placed this far (m) above a standing reference at the start and after a reset:
# negative, 0.5 mm into the floor. Standing exactly on z = 0, each sole's floor contact sits on
# the solver's on/off boundary, so rounding decides whether it acts in the first substep:
# programs that round differently (the per-frame live loop and the scanned rollout, on an AMD
# EPYC) then parted by 5-16 cm one frame after a reset. 0.5 mm in, every sole contact is active
# from the first substep in both, and they agree to ~1e-6 m in qpos. 2 mm above the floor did
# the same for that pair but the landing bounced the standing body by up to 4 cm.
PLACE_LIFT = -0.0005


def standing_reference(xy, yaw, scale: float) -> ML.Frame:
    """The humanoid's standing pose (soles on z = 0) at pelvis ground position ``xy`` (2,),
    facing ``yaw`` (), zero velocities, as one reference frame (actor fields: zeros)."""
    q = _standing_quats(yaw)
    root = jnp.concatenate([jnp.asarray(xy, jnp.float32),
                            jnp.full((1,), H.standing_root_height(scale), jnp.float32)])
    pos, glob = S.forward_kinematics(q, root, S.rest_offsets(scale))
    z3 = jnp.zeros((NJ, 3), jnp.float32)
    return ML.Frame(joints=pos, local_quats=q, global_quats=R.quat_normalize(glob),
                    joint_vel=z3, joint_angvel=z3, root_vel=jnp.zeros(3),
                    root_angvel_local=jnp.zeros(3),
                    hinge_vel=jnp.zeros(H.NUM_HINGES), actor=z3, pred_actor=z3,
                    present=jnp.asarray(True))


def _fd(x):
    """Forward difference along axis 0 times FPS, last row repeated. (k, ...) -> (k, ...)."""
    d = (x[1:] - x[:-1]) * FPS
    return jnp.concatenate([d, d[-1:]], 0)


def reference_from_plan(reactor, reactor_rot, scale: float, floor: bool = True) -> ML.Frame:
    """Tracking reference of a planned reactor (what envs.motion_lib computes for a clip).

    reactor: (k, 22, 3) planned joints (only the pelvis, row 0, is used: the root);
    reactor_rot: (k, 22, 4) planned local rotations (joint 0 global).
    Joints and global rotations are forward kinematics with the humanoid's bone offsets
    (``skeleton.rest_offsets(scale)``), so the reference is reachable by the model; ``floor``:
    the whole plan is shifted vertically so the lowest corner of the model's foot boxes in its
    10th-percentile frame is on z = 0, as envs.motion_lib does (the shift clipped to
    +-FLOOR_SHIFT_MAX). Velocities: forward differences (frame t -> t+1, the
    last frame repeats the previous one's), angular velocities from consecutive rotations.
    -> Frame with a leading k axis (actor fields: zeros; present True).
    """
    rot = R.quat_normalize(jnp.asarray(reactor_rot, jnp.float32))
    root = jnp.asarray(reactor, jnp.float32)[:, 0]
    pos, glob = S.forward_kinematics(rot, root, S.rest_offsets(scale))
    if floor:
        low = ML.lowest_sole_z(pos, glob, scale)
        lim = FLOOR_SHIFT_MAX * scale
        shift = jnp.clip(jnp.percentile(low, 10.0), -lim, lim)
        pos = pos - jnp.array([0.0, 0.0, 1.0]) * shift
    glob = R.quat_normalize(glob)
    nxt = lambda x: jnp.concatenate([x[1:], x[-1:]], 0)  # noqa: E731
    ang_w = R.quat_to_axis_angle(R.quat_mul(nxt(glob), R.quat_conj(glob))) * FPS
    ang_w = jnp.concatenate([ang_w[:-1], ang_w[-2:-1]], 0)
    ang_l = R.quat_to_axis_angle(R.quat_mul(R.quat_conj(rot[:, 0]), nxt(rot[:, 0]))) * FPS
    ang_l = jnp.concatenate([ang_l[:-1], ang_l[-2:-1]], 0)
    hinge_vel = H.hinge_velocities(H.hinge_targets(rot), FPS)
    k = rot.shape[0]
    z3 = jnp.zeros((k, NJ, 3), jnp.float32)
    return ML.Frame(joints=pos, local_quats=rot, global_quats=glob, joint_vel=_fd(pos),
                    joint_angvel=ang_w, root_vel=_fd(pos[:, 0]), root_angvel_local=ang_l,
                    hinge_vel=hinge_vel.astype(jnp.float32),
                    actor=z3, pred_actor=z3, present=jnp.ones((k,), bool))


def warmup_xy_yaw(actor_frame, distance: float = S.WARMUP_DISTANCE):
    """``skeleton.warmup_placement``: (xy (2,), yaw ()) of the waiting reactor. actor_frame:
    (22, 3)."""
    return S.warmup_placement(actor_frame, distance)


def warmup_joints(actor_frame, scale: float, distance: float = S.WARMUP_DISTANCE):
    """The planner-side warm-up pose (``skeleton.warmup_pose``). actor_frame: (22, 3) ->
    (22, 3)."""
    return S.warmup_pose(actor_frame, scale, distance)


def _select(pred, a, b):
    """Pytree where(pred, a, b) with a scalar predicate."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(pred, x, y), a, b)


def _index(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _push(hist, x):
    """Drop the oldest frame of ``hist`` (h, ...) and append ``x`` (...)."""
    return jnp.concatenate([hist[1:], x[None]], 0)


# --------------------------------------------------------------------------------------------
# The tracker + physics
@dataclasses.dataclass(frozen=True, eq=False)
class TrackerPhysics:
    """The MJX humanoid driven by the tracker policy: static pieces and one pure ``track``.

    networks: the tracker's Brax PPO networks (``humanx_jax.policy.make_networks``);
    env_cfg: the ``envs.tracking.EnvConfig`` the tracker was trained with (scale, action_scale,
    solver iterations); fall_drop / fail_distance: the failure rule (module docstring).
    """

    networks: object
    env_cfg: T.EnvConfig = T.EnvConfig()
    fall_drop: float = 0.4
    fail_distance: float = 0.5

    def __post_init__(self):
        _ = self.mx, self.template  # build the static pieces outside any trace

    @property
    def scale(self) -> float:
        return float(self.env_cfg.scale)

    @cached_property
    def mj_model(self):
        return T.sim_model(self.env_cfg)

    @cached_property
    def mx(self):
        return mjx.put_model(self.mj_model)

    @cached_property
    def template(self):
        """A fresh mjx.Data (every field finite) to reset from."""
        with jax.ensure_compile_time_eval():
            return mjx.make_data(self.mx)

    def data_at(self, ref: ML.Frame):
        """mjx.Data of the humanoid placed on ``ref`` (one frame) at rest (zero velocity),
        raised by ``PLACE_LIFT`` (negative: 0.5 mm into the floor; see there)."""
        root = ref.joints[0] + jnp.array([0.0, 0.0, PLACE_LIFT], ref.joints.dtype)
        qpos = H.qpos_from_pose(ref.local_quats, root).astype(self.template.qpos.dtype)
        return self.template.replace(qpos=qpos, ctrl=H.hinge_targets(ref.local_quats)
                                     .astype(self.template.ctrl.dtype))

    def joints(self, data):
        """Joint positions (22, 3) of an mjx.Data (forward kinematics of its qpos)."""
        return T.kinematics_of(data, self.scale).joints

    def track(self, tracker_params, data, ref: ML.Frame, actor_obs, pred_obs, fallback, shift):
        """One control step toward ``ref``; resets on failure.

        tracker_params: (normalizer, policy, value) of the policy; data: mjx.Data of the
        humanoid at frame n-1; ref: the reference Frame of frame n; actor_obs, pred_obs: (22, 3)
        real and predicted actor joints (world); fallback: (22, 3) the last good reactor pose
        (finite), whose pelvis ground position and heading a reset stands on; shift: (3,) the
        clearance shift (``envs.clearance``) of frame n-1's reference (zeros when
        ``env_cfg.clear_margin`` is 0: off).
        Returns (data, joints (22, 3) simulated reactor of frame n, info dict: reset () bool,
        nonfinite () bool, fell () bool, error () m mean joint distance to the (moved) ref
        before a reset, shift (3,) frame n's clearance shift).
        """
        from humanx_jax.policy import act

        cfg = self.env_cfg
        new_shift = T.clearance_step(cfg, shift, ref.joints, actor_obs, pred_obs,
                                     jnp.asarray(True))
        ref = T.shifted(ref, new_shift)
        sim = T.kinematics_of(data, self.scale)
        obs = T.observation(sim, ref, actor_obs, pred_obs, jnp.asarray(True))
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        action = act(self.networks, tracker_params, obs)
        action = jnp.where(jnp.isfinite(action), action, 0.0)
        data = data.replace(ctrl=T.control(cfg, data, ref, action))
        data = jax.lax.fori_loop(0, cfg.substeps, lambda _, d: mjx.step(self.mx, d), data)
        joints = self.joints(data)
        finite = (jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
                  & jnp.all(jnp.isfinite(joints)))
        err = jnp.mean(jnp.linalg.norm(joints - ref.joints, axis=-1))
        fell = joints[0, 2] < ref.joints[0, 2] - self.fall_drop * self.scale
        fail = ~finite | fell | ~(err <= self.fail_distance)
        xy, yaw = fallback[0, :2], S.heading_yaw(fallback)
        safe = self.data_at(standing_reference(xy, yaw, self.scale))
        data = _select(fail, safe, data)
        joints = jnp.where(fail, self.joints(safe), joints)
        info = dict(reset=fail, nonfinite=~finite, fell=fell & finite,
                    error=jnp.where(finite, err, jnp.inf), shift=new_shift)
        return data, joints, info


# --------------------------------------------------------------------------------------------
@struct.dataclass
class Plan:
    """One plan of the planner (a pytree): what :meth:`InteractionSystem.replan` returns and
    :meth:`InteractionSystem.track_frame` follows."""

    reactor: jax.Array         # (k, 22, 3) the planner's reactor joints
    actor: jax.Array           # (k, 22, 3) the predicted actor
    ref: ML.Frame              # the plan as tracking reference (leading k axis)
    start: jax.Array           # () int32 frame of the plan's frame 0 (-1: no plan yet)
    count: jax.Array           # () int32 plans made so far in this interaction (this one incl.)
    bad: jax.Array             # () int32 of those, non-finite plans replaced by a hold


@struct.dataclass
class InteractionState:
    """Everything one interaction carries from frame to frame (a pytree)."""

    actor_hist: jax.Array      # (h, 22, 3) real actor, frames t-h .. t-1
    pred_hist: jax.Array       # (h, 22, 3) predicted actor used for those frames
    reactor_hist: jax.Array    # (h, 22, 3) reactor output (simulated in physics mode)
    plan: Plan                 # the plan frame t-1 followed (the warm-up hold before any)
    warm_ref: ML.Frame         # warm-up reference (standing, facing the first actor frame)
    warm_joints: jax.Array     # (22, 3) the planner-side warm-up pose
    data: object               # mjx.Data of the humanoid (the reactor's frame t-1)
    last_good: jax.Array       # (22, 3) last reactor output (always finite)
    t: jax.Array               # () int32 frames received so far
    events: jax.Array          # () int32 physics resets so far
    rng: jax.Array             # PRNG key; plan i samples with fold_in(rng, i)
    shift: jax.Array           # (3,) the tracker's clearance shift of frame t-1 (physics)
    robot: object = None       # robot.RobotState of the robot reactor (zeros () without one)

    @property
    def plan_start(self):
        return self.plan.start

    @property
    def replans(self):
        return self.plan.count

    @property
    def bad_plans(self):
        return self.plan.bad


@dataclasses.dataclass(frozen=True, eq=False)
class InteractionSystem:
    """Static pieces of the interaction step (see the module docstring).

    planner: the Planner (h, k, denoiser); physics: TrackerPhysics, or None for a kinematic-only
    system; replan_every: frames between plan starts; use_physics: False runs the kinematic path
    (output = plan frame) even when ``physics`` is given; scale: body scale of the reactor
    (default: the tracker's); guidance: classifier-free guidance weight (default: the planner
    config's); compiler_options: passed to ``jax.jit`` of the jitted entry points
    (e.g. ``{"xla_backend_optimization_level": "0"}`` for quicker compiles in tests);
    robot: a ``humanx_jax.robot.RobotReactor`` (the Unitree H1): every frame's reactor is also
    put on the robot (one warm-started IK step inside the step; ``out["robot_*"]``), kinematic
    only (no H1 tracker in the step yet: not with ``use_physics``).
    """

    planner: Planner
    physics: TrackerPhysics | None = None
    replan_every: int = DEFAULT_REPLAN_EVERY
    use_physics: bool = True
    scale: float | None = None
    guidance: float | None = None
    compiler_options: dict | None = None
    robot: object = None

    def __post_init__(self):
        if self.replan_every < 1:
            raise ValueError(f"replan_every must be >= 1, got {self.replan_every}")
        if self.robot is not None and self.use_physics:
            raise ValueError(f"the {self.robot.name} robot follows the kinematic plan (no H1 "
                             "tracker in the interaction step yet): use_physics=False")
        if self.use_physics and self.physics is None:
            raise ValueError("a physics interaction needs a tracker (TrackerPhysics)")
        object.__setattr__(self, "traces", 0)

    # ---------------------------------------------------------------- static facts
    @property
    def h(self) -> int:
        return self.planner.h

    @property
    def k(self) -> int:
        return self.planner.k

    @property
    def body_scale(self) -> float:
        if self.scale is not None:
            return float(self.scale)
        return self.physics.scale if self.physics is not None else 1.0

    @property
    def text_dim(self) -> int:
        return int(self.planner.cfg.denoiser.text_dim)

    @staticmethod
    def params(planner_params, stats, tracker_params=None) -> dict:
        """The ``params`` pytree of :meth:`step`."""
        return {"planner": planner_params, "stats": stats, "tracker": tracker_params}

    def is_replan_frame(self, n: int) -> bool:
        """Whether frame n starts a plan (host-side mirror of the rule in :meth:`step`)."""
        return n >= self.h and (n - self.h) % self.replan_every == 0

    # ---------------------------------------------------------------- state
    def init_state(self, actor_frame, rng) -> InteractionState:
        """State before frame 0. actor_frame: (22, 3) the first actor frame (the warm-up pose
        faces it); rng: PRNG key. Pure (jit/vmap)."""
        a0 = jnp.asarray(actor_frame, jnp.float32)
        scale = self.body_scale
        dist = S.warmup_distance(self.planner.cfg)
        xy, yaw = warmup_xy_yaw(a0, dist)
        warm_ref = standing_reference(xy, yaw, scale)
        warm = warmup_joints(a0, scale, dist)
        h, k = self.h, self.k
        rep = lambda x, n: jnp.broadcast_to(x, (n,) + x.shape)  # noqa: E731
        reactor0 = warm_ref.joints if self.use_physics else warm
        if self.physics is not None:
            data = self.physics.data_at(warm_ref)
        else:
            data = jnp.zeros(())
        none = Plan(reactor=rep(warm, k), actor=rep(a0, k),
                    ref=jax.tree_util.tree_map(lambda x: rep(x, k), warm_ref),
                    start=jnp.int32(-1), count=jnp.int32(0), bad=jnp.int32(0))
        return InteractionState(
            actor_hist=rep(a0, h), pred_hist=rep(a0, h), reactor_hist=rep(reactor0, h),
            plan=none, warm_ref=warm_ref, warm_joints=warm, data=data,
            last_good=reactor0, t=jnp.int32(0), events=jnp.int32(0), rng=rng,
            shift=jnp.zeros(3, jnp.float32),
            robot=jnp.zeros(()) if self.robot is None else self.robot.start(reactor0))

    # ---------------------------------------------------------------- the two halves
    def replan(self, params, state: InteractionState, text_embedding, has_text) -> Plan:
        """The planner half: a plan of frames t .. t+k-1 from the histories (frames t-h ..
        t-1) of ``state``. Pure; jit/vmap freely.

        params: :meth:`params` dict; text_embedding: (E,); has_text: () 1/0. Plan i (i =
        ``state.plan.count``) samples its noise with ``fold_in(state.rng, i)`` (as
        ``OnlinePlanner``'s window i). A non-finite plan is replaced by holding the current
        target still (counted in ``Plan.bad``). -> the new :class:`Plan` (``start = state.t``).
        """
        s, old = state, state.plan
        text = jnp.asarray(text_embedding, jnp.float32)
        has = jnp.asarray(has_text, jnp.float32)
        key = jax.random.fold_in(s.rng, old.count)
        out = self.planner.sample_window(params["planner"], params["stats"], s.reactor_hist[None],
                                         s.actor_hist[None], text[None], has[None], key,
                                         guidance=self.guidance)
        reactor, actor, rot = out["reactor"][0], out["actor"][0], out["reactor_rot"][0]
        ok = (jnp.all(jnp.isfinite(reactor)) & jnp.all(jnp.isfinite(rot))
              & jnp.all(jnp.isfinite(actor)))
        ref = reference_from_plan(jnp.where(ok, reactor, 0.0), jnp.where(ok, rot, 1.0),
                                  self.body_scale)
        k = self.k
        cur = _select(old.start >= 0,
                      _index(old.ref, jnp.clip(s.t - old.start, 0, k - 1)), s.warm_ref)
        zero = jnp.zeros_like
        cur = cur.replace(joint_vel=zero(cur.joint_vel), joint_angvel=zero(cur.joint_angvel),
                          root_vel=zero(cur.root_vel),
                          root_angvel_local=zero(cur.root_angvel_local),
                          hinge_vel=zero(cur.hinge_vel))
        rep = lambda x: jnp.broadcast_to(x, (k,) + x.shape)  # noqa: E731
        hold = (rep(s.reactor_hist[-1]), rep(s.actor_hist[-1]), jax.tree_util.tree_map(rep, cur))
        plan_reactor, plan_actor, plan_ref = _select(ok, (reactor, actor, ref), hold)
        # start does not depend on the plan's values: it stays unbatched under rollout's vmap
        return Plan(reactor=plan_reactor, actor=plan_actor, ref=plan_ref, start=s.t,
                    count=old.count + 1, bad=old.bad + (~ok).astype(jnp.int32))

    def track_frame(self, params, state: InteractionState, plan: Plan, actor_frame):
        """The tracker half: one frame (n = ``state.t``) of the interaction following ``plan``.
        Pure; jit/vmap freely. The batch step calls it; a live loop calls it per tick.

        params: :meth:`params` dict; plan: the Plan to follow (``state.plan``, or a newer one
        from :meth:`replan`; frame n takes its frame ``n - plan.start``, held at its last);
        actor_frame: (22, 3) the real actor's joints of frame n (world, Z up, metres).
        Returns (state, out) with out as :meth:`step`'s.
        """
        a_in = jnp.asarray(actor_frame, jnp.float32)
        actor_ok = jnp.all(jnp.isfinite(a_in))
        actor = jnp.where(actor_ok, a_in, state.actor_hist[-1])
        n = state.t
        replanned = plan.count > state.plan.count
        plan_bad = plan.bad > state.plan.bad

        has_plan = plan.start >= 0
        age = n - plan.start
        i = jnp.clip(age, 0, self.k - 1)
        ref = _select(has_plan, _index(plan.ref, i), state.warm_ref)
        plan_joints = jnp.where(has_plan, plan.reactor[i], state.warm_joints)
        pred_now = jnp.where(has_plan, plan.actor[i], actor)

        if self.use_physics:
            data, reactor, info = self.physics.track(params["tracker"], state.data, ref,
                                                     state.actor_hist[-1], state.pred_hist[-1],
                                                     state.last_good, state.shift)
            qpos = data.qpos
            reset, shift = info["reset"], info["shift"]
        else:
            data, reactor, reset = state.data, plan_joints, jnp.asarray(False)
            shift = state.shift
            qpos = jnp.zeros(7 + H.NUM_HINGES, jnp.float32)
        good = jnp.all(jnp.isfinite(reactor))
        reactor = jnp.where(good, reactor, state.last_good)
        events = state.events + reset.astype(jnp.int32)
        robot, robot_out = state.robot, {}
        if self.robot is not None:
            robot, r = self.robot.step(state.robot, reactor, actor)
            robot_out = {f"robot_{k}": v for k, v in r.items()}
        state = state.replace(
            actor_hist=_push(state.actor_hist, actor), pred_hist=_push(state.pred_hist, pred_now),
            reactor_hist=_push(state.reactor_hist, reactor), plan=plan, data=data,
            last_good=reactor, t=n + 1, events=events, shift=shift, robot=robot)
        out = dict(reactor=reactor, plan=plan_joints, target=ref.joints, pred_actor=pred_now,
                   qpos=qpos.astype(jnp.float32), replanned=replanned, plan_bad=plan_bad,
                   warmup=~has_plan,
                   reset=reset, actor_bad=~actor_ok, plan_exhausted=has_plan & (age >= self.k),
                   plan_age=jnp.where(has_plan, age, -1).astype(jnp.int32), events=events,
                   error=jnp.mean(jnp.linalg.norm(reactor - ref.joints, axis=-1)),
                   **robot_out)
        return state, out

    # ---------------------------------------------------------------- the step
    def step(self, params, state: InteractionState, actor_frame, text_embedding, has_text=None):
        """One frame of the interaction: :meth:`replan` when frame n = ``state.t`` starts a plan
        (``lax.cond``), then :meth:`track_frame`. Pure; jit/vmap freely.

        params: :meth:`params` dict; state: InteractionState; actor_frame: (22, 3) the real
        actor's joints of this frame (world, Z up, metres); text_embedding: (E,) prompt
        embedding (zeros: no prompt); has_text: () 1/0, default: any non-zero embedding.
        Returns (state, out) with out: reactor (22, 3) the reactor of this frame (simulated,
        or the plan frame when physics is off), plan (22, 3) the kinematic plan frame (the
        planner's joints; the warm-up pose before the first plan), target (22, 3) the tracking
        reference joints, pred_actor (22, 3), qpos (70,) (physics; zeros otherwise),
        replanned, plan_bad, warmup, reset, actor_bad, plan_exhausted () bool, plan_age ()
        int32 (frames since the plan's frame 0; -1 before the first plan), events () int32
        (resets so far), error () m (mean joint distance reactor - target); with a robot also
        robot_qpos (26,), robot_keypoints (K, 3), robot_error () m, robot_bad () bool,
        robot_actor (22, 3) (the actor in the robot's scene), robot_scene_factor ()
        (``humanx_jax.robot.RobotReactor.step``: the reactor of this frame on the robot).
        """
        object.__setattr__(self, "traces", self.traces + 1)   # counts traces (jit compiles)
        text = jnp.asarray(text_embedding, jnp.float32)
        has = (jnp.any(text != 0.0) if has_text is None else jnp.asarray(has_text) > 0)
        has = has.astype(jnp.float32)
        n = state.t
        due = (n >= self.h) & ((n - self.h) % self.replan_every == 0)
        plan = jax.lax.cond(due, lambda s: self.replan(params, s, text, has), lambda s: s.plan,
                            state)
        return self.track_frame(params, state, plan, actor_frame)

    @cached_property
    def step_jit(self):
        """``jax.jit(self.step)``: compiled once; pass float32 arrays (``has_text`` positional,
        e.g. ``jnp.float32(1)``) -- a weak-typed argument (``jnp.full(shape, nan)``, a Python
        float) is a different signature and compiles again."""
        return jax.jit(self.step, compiler_options=self.compiler_options)

    @cached_property
    def init_jit(self):
        return jax.jit(self.init_state, compiler_options=self.compiler_options)

    @cached_property
    def replan_jit(self):
        """``jax.jit(self.replan)`` (the live planner thread's call)."""
        return jax.jit(self.replan, compiler_options=self.compiler_options)

    @cached_property
    def track_frame_jit(self):
        """``jax.jit(self.track_frame)`` (the live loop's 30 Hz call)."""
        return jax.jit(self.track_frame, compiler_options=self.compiler_options)

    # ---------------------------------------------------------------- batched rollouts
    @staticmethod
    def _axes(state: InteractionState):
        """vmap axes of a batch of states: 0 everywhere except the shared frame counter and
        plan start (unbatched, so the replan lax.cond keeps a scalar predicate)."""
        axes = jax.tree_util.tree_map(lambda _: 0, state)
        return axes.replace(t=None, plan=axes.plan.replace(start=None))

    def rollout(self, params, actor_seq, text, has_text, rng):
        """B interactions of T frames, all starting at frame 0.

        actor_seq: (B, T, 22, 3) real actor joints; text: (B, E) embeddings; has_text: (B,)
        1/0; rng: one PRNG key (split per interaction), or (B, 2) one key per interaction (the
        key ``init_state`` gets). Pure; jit it (or use rollout_jit).
        Returns the per-frame outputs of :meth:`step` stacked as (B, T, ...) (the frame
        axis second) plus ``total_events`` (B,) physics resets and ``total_replans`` (B,) plans
        made in each interaction.
        """
        actor_seq = jnp.asarray(actor_seq, jnp.float32)
        b = actor_seq.shape[0]
        keys = rng if jnp.ndim(rng) == 2 else jax.random.split(rng, b)
        s0 = jax.vmap(self.init_state)(actor_seq[:, 0], keys)
        s0 = s0.replace(t=s0.t[0], plan=s0.plan.replace(start=s0.plan.start[0]))
        axes = self._axes(s0)
        vstep = jax.vmap(self.step, in_axes=(None, axes, 0, 0, 0), out_axes=(axes, 0))
        text = jnp.asarray(text, jnp.float32)
        has_text = jnp.asarray(has_text, jnp.float32)

        def body(s, a_t):
            return vstep(params, s, a_t, text, has_text)

        s_end, outs = jax.lax.scan(body, s0, jnp.swapaxes(actor_seq, 0, 1))
        outs = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), outs)
        outs["total_events"] = s_end.events
        outs["total_replans"] = s_end.replans
        return outs

    @cached_property
    def rollout_jit(self):
        return jax.jit(self.rollout, compiler_options=self.compiler_options)

    # ---------------------------------------------------------------- host helpers
    def run(self, params, actor, text, has_text=None, rng=None):
        """One interaction over a whole actor sequence on the host, frame by frame through
        :attr:`step_jit` (what a live loop does). actor: (T, 22, 3); text: (E,).
        -> dict of NumPy arrays (T, ...)."""
        actor = jnp.asarray(actor, jnp.float32)
        rng = jax.random.PRNGKey(0) if rng is None else rng
        state = self.init_jit(actor[0], rng)
        has = jnp.asarray(np.any(np.asarray(text) != 0) if has_text is None else has_text,
                          jnp.float32)
        text = jnp.asarray(text, jnp.float32)
        outs = []
        for t in range(actor.shape[0]):
            state, out = self.step_jit(params, state, actor[t], text, has)
            outs.append(out)
        return {k: np.stack([np.asarray(o[k]) for o in outs]) for k in outs[0]}


# --------------------------------------------------------------------------------------------
def tracker_physics(tracker, **kw) -> TrackerPhysics:
    """TrackerPhysics of a loaded ``humanx_jax.policy.Tracker``."""
    env = dict(tracker.env_config)
    fields = {f.name for f in dataclasses.fields(T.EnvConfig)}
    unknown = sorted(set(env) - fields)
    if unknown:
        raise ValueError(f"tracker checkpoint: unknown env settings {unknown}")
    cfg = T.EnvConfig(**env)
    if int(tracker.meta.get("obs_size", T.OBS_SIZE)) != T.OBS_SIZE:
        raise ValueError(f"tracker checkpoint: observation size {tracker.meta.get('obs_size')} "
                         f"does not match this code's {T.OBS_SIZE}")
    if int(tracker.meta.get("action_size", H.NUM_ACTUATORS)) != H.NUM_ACTUATORS:
        raise ValueError(f"tracker checkpoint: action size {tracker.meta.get('action_size')} "
                         f"!= the humanoid's {H.NUM_ACTUATORS}")
    return TrackerPhysics(tracker.networks, cfg, **kw)


def load_interaction(planner_path=None, tracker_path=None,
                     replan_every: int = DEFAULT_REPLAN_EVERY, physics: bool = True,
                     compiler_options=None, guidance=None,
                     contact_guidance: float | dict | None = None):
    """(InteractionSystem, params, embed) from checkpoint folders.

    planner_path: planner checkpoint (default: the shipped one); tracker_path: tracker
    checkpoint (default: the shipped one; required when ``physics``); embed: prompt ->
    (E,) text embedding (``TextEncoder.embed`` of the planner's encoder); contact_guidance:
    the planner's contact guidance step (``planner.contact``; None: the checkpoint's, 0: off)
    or a dict of its fields (``planner.checkpoint.load_planner``).
    """
    from pathlib import Path

    from humanx_jax import checkpoint as ckpt
    from humanx_jax.planner.checkpoint import load_planner, prompt_embedder
    from humanx_jax.policy import load_tracker

    path = Path(planner_path) if planner_path else ckpt.default_planner_path()
    planner, p_params, stats, _ = load_planner(path, contact_guidance=contact_guidance)
    tracker = None
    if physics or tracker_path:
        tpath = Path(tracker_path) if tracker_path else ckpt.default_tracker_path()
        if not tpath.exists():
            raise FileNotFoundError(f"no tracker checkpoint at {tpath}")
        tracker = load_tracker(tpath)
    phys = tracker_physics(tracker) if tracker is not None else None
    system = InteractionSystem(planner, phys, replan_every=int(replan_every),
                               use_physics=bool(physics), compiler_options=compiler_options,
                               guidance=guidance)
    embed = prompt_embedder(planner)
    params = system.params(p_params, stats, None if tracker is None else tracker.params)
    return system, params, embed

"""The live loop's physics reactor: :class:`PhysicsStepper`, a ``loop.ReactorStepper`` that drives
the MJX humanoid with the tracker policy, through the same jit-compiled
:meth:`humanx_jax.interaction.TrackerPhysics.track` as the batch interaction step.

The live loop hands the stepper one target pose per frame (the plan frame for that instant,
cross-faded after a plan switch; joint positions only) and the actor as received. The stepper
turns the target into a tracking reference frame the way the interaction step does for a plan --
local rotations by inverse kinematics (``data.ik.rotations_from_positions``), forward kinematics
with the humanoid's bone offsets from the target's pelvis, the floor correction (here a running
estimate: an exponential average of the reference's lowest foot-box corner height, time constant
``FLOOR_TAU`` frames, clipped like the plan's) -- with velocities by backward finite differences
against the previous frame's reference (the loop gives no future frames). The real actor is the
observation's actor and, as the loop keeps no predicted actor per frame, its predicted actor too.
Failures (non-finite state, a fall, 0.5 m from the target) reset the humanoid to standing at its
last good pose, counted in :attr:`PhysicsStepper.events`; the output is never NaN.
"""

from __future__ import annotations

import threading

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import motion_lib as ML
from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.interaction import (FLOOR_SHIFT_MAX, TrackerPhysics, standing_reference,
                                    tracker_physics)

FLOOR_TAU = 30.0   # frames: time constant of the running floor estimate


@struct.dataclass
class StepperState:
    data: object              # mjx.Data of the humanoid
    prev_joints: jax.Array    # (22, 3) previous reference joints
    prev_glob: jax.Array      # (22, 4) previous reference global rotations
    prev_target: jax.Array    # (22, 3) previous (finite) target
    floor: jax.Array          # () running lowest foot-box corner height of the reference (m)
    last_good: jax.Array      # (22, 3) last output (finite)
    first: jax.Array          # () bool: no previous reference yet
    events: jax.Array         # () int32 resets


def reference_from_target(target, prev_joints, prev_glob, floor, first, scale: float):
    """One tracking reference frame from a target pose. target: (22, 3) joints; prev_joints
    (22, 3), prev_glob (22, 4): the previous reference (for backward differences); floor: ()
    running lowest foot-box corner height (motion_lib.lowest_sole_z); first: () bool.
    -> (Frame, new floor ())."""
    from humanx_jax.data.ik import rotations_from_positions

    rot = rotations_from_positions(target)
    pos, glob = S.forward_kinematics(rot, target[0], S.rest_offsets(scale))
    glob = R.quat_normalize(glob)
    low = ML.lowest_sole_z(pos[None], glob[None], scale)[0]
    a = 1.0 / FLOOR_TAU
    floor = jnp.where(first, low, (1.0 - a) * floor + a * low)
    shift = jnp.clip(floor, -FLOOR_SHIFT_MAX * scale, FLOOR_SHIFT_MAX * scale)
    pos = pos - jnp.array([0.0, 0.0, 1.0]) * shift
    fps = ML.FPS
    vel = jnp.where(first, 0.0, (pos - prev_joints) * fps)
    dq = R.quat_mul(glob, R.quat_conj(prev_glob))
    ang = jnp.where(first, 0.0, R.quat_to_axis_angle(dq) * fps)
    z3 = jnp.zeros_like(pos)
    ref = ML.Frame(joints=pos, local_quats=rot, global_quats=glob, joint_vel=vel,
                   joint_angvel=ang, root_vel=vel[0], root_angvel_local=jnp.zeros(3),
                   hinge_vel=jnp.zeros(63), actor=z3, pred_actor=z3, present=jnp.asarray(True))
    return ref, floor


class PhysicsStepper:
    """``ReactorStepper`` backed by the tracker and MJX (see the module docstring).

    physics: TrackerPhysics (``interaction.tracker_physics(load_tracker(path))``);
    tracker_params: its (normalizer, policy, value); compiler_options: for ``jax.jit``.
    ``reset(reactor (22, 3))`` stands the humanoid at that pose's pelvis and heading;
    ``step(target (22, 3), actor (22, 3)) -> (22, 3)`` the simulated reactor of the frame.
    """

    name = "physics"

    def __init__(self, physics: TrackerPhysics, tracker_params, compiler_options=None):
        self.physics = physics
        self.params = tracker_params
        self._lock = threading.Lock()
        self._step = jax.jit(self._pure_step, compiler_options=compiler_options)
        self._reset = jax.jit(self._pure_reset, compiler_options=compiler_options)
        self.state: StepperState | None = None
        self.events = 0
        self.frames = 0

    # ------------------------------------------------------------------ pure pieces
    def _pure_reset(self, reactor):
        scale = self.physics.scale
        ref = standing_reference(reactor[0, :2], S.heading_yaw(reactor), scale)
        return StepperState(data=self.physics.data_at(ref), prev_joints=ref.joints,
                            prev_glob=ref.global_quats, prev_target=reactor, floor=jnp.zeros(()),
                            last_good=ref.joints, first=jnp.asarray(True),
                            events=jnp.int32(0))

    def _pure_step(self, params, st: StepperState, target, actor):
        ok_t = jnp.all(jnp.isfinite(target))
        target = jnp.where(ok_t, target, st.prev_target)
        ok_a = jnp.all(jnp.isfinite(actor))
        actor = jnp.where(ok_a, actor, st.last_good + jnp.array([100.0, 0.0, 0.0]))
        ref, floor = reference_from_target(target, st.prev_joints, st.prev_glob, st.floor,
                                           st.first, self.physics.scale)
        data, joints, info = self.physics.track(params, st.data, ref, actor, actor, st.last_good)
        good = jnp.all(jnp.isfinite(joints))
        joints = jnp.where(good, joints, st.last_good)
        st = StepperState(data=data, prev_joints=ref.joints, prev_glob=ref.global_quats,
                          prev_target=target, floor=floor, last_good=joints,
                          first=jnp.asarray(False),
                          events=st.events + info["reset"].astype(jnp.int32))
        return st, joints, info["reset"]

    # ------------------------------------------------------------------ ReactorStepper
    def reset(self, reactor: np.ndarray) -> None:
        r = np.asarray(reactor, np.float32)
        if r.shape != (S.NUM_JOINTS, 3) or not np.isfinite(r).all():
            r = np.asarray(S.standing_pose(), np.float32)
        with self._lock:
            self.state = self._reset(jnp.asarray(r))

    def step(self, target: np.ndarray, actor: np.ndarray) -> np.ndarray:
        with self._lock:
            if self.state is None:
                self.state = self._reset(jnp.asarray(target, jnp.float32))
            self.state, joints, reset = self._step(self.params, self.state,
                                                   jnp.asarray(target, jnp.float32),
                                                   jnp.asarray(actor, jnp.float32))
            out = np.asarray(joints)
            self.frames += 1
            self.events += int(reset)
        return out

    def warm_up(self) -> None:
        """Compile the step (one throw-away frame) so the first live frame is not late."""
        pose = np.asarray(S.standing_pose(), np.float32)
        self.reset(pose)
        self.step(pose, pose + np.array([S.WARMUP_DISTANCE, 0.0, 0.0], np.float32))
        self.state, self.events, self.frames = None, 0, 0


def load_stepper(tracker_path, compiler_options=None) -> PhysicsStepper:
    """A PhysicsStepper from a tracker checkpoint folder."""
    from humanx_jax.policy import load_tracker

    tracker = load_tracker(tracker_path)
    return PhysicsStepper(tracker_physics(tracker), tracker.params, compiler_options)


def stepper_for(physics: bool | None, tracker) -> PhysicsStepper | None:
    """``humanx serve``'s stepper from ``--physics/--no-physics`` and ``--tracker``: a compiled
    PhysicsStepper, or None for the kinematic reactor (with a one-line note when that is
    because no tracker exists)."""
    from humanx_jax.checkpoint import default_tracker_path, use_physics

    on, path = use_physics(physics, tracker)
    if not on:
        if physics is None:
            print(f"note: no tracker checkpoint ({default_tracker_path()}); the reactor is the "
                  "kinematic plan (pass --tracker PATH for physics)", flush=True)
        return None
    print(f"compiling the physics tracker ({path}; once, ~1 min) ...", flush=True)
    st = load_stepper(path)
    st.warm_up()
    return st

"""The live loop's robot reactor (``humanx serve --robot h1``): the planned human reactor frame of
every 30 Hz tick put on the Unitree H1 by one warm-started inverse-kinematics step.

Per interaction (a new actor, a calibration change: ``LiveLoop.restart``) the robot starts at
the interaction's first reactor frame, the warm-up pose (the reactor standing in front of the
actor): :func:`robot_start` (``envs.retarget.online_start``) fixes the **scene** there -- the
centre at that pelvis' ground point, the scene factor (the robot/person leg-length ratio) by
which the horizontal pelvis path and the actor are scaled about it, the lift that puts the
standing ankles at the robot's ankle height -- and solves that frame from a cold start
(``config.iters_first`` iterations). Each tick :func:`robot_step` (``envs.retarget.online_step``)
scales the tick's reactor frame (``envs.retarget.online_scaling``: its bones by the
robot/person ratios of its own segment lengths, its pelvis height by its own leg-length ratio,
the scene as fixed) and runs ``config.iters`` Gauss-Newton iterations warm-started from the
previous frame's solution, with the temporal and planted-sole terms of the batch retargeting
(the same functions as ``humanx react --robot h1``'s; with a clip's own fixed scaling the steps
reproduce ``envs.retarget.retarget`` of the clip, tested).

Why this split. ``humanx react --robot h1`` (``robot.retarget_reaction``) takes the whole
scaling from the whole planned clip (median bone lengths, the 10th percentile of the ankle
heights), which a stream does not have. The scene has to be fixed once, so that neither the
robot's world nor the actor scaled into it jumps; the warm-up pose is the reactor's body
standing, what those statistics estimate. But the planner's reactor does not keep the warm-up
pose's size: with the shipped planner on the built-in handshake its bones grow by 10-20 % over
the first seconds and drift by ~5 % after. Fixing the proportions at the start too left the
robot 45 mm (mean keypoint error) from targets it cannot reach (the pelvis too high for its
legs); measured per frame, 11 mm (600 live frames of that planner on the handshake actor).
The **actor** is moved with the scene as ``react --robot h1`` moves it
(``envs.h1_tracking.scale_actor``: by the scene factor about the first reactor pelvis' ground
point), so the robot stays at the planned distance from the person it reacts to; the frames
carry that scaled actor next to the robot (``robot.actor``) and the unscaled one in ``actor``.

No trained H1 policy ships, so the robot is kinematic (``robot.KINEMATIC_NOTE``): its reaction is
the retargeted qpos. A frame's robot is never NaN: a non-finite solve keeps the previous frame's
solution (``robot_nan`` in the loop's statistics).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs import h1
from envs import retarget as RT
from humanx_jax import robot as RB

# Segments the viewer draws between the robot's keypoints (envs.retarget.KEYPOINT_NAMES).
LINKS: tuple[tuple[str, str], ...] = (
    ("pelvis", "L_hip"), ("pelvis", "R_hip"), ("L_hip", "R_hip"),
    ("L_hip", "L_knee"), ("L_knee", "L_ankle"), ("R_hip", "R_knee"), ("R_knee", "R_ankle"),
    ("pelvis", "L_shoulder"), ("pelvis", "R_shoulder"), ("L_shoulder", "R_shoulder"),
    ("L_shoulder", "L_elbow"), ("L_elbow", "L_wrist"),
    ("R_shoulder", "R_elbow"), ("R_elbow", "R_wrist"),
)


class RobotState(NamedTuple):
    """What the robot carries from tick to tick (a pytree): the online retargeting state
    (``envs.retarget.OnlineRetarget``: the stream's scaling and the last solution) and the last
    good qpos (26,)."""

    retarget: RT.OnlineRetarget
    qpos: jax.Array


def robot_start(kin, config, reactor) -> RobotState:
    """The robot at an interaction's first reactor frame. Pure (jit).
    kin: ``envs.retarget.Kinematics``; config: ``envs.retarget.RetargetConfig`` (static);
    reactor: (22, 3) the first reactor frame (the warm-up pose: standing)."""
    rt = RT.online_start(reactor, kin, config)
    return RobotState(rt, RT.pose_qpos(rt.ik.pose))


def robot_step(kin, config, state: RobotState, reactor):
    """One tick of the robot. Pure (jit). reactor: (22, 3) the tick's (finite) reactor frame.
    -> (state, out): qpos (26,) the robot's pose, keypoints (K, 3) its keypoints (world),
    error () m the mean distance of those to the scaled reactor's keypoints, bad () bool (a
    non-finite solve, replaced by the previous frame's)."""
    rt, qpos, target = RT.online_step(state.retarget, reactor, kin, config)
    ok = jnp.all(jnp.isfinite(qpos))
    rt = jax.tree_util.tree_map(lambda new, old: jnp.where(ok, new, old), rt, state.retarget)
    qpos = jnp.where(ok, qpos, state.qpos)
    kp = RT.keypoints_from_qpos(kin, qpos)
    err = jnp.mean(jnp.linalg.norm(kp - target, axis=-1))
    return RobotState(rt, qpos), dict(qpos=qpos, keypoints=kp, error=err, bad=~ok)


@dataclasses.dataclass(frozen=True, eq=False)
class LiveRobot:
    """The robot of a live loop: name, the retargeting settings (``RetargetConfig``; its
    ``iters`` are the Gauss-Newton iterations per tick) and ``jax.jit`` options (tests)."""

    name: str = "h1"
    config: RT.RetargetConfig = RT.RetargetConfig()
    compiler_options: dict | None = None

    @functools.cached_property
    def kinematics(self):
        return RT.default_kinematics()

    @functools.cached_property
    def start_jit(self):
        """``jax.jit`` of :func:`robot_start` (reactor (22, 3) float32 -> RobotState)."""
        return jax.jit(functools.partial(robot_start, self.kinematics, self.config),
                       compiler_options=self.compiler_options)

    @functools.cached_property
    def step_jit(self):
        """``jax.jit`` of :func:`robot_step` ((state, reactor (22, 3) float32) -> (state, out));
        compiled once (in ``LiveLoop.warm_up``), never retraced."""
        return jax.jit(functools.partial(robot_step, self.kinematics, self.config),
                       compiler_options=self.compiler_options)

    def describe(self) -> dict:
        """The ``hello`` message's ``robot`` object (PROTOCOL.md)."""
        index = {n: i for i, n in enumerate(RT.KEYPOINT_NAMES)}
        return {"name": self.name, "mode": "kinematic", "note": RB.KINEMATIC_NOTE,
                "keypoint_names": list(RT.KEYPOINT_NAMES), "hinge_names": list(h1.JOINT_NAMES),
                "links": [[index[a], index[b]] for a, b in LINKS],
                "iters_per_frame": int(self.config.iters)}

    def warm_up(self, reactor) -> None:
        """Compile :attr:`start_jit` and :attr:`step_jit` on ``reactor`` (22, 3)."""
        r = jnp.asarray(reactor, jnp.float32)
        jax.block_until_ready(self.step_jit(self.start_jit(r), r))


class RobotTrack:
    """The robot of one live interaction on the host side: the device state and the scene (the
    first reactor frame, whose pelvis ground point the scene is scaled about, and the scene
    factor). ``LiveLoop`` starts one at an interaction's first frame and drops it on a
    restart."""

    def __init__(self, robot: LiveRobot, reactor: np.ndarray):
        from envs.h1_tracking import scale_actor   # (brax: imported only with a robot)

        self._scale_actor = scale_actor
        r = jnp.asarray(reactor, jnp.float32)
        self.robot = robot
        self.state = robot.start_jit(r)
        self.first = np.asarray(reactor, np.float32)[None]                # (1, 22, 3)
        self.scene_factor = float(self.state.retarget.scaling.root[0])

    def step(self, reactor: np.ndarray, actor: np.ndarray) -> tuple[dict, bool]:
        """One tick. reactor, actor: (22, 3) finite. -> (the frame's ``robot`` object as arrays:
        qpos (26,), keypoints (K, 3), actor (22, 3) scaled with the scene, error m,
        scene_factor; whether the solve was non-finite)."""
        self.state, out = self.robot.step_jit(self.state, jnp.asarray(reactor, jnp.float32))
        out = jax.device_get(out)
        scaled = self._scale_actor(np.asarray(actor, np.float32)[None], self.first,
                                   self.scene_factor)[0]
        frame = {"qpos": np.asarray(out["qpos"], np.float32),
                 "keypoints": np.asarray(out["keypoints"], np.float32), "actor": scaled,
                 "error": float(out["error"]), "scene_factor": self.scene_factor}
        return frame, bool(out["bad"])


def robot_for(name: str | None, physics: bool | None = None,
              tracker: str | None = None) -> LiveRobot | None:
    """``humanx serve``'s robot from ``--robot`` (``human``: None, the simulated/kinematic
    person). ValueError for an unknown name (``robot.check_robot``) or a physics option given
    with the robot (no H1 tracking policy ships: the live robot is kinematic);
    FileNotFoundError without the H1 model (``robot.check_model``)."""
    if name in (None, "human"):
        return None
    RB.check_robot(name)
    if physics or tracker:
        raise ValueError(f"--robot {name} is served kinematic ({RB.KINEMATIC_NOTE}): "
                         "--physics/--tracker drive the human reactor; leave them out")
    RB.check_model()
    print(f"robot: {RB.KINEMATIC_NOTE} -- each frame the planned human reactor is retargeted "
          f"onto the {name.upper()} (warm-started IK)", flush=True)
    return LiveRobot(name)

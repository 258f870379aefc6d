"""The live loop's robot reactor (``humanx serve --robot h1``): the planned human reactor frame of
every 30 Hz tick put on the Unitree H1 by one warm-started inverse-kinematics step.

The step itself is ``humanx_jax.robot.RobotReactor`` inside the interaction's compiled frame
function (``InteractionSystem(robot=...).track_frame``; one jit call per tick for the reactor
and the robot). Per interaction (a new actor, a calibration change: ``LiveLoop.restart``) the
robot starts at the interaction's first reactor frame, the warm-up pose (the reactor standing in
front of the actor): ``envs.retarget.online_start`` fixes the **scene** there -- the centre at
that pelvis' ground point, the scene factor (the robot/person leg-length ratio) by which the
horizontal pelvis path and the actor are scaled about it, the lift that puts the standing
ankles at the robot's ankle height -- and solves that frame from a cold start
(``config.iters_first`` iterations). Each tick ``envs.retarget.online_step`` scales the tick's
reactor frame (``envs.retarget.online_scaling``: its bones by the robot/person ratios of its
own segment lengths, its pelvis height by its own leg-length ratio, the scene as fixed) and
runs ``config.iters`` Gauss-Newton iterations warm-started from the previous frame's solution,
with the temporal and planted-sole terms of the batch retargeting (the same functions as
``humanx react --robot h1``'s; with a clip's own fixed scaling the steps reproduce
``envs.retarget.retarget`` of the clip, tested).

Why this split. ``humanx react --robot h1`` (``robot.retarget_reaction``) takes the whole
scaling from the whole planned clip (median bone lengths, the 10th percentile of the ankle
heights), which a stream does not have. The scene has to be fixed once, so that neither the
robot's world nor the actor scaled into it jumps; the warm-up pose is the reactor's body
standing, what those statistics estimate. But the planner's reactor does not keep the warm-up
pose's size: with the shipped planner on the built-in handshake its bones grow by 10-20 % over
the first seconds and drift by ~5 % after. Fixing the proportions at the start too left the
robot 45 mm (mean keypoint error) from targets it cannot reach (the pelvis too high for its
legs); measured per frame, 11 mm (600 live frames of that planner on the handshake actor).
The **actor** is moved with the scene as ``react --robot h1`` moves it (by the scene factor
about the first reactor pelvis' ground point), so the robot stays at the planned distance from
the person it reacts to; the frames carry that scaled actor next to the robot
(``robot.actor``) and the unscaled one in ``actor``.

The live robot is kinematic (``robot.KINEMATIC_NOTE``): its reaction is the retargeted qpos.
(The shipped H1 policy, ``react --robot h1 --physics``, is not in the live loop: it tracks only
about half of the held-out clips.) A frame's robot is never NaN: a non-finite solve keeps the
previous frame's solution (``robot_nan`` in the loop's statistics).

This module: the viewer's ``LINKS``, the ``hello`` message's :func:`describe` and ``serve``'s
:func:`robot_for`.
"""

from __future__ import annotations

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


def describe(robot: RB.RobotReactor) -> dict:
    """The ``hello`` message's ``robot`` object (PROTOCOL.md) of a ``RobotReactor``."""
    index = {n: i for i, n in enumerate(RT.KEYPOINT_NAMES)}
    return {"name": robot.name, "mode": "kinematic", "note": RB.KINEMATIC_NOTE,
            "keypoint_names": list(RT.KEYPOINT_NAMES), "hinge_names": list(h1.JOINT_NAMES),
            "links": [[index[a], index[b]] for a, b in LINKS],
            "iters_per_frame": int(robot.config.iters)}


def robot_for(name: str | None, physics: bool | None = None,
              tracker: str | None = None) -> RB.RobotReactor | None:
    """``humanx serve``'s robot from ``--robot`` (``human``: None, the simulated/kinematic
    person). ValueError for an unknown name (``robot.check_robot``) or a physics option given
    with the robot (the live robot is kinematic);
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
    return RB.RobotReactor(name)

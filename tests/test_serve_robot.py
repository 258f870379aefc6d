"""The robot as the reactor of the interaction step and of ``humanx serve --robot h1``: the
reactor put on the Unitree H1 every frame (humanx_jax.robot.RobotReactor on envs/retarget.py's
online retargeting), in the vmapped rollout, in the live loop, through the real server and its
WebSocket frames, in ``humanx bench serve``, and the CLI's errors.

Real IK (envs/retarget.py's Gauss-Newton over the H1's kinematic tree, jit-compiled), real
planner (configs/tiny.yaml, fresh weights: every plan is "keep standing", tests/physics_utils),
real WebSocket server on 127.0.0.1. The moving-reactor checks run the online steps on a built-in
clip's reactor. Reads Unitree's MJCF (../shared/models/unitree_h1, $HUMANX_H1_DIR or the
meshless copy envs/unitree_h1).
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from websockets.sync.client import connect

from envs import h1

try:
    h1.model_dir()
except FileNotFoundError as e:  # pragma: no cover - the shared folder is there in CI
    pytest.skip(f"no H1 model: {e}", allow_module_level=True)

from envs import retarget as RT  # noqa: E402
from envs.h1_tracking import scale_actor  # noqa: E402
from humanx_jax import robot as RB  # noqa: E402
from humanx_jax.live.loop import LiveLoop, LoopConfig, frame_json  # noqa: E402
from humanx_jax.interaction import InteractionSystem  # noqa: E402
from humanx_jax.live.robot import LINKS, robot_for  # noqa: E402
from humanx_jax.live.server import LiveServer, start_in_thread  # noqa: E402
from humanx_jax.live.sources import FileSource, StreamSource  # noqa: E402
from tests.physics_utils import OPT0, standing_pair, tiny_planner  # noqa: E402
from tests.test_live import Reader, _strict  # noqa: E402  (bounded reads, NaN-strict JSON)

T = 24
LIMITS = h1.joint_range(RT.default_model())          # (19, 2)


def _inside_limits(qpos) -> bool:
    q = np.asarray(qpos)[..., 7:]
    return bool(np.all((q >= LIMITS[:, 0] - 1e-5) & (q <= LIMITS[:, 1] + 1e-5)))


@jax.jit
def _scaled_frame(first_reactor, reactor):
    j0 = first_reactor[None]
    start = RT.scaling_of(j0, RT.scale_for(j0), j0[0, 0, :2])
    return RT.apply_scaling(reactor, RT.online_scaling(start, reactor))[RT.KEYPOINT_JOINTS]


def _scaled_keypoints(first_reactor, reactor):
    """The reactor's keypoint joints at the robot's size (what the live robot fits): the scene
    fixed at the interaction's first reactor frame (22, 3), the proportions of each frame of
    ``reactor`` (T, 22, 3) its own. -> (T, 13, 3)."""
    first = jnp.asarray(first_reactor, jnp.float32)
    return np.stack([np.asarray(_scaled_frame(first, jnp.asarray(r, jnp.float32)))
                     for r in reactor])


def _limb_alignment(keypoints, joints):
    """Cosines between the robot's limb directions (thigh, shank, upper arm, forearm of both
    sides, from its keypoints (..., 13, 3)) and the person's (joints (..., 22, 3)): a check of
    the pose that does not go through the retargeting's scaling. -> (..., 8)."""
    kp_pairs = [(1, 3), (3, 5), (2, 4), (4, 6), (7, 9), (9, 11), (8, 10), (10, 12)]
    joints_pairs = [(1, 4), (4, 7), (2, 5), (5, 8), (16, 18), (18, 20), (17, 19), (19, 21)]
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    kp, j = np.asarray(keypoints), np.asarray(joints)
    a = unit(np.stack([kp[..., b, :] - kp[..., c, :] for c, b in kp_pairs], -2))
    b = unit(np.stack([j[..., e, :] - j[..., d, :] for d, e in joints_pairs], -2))
    return (a * b).sum(-1)


class _Jitted:
    """A RobotReactor's start and step, jit-compiled (at OPT0) for the direct checks."""

    def __init__(self, robot):
        self.reactor, self.kinematics, self.config = robot, robot.kinematics, robot.config
        self.start_jit = jax.jit(robot.start, compiler_options=OPT0)
        self.step_jit = jax.jit(robot.step, compiler_options=OPT0)


@pytest.fixture(scope="module")
def robot():
    r = RB.RobotReactor()
    assert r.config.iters == RT.RetargetConfig().iters          # the batch retargeting's
    return r


@pytest.fixture(scope="module")
def jitted(robot):
    return _Jitted(robot)


@pytest.fixture(scope="module")
def online():
    """The tiny planner; its loop functions compile once (the loop test) and are shared by
    every loop of this module (``live.loop._system``)."""
    from humanx_jax.planner.online import OnlinePlanner

    planner, params, stats = tiny_planner(history=4, future=8)
    zero = np.zeros(planner.cfg.denoiser.text_dim, np.float32)
    return OnlinePlanner(planner, params, stats, lambda prompt: zero)


@pytest.fixture(scope="module")
def moving_reactor():
    from humanx_jax.data import synth

    # frames 30-53: the reactor steps in (pelvis 0.38 m) and reaches out (wrist 0.48 m)
    return np.asarray(synth.generate_clip("handshake", 7).reactor.joints[30:30 + T], np.float32)


# ------------------------------------------------------------------ the IK step itself

def test_online_steps_are_the_batch_retargeting_and_track_a_moving_reactor(jitted,
                                                                          moving_reactor):
    """With the clip's own fixed scaling the per-frame steps reproduce envs.retarget.retarget
    of the clip (the same solver, not a second IK); as live (the scene fixed at frame 0, the
    proportions per frame) the robot follows a moving reactor inside the joint limits."""
    import functools

    robot = jitted
    j = jnp.asarray(moving_reactor)
    batch = RT.retarget_fn().lower(j).compile(OPT0)(j)
    sc = RT.scaling_of(j, RT.scale_for(j), j[0, 0, :2])             # the clip's statistics
    kw = dict(kin=robot.kinematics, config=robot.config)
    start = jax.jit(functools.partial(RT.online_start, **kw)).lower(
        j[0], scaling=sc).compile(OPT0)
    step = jax.jit(functools.partial(RT.online_step, **kw, adapt=False)).lower(
        start(j[0], scaling=sc), j[0]).compile(OPT0)
    state, qs = start(j[0], scaling=sc), []
    for t in range(T):
        state, q, _ = step(state, j[t])
        qs.append(q)
    np.testing.assert_allclose(np.stack(qs), np.asarray(batch.qpos), atol=1e-4)

    # live
    state = robot.start_jit(j[0])
    qpos, kp, err = [], [], []
    for t in range(T):
        state, out = robot.step_jit(state, j[t], j[T - 1 - t])
        qpos.append(out["qpos"])
        kp.append(out["keypoints"])
        err.append(float(out["error"]))
    qpos, kp = np.asarray(qpos), np.asarray(kp)
    assert np.isfinite(qpos).all() and _inside_limits(qpos)
    np.testing.assert_allclose(np.linalg.norm(qpos[:, 3:7], axis=-1), 1.0, atol=1e-5)
    want = _scaled_keypoints(j[0], j)
    dist = np.linalg.norm(kp - want, axis=-1).mean(-1)              # (T,) m
    np.testing.assert_allclose(dist, err, atol=1e-4)                # the reported error is it
    assert dist.max() < 0.04 and dist.mean() < 0.025, dist
    assert np.linalg.norm(kp[-1, 0] - kp[0, 0]) > 0.25              # the reactor moved: it too
    cos = _limb_alignment(kp, moving_reactor)                       # limbs point the same way
    assert np.median(cos) > 0.97 and cos.min() > 0.8, cos.min()
    # the actor (here the reversed reactor) moved with the scene of frame 0
    np.testing.assert_allclose(out["actor"], scale_actor(moving_reactor[None, 0], moving_reactor,
                                                         float(out["scene_factor"]))[0],
                               atol=1e-5)
    assert robot.step_jit._cache_size() == 1                        # one compile for all


def test_a_non_finite_solve_keeps_the_last_robot(jitted, moving_reactor):
    robot = jitted
    j = jnp.asarray(moving_reactor)
    state, out = robot.step_jit(robot.start_jit(j[0]), j[0], j[0])
    bad_state, bad = robot.step_jit(state, jnp.full((22, 3), jnp.nan, jnp.float32), j[0])
    assert bool(bad["bad"]) and not bool(out["bad"])
    np.testing.assert_array_equal(np.asarray(bad["qpos"]), np.asarray(out["qpos"]))
    assert np.isfinite(np.asarray(bad["keypoints"])).all()
    _, again = robot.step_jit(bad_state, j[1], j[1])                # and carries on
    assert not bool(again["bad"]) and np.isfinite(np.asarray(again["qpos"])).all()


# ------------------------------------------------------------------ in the interaction step

def test_the_interaction_step_carries_the_robot(online, robot, jitted):
    """InteractionSystem(robot=...): the vmapped rollout puts every frame's reactor on the robot
    inside the step, each interaction in its own scene, exactly as the robot's own steps over
    that reactor do; the robot is kinematic only (refused with physics)."""
    system = InteractionSystem(online.planner, None, replan_every=5, use_physics=False,
                               compiler_options=OPT0, robot=robot)
    params = system.params(online.params, online.stats)
    _, actor, _ = standing_pair(T)
    actors = np.stack([actor, actor + np.array([0.5, -0.3, 0.0], np.float32)])  # (2, T, 22, 3)
    e = online.planner.cfg.denoiser.text_dim
    out = system.rollout_jit(params, actors, np.zeros((2, e), np.float32),
                             np.zeros(2, np.float32), jax.random.PRNGKey(0))
    kp, q = np.asarray(out["robot_keypoints"]), np.asarray(out["robot_qpos"])
    assert kp.shape == (2, T, 13, 3) and q.shape == (2, T, 26)
    assert np.isfinite(kp).all() and _inside_limits(q) and not np.asarray(out["robot_bad"]).any()
    assert np.asarray(out["robot_error"]).max() < 0.03
    for b in range(2):                  # the step's robot = the robot's steps over its reactor
        reactor = jnp.asarray(out["reactor"][b])
        state = jitted.start_jit(reactor[0])
        for t in range(T):
            state, o = jitted.step_jit(state, reactor[t], jnp.asarray(actors[b, t]))
            np.testing.assert_allclose(np.asarray(o["qpos"]), q[b, t], atol=1e-4)
            np.testing.assert_allclose(np.asarray(o["actor"]), out["robot_actor"][b, t],
                                       atol=1e-5)
    # the second interaction happens 0.5 m / -0.3 m away: so does its robot
    np.testing.assert_allclose(kp[1, :, 0, :2] - kp[0, :, 0, :2],
                               np.broadcast_to([0.5, -0.3], (T, 2)), atol=0.02)
    with pytest.raises(ValueError, match="kinematic plan"):
        InteractionSystem(online.planner, None, robot=robot)


# ------------------------------------------------------------------ in the live loop

def test_loop_frames_carry_the_robot_near_the_scaled_reactor(online, robot):
    _, actor, _ = standing_pair(40)
    live = LiveLoop(online, FileSource(actor), config=LoopConfig(replan_every=5), robot=robot)
    live.warm_up()
    now, frames = 1000.0, []
    for i in range(24):
        if live.plan_due():
            assert live.plan_once()
        if i == 16:
            live.restart()                  # a new interaction: the robot starts again
        now += 1 / 30
        frames.append(live.tick(now))
    assert live.counts["plans"] >= 3 and live.counts["robot_nan"] == 0
    first = 0
    for i, f in enumerate(frames):
        if i in (0, 16):
            first = i                       # the interaction's first reactor frame
        r = f["robot"]
        kp, q = r["keypoints"], r["qpos"]
        assert kp.shape == (13, 3) and q.shape == (26,) and r["actor"].shape == (22, 3)
        assert np.isfinite(kp).all() and np.isfinite(q).all() and _inside_limits(q)
        want = _scaled_keypoints(frames[first]["reactor"], f["reactor"][None])[0]
        assert np.linalg.norm(kp - want, axis=-1).mean() < 0.03
        assert _limb_alignment(kp, f["reactor"]).min() > 0.9
        # the actor moved with the scene: scaled about the first reactor pelvis' ground point
        np.testing.assert_allclose(r["actor"], scale_actor(f["actor"][None],
                                                           frames[first]["reactor"][None],
                                                           r["scene_factor"])[0], atol=1e-5)
        _strict(frame_json(f))
    # the robot stands where the (scaled) reactor stands: at the scaled distance from the actor
    last = frames[-1]
    sf = last["robot"]["scene_factor"]
    assert 0.8 < sf < 1.2
    gap = np.linalg.norm(last["robot"]["actor"][0, :2] - last["robot"]["keypoints"][0, :2])
    human_gap = np.linalg.norm(last["actor"][0, :2] - last["reactor"][0, :2])
    assert abs(gap - sf * human_gap) < 0.05, (gap, sf, human_gap)
    # no retracing after warm_up, across frames and a restart
    assert live._track._cache_size() == 1 and live.system.init_jit._cache_size() == 1


def test_robot_needs_the_kinematic_reactor(online, robot):
    with pytest.raises(ValueError, match="kinematic plan"):
        LiveLoop(online, StreamSource(), tracker=object(), robot=robot)


def test_server_hello_and_frames_carry_the_robot(online, robot):
    live = LiveLoop(online, StreamSource(), config=LoopConfig(replan_every=5), robot=robot)
    live.warm_up()
    th = start_in_thread(LiveServer(live))
    try:
        with connect(th.url) as ws:
            hello = _strict(ws.recv(timeout=10))
            info = hello["robot"]
            assert info["name"] == "h1" and info["mode"] == "kinematic"
            assert info["keypoint_names"] == list(RT.KEYPOINT_NAMES)
            assert info["hinge_names"] == list(h1.JOINT_NAMES) and info["note"] == RB.KINEMATIC_NOTE
            assert len(info["links"]) == len(LINKS)
            assert all(0 <= a < 13 and 0 <= b < 13 for a, b in info["links"])
            _, actor, _ = standing_pair(1)
            reader = Reader(ws)
            for i in range(40):
                ws.send(json.dumps({"type": "actor", "t": i / 30.0, "joints": actor[0].tolist()}))
                reader.pump(1 / 30)
            reader.pump(1.0)
            frames = reader.frames
    finally:
        th.close()
    with_robot = [f for f in frames if f["robot"] is not None]
    assert len(with_robot) > 20, len(frames)
    assert all(f["robot"] is None for f in frames if f["actor"] is None)
    kp = np.array([f["robot"]["keypoints"] for f in with_robot])
    q = np.array([f["robot"]["qpos"] for f in with_robot])
    assert kp.shape[1:] == (13, 3) and np.isfinite(kp).all() and _inside_limits(q)
    assert max(f["robot"]["error"] for f in with_robot) < 0.03
    stats = with_robot[-1]["stats"]
    assert stats["robot"] == "h1" and stats["robot_nan"] == 0 and stats["stepper"] == "kinematic"
    # the robot's feet on the floor: its ankles at the H1's standing ankle height
    assert np.abs(kp[:, [5, 6], 2] - RT.robot_ankle_height(RT.default_model())).max() < 0.03


def test_bench_serve_reports_the_robot(online, robot):
    from humanx_jax.bench.serve import run_bench

    _, actor, _ = standing_pair(30)
    res = run_bench(actor, seconds=2.0, replan_every=5, log=lambda *a: None, robot=robot,
                    online=online)
    assert res["robot"] == "h1" and res["robot_frames"] > 30 and res["robot_nan"] == 0
    assert 0 < res["robot_keypoint_error_mm_p50"] < 30 and res["errors"] == 0
    assert np.isfinite(res["frame_ms_p99"]) and res["rate_hz"] > 20


# ------------------------------------------------------------------ the command line

def test_cli_robot_choices_and_errors(capsys, monkeypatch, tmp_path):
    from humanx_jax.cli import ROBOT_CHOICES, build_parser, main

    assert ROBOT_CHOICES == ("human",) + RB.ROBOTS
    ap = build_parser()
    assert ap.parse_args(["serve", "--robot", "h1"]).robot == "h1"
    assert ap.parse_args(["serve"]).robot == "human"
    assert ap.parse_args(["bench", "serve", "--robot", "h1"]).robot == "h1"
    for argv in (["serve", "--robot", "g1"], ["bench", "serve", "--robot", "g1"]):
        with pytest.raises(SystemExit) as e:
            ap.parse_args(argv)
        assert e.value.code == 2
        assert "invalid choice: 'g1'" in capsys.readouterr().err
    assert robot_for("human") is None and robot_for(None) is None
    with pytest.raises(ValueError, match=r"unknown robot 'g1'.*\['h1'\]"):
        robot_for("g1")
    # --physics / --tracker drive the human reactor: refused with the robot, before any loading
    assert main(["serve", "--robot", "h1", "--physics", "--actor", "synthetic"]) == 2
    assert "kinematic robot: the retargeted qpos" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--physics/--tracker"):
        robot_for("h1", tracker="runs/tracker")
    # no H1 model: the folder and the variable named
    monkeypatch.setenv(h1.ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="HUMANX_H1_DIR"):
        robot_for("h1")
    args = argparse.Namespace(host="127.0.0.1", port=0, allow_remote=False, actor="synthetic",
                              text=None, checkpoint=None, seed=0, replan_every=10, fps=None,
                              robot="h1")
    from humanx_jax.live.server import cmd_serve

    with pytest.raises(FileNotFoundError, match=str(tmp_path / "nowhere")):
        cmd_serve(args)

"""Live mode with physics: humanx_jax/live/physics.PhysicsStepper (the tracker + MJX through the
same jit-compiled TrackerPhysics.track as the interaction step) alone and inside the real server,
fed by a real WebSocket client. Planner: a tiny real one (fresh weights: every plan is the
standing pose, see tests/physics_utils); tracker: a random real checkpoint with a zero policy."""

from __future__ import annotations

import json
import time

import jax.numpy as jnp
import numpy as np
import pytest
from websockets.sync.client import connect

from envs import humanoid as H
from envs import motion_lib as ML
from humanx_jax.live.loop import LiveLoop, LoopConfig
from humanx_jax.live.physics import load_stepper
from humanx_jax.live.server import LiveServer, start_in_thread
from humanx_jax.live.sources import StreamSource
from humanx_jax.skeleton import standing_pose
from tests.physics_utils import OPT0, random_tracker, standing_pair, tiny_planner


def _strict(text: str) -> dict:
    def bad(c):
        raise AssertionError(f"non-finite constant {c} in a server message")
    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def stepper(tmp_path_factory):
    path = random_tracker(tmp_path_factory.mktemp("live_physics") / "tracker", zero_policy=True)
    st = load_stepper(path, compiler_options=OPT0)
    st.warm_up()
    return st


@pytest.fixture(scope="module")
def online():
    from humanx_jax.planner.online import OnlinePlanner

    planner, params, stats = tiny_planner(history=4, future=8)
    zero = np.zeros(planner.cfg.denoiser.text_dim, np.float32)
    o = OnlinePlanner(planner, params, stats, lambda prompt: zero)
    LiveLoop(o, StreamSource()).warm_up()
    return o


def test_stepper_holds_a_standing_target_and_survives_faults(stepper):
    want = ML.standing_motion(1, root_xy=(0.4, -0.2), yaw=0.5).joints[0]   # the model's stance
    target = standing_pose((0.4, -0.2), 0.5)             # planner convention (pelvis 2.4 cm up)
    actor = standing_pose((1.6, 0.3), 0.5 + np.pi)
    stepper.reset(target)
    outs = [stepper.step(target, actor) for _ in range(20)]
    assert all(o.shape == (22, 3) and np.isfinite(o).all() for o in outs)
    assert max(np.abs(o - want).max() for o in outs) < 0.04    # the running floor puts it down
    assert stepper.events == 0
    # a NaN target holds the last one; a NaN physics state resets with an event
    out = stepper.step(np.full((22, 3), np.nan, np.float32), actor)
    assert np.isfinite(out).all() and np.abs(out - want).max() < 0.04
    d = stepper.state.data
    stepper.state = stepper.state.replace(data=d.replace(qpos=jnp.full_like(d.qpos, jnp.nan)))
    out = stepper.step(target, actor)
    assert np.isfinite(out).all() and stepper.events == 1
    assert abs(out[0, 2] - H.standing_root_height()) < 1e-3
    np.testing.assert_allclose(out[0, :2], want[0, :2], atol=0.03)
    assert stepper._step._cache_size() == 1                    # no retrace after warm_up


def test_server_streams_the_simulated_reactor(online, stepper):
    live = LiveLoop(online, StreamSource(), stepper=stepper, config=LoopConfig(replan_every=5))
    th = start_in_thread(LiveServer(live))
    frames, errors = [], []
    try:
        with connect(th.url) as ws:
            hello = _strict(ws.recv(timeout=10))
            assert hello["type"] == "hello" and hello["stepper"] == "physics"
            _, actor, _ = standing_pair(1)   # WARMUP_DISTANCE away
            for i in range(75):
                rows = actor[0].tolist()
                if i in (40, 41):
                    rows[5] = None                           # a missing knee now and then
                ws.send(json.dumps({"type": "actor", "t": i / 30.0, "layout": "smpl22",
                                    "up": "z_up", "joints": rows}))
                time.sleep(1 / 30)
                while True:
                    try:
                        m = _strict(ws.recv(timeout=0.001))
                    except TimeoutError:
                        break
                    (frames if m["type"] == "frame" else errors).append(m)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                try:
                    m = _strict(ws.recv(timeout=0.2))
                except TimeoutError:
                    continue
                (frames if m["type"] == "frame" else errors).append(m)
    finally:
        th.close()
    with_actor = [f for f in frames if f["actor"] is not None]
    assert len(with_actor) > 30, len(frames)
    stats = with_actor[-1]["stats"]
    assert stats["stepper"] == "physics" and stats["plans"] > 0 and stats["stepper_nan"] == 0
    reactor = np.array([f["reactor"] for f in with_actor])
    assert np.isfinite(reactor).all()
    # the simulated reactor stands WARMUP_DISTANCE in front of the actor (at the origin), soles on
    # the floor
    assert np.abs(reactor[:, 0, 2] - H.standing_root_height()).max() < 0.04
    assert np.abs(reactor[:, [10, 11], 2]).max() < 0.03
    assert np.abs(reactor[:, 0, :2]).max() < 0.1

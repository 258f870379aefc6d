"""Live mode with physics: the live loop with a tracker (``live.physics.LiveTracker``) runs the
interaction step's jit-compiled ``track_frame`` (tracker + MJX) every tick, alone and inside the
real server fed by a real WebSocket client. Planner: a tiny real one (fresh weights: every plan
is the standing pose, see tests/physics_utils); tracker: a random real checkpoint with a zero
policy. (tests/test_live_interaction.py: the live reactor equals the batch rollout's.)"""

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
from humanx_jax.live.physics import load_live_tracker
from humanx_jax.live.server import LiveServer, start_in_thread
from humanx_jax.live.sources import FileSource, StreamSource
from tests.physics_utils import OPT0, random_tracker, standing_pair, tiny_planner


def _strict(text: str) -> dict:
    def bad(c):
        raise AssertionError(f"non-finite constant {c} in a server message")
    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def tracker(tmp_path_factory):
    path = random_tracker(tmp_path_factory.mktemp("live_physics") / "tracker", zero_policy=True)
    return load_live_tracker(path, compiler_options=OPT0)


@pytest.fixture(scope="module")
def online():
    from humanx_jax.planner.online import OnlinePlanner

    planner, params, stats = tiny_planner(history=4, future=8)
    zero = np.zeros(planner.cfg.denoiser.text_dim, np.float32)
    return OnlinePlanner(planner, params, stats, lambda prompt: zero)


def test_loop_holds_the_standing_plan_and_survives_faults(online, tracker):
    want = ML.standing_motion(1, root_xy=(0.0, 0.0), yaw=0.0).joints[0]   # the model's stance
    _, actor, _ = standing_pair(30)                       # WARMUP_DISTANCE away, facing it
    live = LiveLoop(online, FileSource(actor), tracker=tracker, config=LoopConfig(replan_every=5))
    live.warm_up()
    now, outs = 1000.0, []
    for _ in range(20):
        if live.plan_due():
            assert live.plan_once()
        now += 1 / 30
        outs.append(live.tick(now)["reactor"])
    assert all(o.shape == (22, 3) and np.isfinite(o).all() for o in outs)
    assert max(np.abs(o - want).max() for o in outs) < 0.05
    assert live.counts["physics_resets"] == 0 and live.counts["plans"] >= 3
    # a NaN physics state resets the humanoid standing, with an event; the output stays finite
    d = live.state.data
    live.state = live.state.replace(data=d.replace(qpos=jnp.full_like(d.qpos, jnp.nan)))
    out = live.tick(now + 1 / 30)["reactor"]
    assert np.isfinite(out).all() and live.counts["physics_resets"] == 1
    assert abs(out[0, 2] - H.standing_root_height()) < 1e-3
    np.testing.assert_allclose(out[0, :2], want[0, :2], atol=0.03)
    assert live._track._cache_size() == 1                     # no retrace after warm_up


def test_server_streams_the_simulated_reactor(online, tracker):
    live = LiveLoop(online, StreamSource(), tracker=tracker, config=LoopConfig(replan_every=5))
    live.warm_up()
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

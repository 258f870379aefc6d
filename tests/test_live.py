"""Live mode: protocol, completion, sources, the 30 Hz loop and the WebSocket server's fault
handling — every fault case with a real WebSocket client against the real server on 127.0.0.1
(port 0), bounded loops, everything shut down by the test."""

from __future__ import annotations

import json
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from humanx_jax.live import protocol as P
from humanx_jax.live.loop import LiveLoop, LoopConfig, frame_json, standing_at, warmup_pose
from humanx_jax.live.server import LiveServer, make_source, start_in_thread
from humanx_jax.live.sources import FileSource, StreamSource
from humanx_jax.skeleton import JOINT_INDEX, JOINT_NAMES, WARMUP_DISTANCE, standing_pose


def _strict(text: str) -> dict:
    """json.loads that fails on NaN / Infinity (the server must never send them)."""
    def bad(c):
        raise AssertionError(f"non-finite constant {c} in a server message")
    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def online():
    from humanx_jax.planner.checkpoint import load_online_planner

    o, _ = load_online_planner()
    LiveLoop(o, StreamSource()).warm_up()
    return o


@pytest.fixture(scope="module")
def actor_clip():
    from humanx_jax.data import synth

    return synth.generate_clip("handshake", 7).actor.joints


@pytest.fixture
def server(online):
    """A fresh stream-fed loop + server per test (the compiled planner is shared)."""
    live = LiveLoop(online, StreamSource(), config=LoopConfig(replan_every=10))
    th = start_in_thread(LiveServer(live))
    yield th
    th.close()


def actor_msg(joints, t, **kw) -> str:
    msg = {"type": "actor", "t": t, "layout": "smpl22", "up": "z_up",
           "joints": np.asarray(joints).tolist()}
    msg.update(kw)
    return json.dumps(msg)


class Reader:
    """Collects server messages from a sync client with bounded waits."""

    def __init__(self, ws):
        self.ws, self.frames, self.errors, self.other = ws, [], [], []

    def pump(self, seconds: float):
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                m = _strict(self.ws.recv(timeout=left))
            except TimeoutError:
                break
            {"frame": self.frames, "error": self.errors}.get(m["type"], self.other).append(m)

    def wait_for(self, pred, seconds: float = 5.0):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = _strict(self.ws.recv(timeout=max(end - time.monotonic(), 0.01)))
            {"frame": self.frames, "error": self.errors}.get(m["type"], self.other).append(m)
            if pred(m):
                return m
        raise AssertionError("expected message did not arrive")


def stream(ws, clip, start: int, n: int, t0: float = 0.0, rate: float = 30.0):
    for i in range(start, start + n):
        ws.send(actor_msg(clip[i % len(clip)], t0 + i / 30.0))
        if rate:
            time.sleep(1.0 / rate)


def assert_finite_frames(frames):
    assert frames, "no frames received"
    for f in frames:
        r = np.asarray(f["reactor"], np.float64)
        assert r.shape == (22, 3) and np.isfinite(r).all()
        if f["actor"] is not None:
            a = np.asarray(f["actor"], np.float64)
            assert a.shape == (22, 3) and np.isfinite(a).all()


# ------------------------------------------------------------------ protocol (no server)

def test_layouts_map_to_smpl_and_y_up_converts():
    pose = standing_pose((0.3, -0.2), 0.7)
    # Kinect-25 built from the SMPL pose: mapped joints come back exactly
    by = {n: pose[JOINT_INDEX[s]] for s, n in [
        ("L_hip", "HipLeft"), ("R_hip", "HipRight"), ("L_knee", "KneeLeft"),
        ("R_knee", "KneeRight"),
        ("L_ankle", "AnkleLeft"), ("R_ankle", "AnkleRight"), ("L_foot", "FootLeft"),
        ("R_foot", "FootRight"), ("head", "Head"), ("L_shoulder", "ShoulderLeft"),
        ("R_shoulder", "ShoulderRight"), ("L_elbow", "ElbowLeft"), ("R_elbow", "ElbowRight"),
        ("L_wrist", "WristLeft"), ("R_wrist", "WristRight"), ("spine2", "SpineMid"),
        ("neck", "Neck")]}
    by["SpineBase"] = pose[0] - np.array([0, 0, 0.05])
    by["SpineShoulder"] = pose[12] - np.array([0, 0, 0.05])
    for n in ("HandLeft", "HandTipLeft", "ThumbLeft"):
        by[n] = pose[20]
    for n in ("HandRight", "HandTipRight", "ThumbRight"):
        by[n] = pose[21]
    joints = [by[n].tolist() for n in P.KINECT25_NAMES]
    m = P.parse_actor({"type": "actor", "t": 0.0, "layout": "kinect25", "joints": joints})
    assert m.joints.shape == (22, 3) and np.isfinite(m.joints).all() and (m.confidence == 1).all()
    for s in ("L_knee", "R_wrist", "head", "L_foot"):
        np.testing.assert_allclose(m.joints[JOINT_INDEX[s]], pose[JOINT_INDEX[s]], atol=1e-5)
    assert abs(m.joints[0, 2] - pose[0, 2]) < 0.05
    # Y-up input: (x, y, z)_zup = (x, -z, y)_yup
    yup = np.stack([pose[:, 0], pose[:, 2], -pose[:, 1]], axis=1)
    m2 = P.parse_actor({"type": "actor", "t": 0.0, "up": "y_up", "joints": yup.tolist()})
    np.testing.assert_allclose(m2.joints, pose, atol=1e-5)
    # CMU BVH names, as a dict with only some joints: the rest are missing (confidence 0)
    m3 = P.parse_actor({"type": "actor", "t": 0.0, "layout": "cmu_bvh",
                        "joints": {"hip": [0, 0, 0.9], "head": [0, 0, 1.6],
                                   "lfemur": [0, 0.1, 0.85]}})
    assert m3.confidence[0] == 1 and m3.confidence[JOINT_INDEX["head"]] == 1
    assert (m3.confidence[JOINT_INDEX["L_elbow"]] == 0
            and np.isnan(m3.joints[JOINT_INDEX["L_elbow"]]).all())


@pytest.mark.parametrize("msg, code", [
    ("not json", "bad_json"),
    ("[1, 2]", "schema"),
    ('{"type": "bogus"}', "schema"),
    ('{"type": "actor", "joints": []}', "schema"),                       # no t
    ('{"type": "actor", "t": 1, "joints": [[0, 0, 0]]}', "schema"),      # wrong count
    ('{"type": "actor", "t": 1, "layout": "xyz", "joints": []}', "schema"),
    ('{"type": "actor", "t": 1, "up": "x_up", "joints": []}', "schema"),
    ('{"type": "actor", "t": 1, "joints": "abc"}', "schema"),
    ('{"type": "prompt", "text": 5}', "schema"),
    ('{"type": "actor", "t": 1e999, "joints": []}', "schema"),            # t = inf
    ('{"type": "actor", "t": ' + "9" * 400 + ', "joints": []}', "schema"),  # t beyond float
])
def test_decode_and_schema_errors(msg, code):
    with pytest.raises(P.ProtocolError) as e:
        m = P.decode(msg)
        if m["type"] == "actor":
            P.parse_actor(m)
        else:
            P.parse_prompt(m)
    assert e.value.code == code and str(e.value)
    with pytest.raises(P.ProtocolError, match="limit"):
        P.decode("x" * (P.MAX_MESSAGE_BYTES + 1))


def test_absurd_coordinates_are_missing(actor_clip):
    rows = actor_clip[0].tolist()
    rows[4] = [10 ** 400, 0, 0]       # an integer no float can hold
    rows[5] = [1e6, 0.0, 0.0]         # a kilometre away
    m = P.parse_actor(P.decode(json.dumps({"type": "actor", "t": 0, "joints": rows})))
    assert m.confidence[4] == 0 and m.confidence[5] == 0 and m.confidence[6] == 1
    assert np.isnan(m.joints[4]).all() and np.isfinite(m.joints[6]).all()


def test_completer_fills_legs_and_keeps_last_good(actor_clip):
    comp = P.ActorCompleter()
    # upper-body only from the start: legs from the standing pose under the pelvis, feet down
    upper = actor_clip[0].astype(np.float64).copy()
    conf = np.ones(22)
    legs = [JOINT_INDEX[n] for n in ("L_knee", "R_knee", "L_ankle", "R_ankle", "L_foot", "R_foot")]
    upper[legs] = np.nan
    conf[legs] = 0
    out = comp.complete(upper, conf)
    assert np.isfinite(out).all()
    assert np.all(out[legs, 2] < 0.6) and np.all(out[[7, 8, 10, 11], 2] < 0.12)
    np.testing.assert_allclose(out[JOINT_INDEX["head"]], actor_clip[0, JOINT_INDEX["head"]],
                               atol=1e-6)
    # seen, then lost: the last good value relative to the pelvis, moved with the pelvis
    comp.reset()
    full = actor_clip[10].astype(np.float64)
    comp.complete(full, np.ones(22))
    moved = full + np.array([0.5, 0.0, 0.0])
    moved[legs] = np.nan
    out = comp.complete(moved, conf)
    np.testing.assert_allclose(out[legs], full[legs] + [0.5, 0, 0], atol=1e-4)
    # pelvis missing: from the hips; nothing usable before any good frame: None
    p_missing = full.copy()
    p_missing[0] = np.nan
    c = np.ones(22)
    c[0] = 0
    assert np.isfinite(comp.complete(p_missing, c)).all()
    assert P.ActorCompleter().complete(np.full((22, 3), np.nan), np.zeros(22)) is None


def test_file_source_replays_at_real_time_and_loops(actor_clip):
    src = FileSource(actor_clip[:30])
    s0 = src.latest(100.0)
    np.testing.assert_array_equal(s0.joints, actor_clip[0])
    np.testing.assert_array_equal(src.latest(100.0 + 10.5 / 30).joints, actor_clip[10])
    np.testing.assert_array_equal(src.latest(100.0 + 31.0 / 30).joints, actor_clip[1])  # looped
    with pytest.raises(ValueError, match="NaN"):
        FileSource(np.full((5, 22, 3), np.nan))
    syn = make_source("synthetic:handshake:7")
    assert syn.joints.shape[1:] == (22, 3) and syn.text
    with pytest.raises(FileNotFoundError, match="synthetic"):
        make_source("/no/such/file.bvh")


def test_serve_refuses_remote_host_without_flag():
    import argparse

    from humanx_jax.live.server import cmd_serve

    args = argparse.Namespace(host="0.0.0.0", port=0, allow_remote=False, actor="synthetic",
                              text=None, checkpoint=None, seed=0, replan_every=10, fps=None)
    with pytest.raises(ValueError, match="--allow-remote"):
        cmd_serve(args)


def test_warmup_pose_faces_actor():
    a = standing_at((0.0, 0.0), 0.0)
    w = warmup_pose(a)
    assert abs(w[0, 0] - WARMUP_DISTANCE) < 1e-5 and abs(w[0, 1]) < 1e-5
    np.testing.assert_allclose(w, standing_pose((WARMUP_DISTANCE, 0.0), np.pi), atol=1e-5)


def test_loop_ticks_plans_and_guards_nan(online, actor_clip):
    import jax.numpy as jnp

    live = LiveLoop(online, FileSource(actor_clip), config=LoopConfig(replan_every=10))
    track, calls = live._track, [0]

    def faulty(*args):   # a faulty frame function: NaN every other frame; must not pass on
        state, out = track(*args)
        calls[0] += 1
        return state, (dict(out, reactor=jnp.full((22, 3), jnp.nan)) if calls[0] % 2 else out)

    live._track = faulty
    frames = []
    now = 1000.0
    for i in range(60):
        now += 1 / 30
        f = live.tick(now)
        frames.append(f)
        if i in (25, 45):
            assert live.plan_once()
    assert live.counts["stepper_nan"] == 30 and live.counts["plans"] == 2
    for f in frames:
        assert np.isfinite(f["reactor"]).all()
        _strict(frame_json(f))
    assert frames[-1]["plan_frame"] is not None and frames[-1]["stats"]["plan_age_frames"] > 0


def test_restart_ignores_the_old_clients_last_frame(online, actor_clip):
    """A new client takes the stream: the old client's last frame must not start the new
    warm-up, whether a frame comes between the restart and the new client's first frame, or a
    frame read the source just before the restart (the race CI once caught)."""
    from humanx_jax.live.protocol import ActorMessage

    src = StreamSource()
    live = LiveLoop(online, src, config=LoopConfig(replan_every=10))
    ok = np.ones(22, np.float32)
    for i in range(3):                                   # client A at actor_clip's place
        assert src.push(ActorMessage(i / 30, actor_clip[i], ok), 10.0 + i / 30) == "ok"
        live.tick(10.0 + i / 30)
    moved = actor_clip[3] + np.float32([3.0, 0.0, 0.0])  # client B, 3 m away
    read_before = src.latest(11.0)                       # a frame reads A's sample...
    live.restart(since=11.0)                             # ...B's first frame arrives at 11.0
    real_latest = src.latest
    src.latest = lambda now: read_before                 # that frame goes on after the restart
    f = live.tick(11.0)
    src.latest = real_latest
    assert f["actor"] is None and live.state is None     # A's frame started nothing
    assert live.tick(11.01)["actor"] is None             # between restart and B's first frame
    src.release(None)
    assert src.push(ActorMessage(5.0, moved, ok), 11.0) == "ok"
    f = live.tick(11.02)
    np.testing.assert_allclose(f["actor"], moved, atol=1e-5)
    warm = warmup_pose(moved)
    assert np.linalg.norm(f["reactor"][0, :2] - warm[0, :2]) < 0.3   # in front of B, not A
    assert live.counts["restarts"] == 1


# ------------------------------------------------------------------ the real server

def test_stream_basic_and_http(server, actor_clip):
    with connect(server.url) as ws:
        r = Reader(ws)
        hello = _strict(ws.recv(timeout=5))
        assert (hello["type"] == "hello" and hello["accepts_actor"]
                and hello["joint_names"] == list(JOINT_NAMES))
        stream(ws, actor_clip, 0, 75)
        # the frame whose statistics count all 75 messages (a loaded CPU delays it past 0.3 s)
        last = r.wait_for(lambda m: m["type"] == "frame"
                          and m["stats"]["source"]["accepted"] == 75, 20.0)
    assert_finite_frames(r.frames)
    assert not r.errors
    assert last["stats"]["plans"] >= 2 and last["stats"]["source"]["accepted"] == 75
    assert 0 <= last["stats"]["latency_ms_p50"] < 200 and last["stats"]["actor_stale"] is False
    np.testing.assert_allclose(np.asarray(r.frames[-5]["actor"]).shape, (22, 3))
    # the reactor moves away from its waiting pose once plans arrive
    assert np.abs(np.asarray(last["reactor"]) - np.asarray(r.frames[0]["reactor"])).max() > 1e-3
    base = f"http://127.0.0.1:{server.server.port}"
    html = urllib.request.urlopen(base + "/", timeout=5).read().decode()
    assert "<canvas" in html
    stats = json.loads(urllib.request.urlopen(base + "/stats", timeout=5).read())
    assert stats["loop"]["frames"] > 0 and stats["server"]["connections"] >= 1


def test_nan_missing_and_zero_confidence(server, actor_clip):
    with connect(server.url) as ws:
        r = Reader(ws)
        for i in range(45):
            j = actor_clip[i].astype(np.float64).copy()
            conf = [1.0] * 22
            if i % 3 == 0:
                j[[4, 7, 10]] = np.nan          # NaN joints (json.dumps writes NaN)
            if i % 3 == 1:
                conf = [0.0] * 22               # confidence zero everywhere
            rows = j.tolist()
            if i % 5 == 0:
                rows[18] = None                 # a missing joint
            ws.send(json.dumps({"type": "actor", "t": i / 30, "joints": rows, "confidence": conf}))
            time.sleep(1 / 30)
        r.pump(0.3)
    assert_finite_frames(r.frames)
    src = r.frames[-1]["stats"]["source"]
    assert src["incomplete"] >= 15 and src["accepted"] >= 30


def test_out_of_order_and_duplicates(server, actor_clip):
    with connect(server.url) as ws:
        r = Reader(ws)
        for t in (1.0, 1.1, 1.1, 1.05, 1.2, 0.5, 1.3):
            ws.send(actor_msg(actor_clip[int(t * 30) % 60], t))
        r.pump(0.5)
    codes = [e["code"] for e in r.errors]
    assert codes.count("duplicate") == 1 and codes.count("out_of_order") == 2
    src = r.frames[-1]["stats"]["source"]
    assert src["accepted"] == 4 and src["duplicates"] == 1 and src["out_of_order"] == 2
    assert_finite_frames(r.frames)


def test_burst_of_ten_seconds_at_once(server, actor_clip):
    with connect(server.url) as ws:
        r = Reader(ws)
        stream(ws, actor_clip, 0, 300, rate=0)   # 10 s of frames as fast as possible
        r.pump(1.0)
    assert_finite_frames(r.frames)
    st = r.frames[-1]["stats"]
    assert st["source"]["accepted"] == 300 and st["source"]["superseded"] > 200
    assert st["dropped"] == 0
    # the loop kept its 30 Hz and this client got every frame. Frame numbers count actor frames:
    # an idle frame sent before the first actor frame arrived (no actor yet) repeats n = 0, which
    # happens when the loop ticks between the client's connect and its first message.
    assert 30.0 <= st["interval_ms_p50"] <= 37.0
    first = next(i for i, f in enumerate(r.frames) if f["actor"] is not None)
    assert all(f["actor"] is None and f["n"] == 0 for f in r.frames[:first])
    live = r.frames[first:]
    assert all(f["actor"] is not None for f in live)
    assert (np.diff([f["n"] for f in live]) == 1).all()


def test_two_second_gap_keeps_emitting(server, actor_clip):
    with connect(server.url) as ws:
        r = Reader(ws)
        stream(ws, actor_clip, 0, 30)
        r.pump(0.1)
        n_before = len(r.frames)
        r.pump(2.0)                              # nothing sent for 2 s
        gap = r.frames[n_before:]
        stream(ws, actor_clip, 90, 20, t0=0.0)
        r.pump(0.3)
    assert 45 <= len(gap) <= 66                  # ~60 frames at 30 Hz during the gap
    assert gap[-1]["stats"]["actor_stale"] is True and gap[-1]["stats"]["actor_age_ms"] > 1500
    assert r.frames[-1]["stats"]["actor_stale"] is False
    assert_finite_frames(r.frames)


def test_disconnect_mid_stream_then_new_client(server, actor_clip):
    ws = connect(server.url)
    stream(ws, actor_clip, 0, 20)
    ws.socket.close()                            # vanish without a closing handshake
    time.sleep(0.5)
    with connect(server.url) as ws2:
        r = Reader(ws2)
        stream(ws2, actor_clip, 20, 30, t0=-5.0)  # a new client starts its own timeline
        r.pump(0.3)
    assert not [e for e in r.errors if e["code"] == "stream_busy"]
    assert r.frames[-1]["stats"]["source"]["accepted"] == 50
    assert_finite_frames(r.frames)


def test_new_streaming_client_starts_a_new_interaction(server, actor_clip):
    """A client that takes over the stream gets its own interaction: the reactor warms up in
    front of *its* actor (3 m away from the last client's), not where the old plans were."""
    ws = connect(server.url)
    stream(ws, actor_clip, 0, 45)                  # long enough for plans near actor A
    ws.close()
    time.sleep(0.3)
    live = server.server.live
    restarts = live.counts.get("restarts", 0)
    shift = np.array([3.0, 0.0, 0.0])
    moved = actor_clip + shift.astype(actor_clip.dtype)
    with connect(server.url) as ws2:
        r = Reader(ws2)
        stream(ws2, moved, 0, 12, t0=50.0)
        r.pump(0.2)
    assert live.counts["restarts"] == restarts + 1
    mine = [f for f in r.frames if f["actor"] is not None
            and np.abs(np.asarray(f["actor"])[0, 0] - moved[:, 0, 0]).min() < 0.05]
    assert len(mine) >= 5
    for f in mine[:5]:   # no plan for B yet (h frames needed): B's warm-up pose, not A's plans
        warm = warmup_pose(np.asarray(mine[0]["actor"], np.float32))
        assert np.linalg.norm(np.asarray(f["reactor"])[0, :2] - warm[0, :2]) < 0.3
    assert_finite_frames(r.frames)


def test_oversized_and_malformed_messages(server, actor_clip):
    with connect(server.url) as ws:
        r = Reader(ws)
        ws.send("x" * (P.MAX_MESSAGE_BYTES + 10))
        ws.send("{not json")
        ws.send(b"\x00\x01binary")
        ws.send(json.dumps({"type": "actor", "t": 0.1, "joints": [["a", 0, 0]] * 22}))
        ws.send(json.dumps({"type": "actor", "t": 0.2, "joints": [[0, 0, 0]] * 21}))
        ws.send(json.dumps({"type": "ping", "t": 7}))
        r.wait_for(lambda m: m["type"] == "pong")
        r.pump(0.2)
        codes = [e["code"] for e in r.errors]
        assert codes[:5] == ["too_large", "bad_json", "binary", "schema", "schema"]
        assert all(e["message"] for e in r.errors)
        assert "21 entries" in r.errors[4]["message"]
        # beyond the hard limit the WebSocket layer closes the connection (1009)
        ws.send("y" * (P.HARD_MAX_MESSAGE_BYTES + 10))
        with pytest.raises(ConnectionClosed) as e:
            for _ in range(100):
                ws.recv(timeout=5)
        assert e.value.rcvd is not None and e.value.rcvd.code == 1009
    # the server is still alive for the next client
    with connect(server.url) as ws:
        assert _strict(ws.recv(timeout=5))["type"] == "hello"
        assert _strict(ws.recv(timeout=5))["type"] == "frame"


def test_two_clients_at_once_and_live_prompt(server, actor_clip):
    with connect(server.url) as a, connect(server.url) as b:
        ra, rb = Reader(a), Reader(b)
        stream(a, actor_clip, 0, 30)
        b.send(actor_msg(actor_clip[0], 99.0))
        b.send(json.dumps({"type": "prompt", "text": "two people shake hands"}))
        stream(a, actor_clip, 30, 30)
        ra.pump(0.3)
        # on a loaded machine the 60th frame's answer can come after 0.3 s: wait for it (bounded)
        if not ra.frames or ra.frames[-1]["stats"]["source"]["accepted"] != 60:
            ra.wait_for(lambda m: m["type"] == "frame"
                        and m["stats"]["source"]["accepted"] == 60, 20.0)
        rb.pump(0.3)
    assert [e["code"] for e in rb.errors] == ["stream_busy"]
    for r in (ra, rb):
        assert_finite_frames(r.frames)
        assert any(m["type"] == "prompt" and m["text"] == "two people shake hands" for m in r.other)
        assert r.frames[-1]["prompt"] == "two people shake hands"
    assert ra.frames[-1]["stats"]["source"]["accepted"] == 60
    # both got the same broadcast: over the frames both were reading (each stops reading at
    # its own time, so the counts differ on a loaded machine), the same frame numbers. Frames
    # sent before the first actor frame is stepped carry no actor and repeat n (a loaded CI
    # machine can deliver one or two of them to the first client): only stepped frames count
    na, nb = ([f["n"] for f in r.frames if f["actor"] is not None] for r in (ra, rb))
    assert na == sorted(set(na)) and nb == sorted(set(nb))
    lo, hi = max(na[0], nb[0]), min(na[-1], nb[-1])
    assert hi - lo >= 50, (na[0], na[-1], nb[0], nb[-1])
    assert [n for n in na if lo <= n <= hi] == [n for n in nb if lo <= n <= hi]


def test_file_source_server_refuses_actor_frames(online, actor_clip):
    live = LiveLoop(online, FileSource(actor_clip))
    th = start_in_thread(LiveServer(live))
    try:
        with connect(th.url) as ws:
            r = Reader(ws)
            ws.send(actor_msg(actor_clip[0], 0.0))
            r.pump(1.0)
        assert r.errors[0]["code"] == "no_stream"
        assert_finite_frames(r.frames)
        acts = np.asarray([f["actor"] for f in r.frames[-20:]])
        assert np.abs(acts[-1] - acts[0]).max() > 1e-3   # the replay moves in real time
    finally:
        th.close()


CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


def test_stream_real_cmu_capture_in_bvh_layout_y_up(server):
    """A real capture (CMU 18_01, Y-up, BVH joint names) streamed as the ``cmu_bvh`` layout
    with ``up: y_up``: the server's actor equals the BVH loader's mapping of the same frames."""
    bvh_path = CMU / "amc2bvh" / "18_01.bvh"
    if not bvh_path.exists():
        pytest.skip("CMU data not present")
    from humanx_jax.data import bvh as B
    from humanx_jax.data.ops import Y_UP_TO_Z_UP_MATRIX

    f = B.parse_bvh(bvh_path)
    names = list(P.CMU_BVH_NAMES)
    # 120 -> 30 fps
    pos = B.bvh_forward_kinematics(f.skeleton, f.values[::4][:40], names) * B.CMU_UNIT
    idx = f.skeleton.index
    expected = (B.map_joints(f.skeleton, pos, B.CMU_ASF_MAP)
                @ Y_UP_TO_Z_UP_MATRIX.T.astype(np.float64))
    with connect(server.url) as ws:
        r = Reader(ws)
        for i in range(len(pos)):
            joints = {n: pos[i, idx(n)].tolist() for n in names}
            ws.send(json.dumps({"type": "actor", "t": i / 30, "layout": "cmu_bvh", "up": "y_up",
                                "joints": joints}))
            time.sleep(1 / 30)
        r.pump(0.3)
    assert not r.errors
    assert_finite_frames(r.frames)
    got = np.asarray(r.frames[-1]["actor"])
    np.testing.assert_allclose(got, expected[-1], atol=2e-4)
    height = got[15, 2] - min(got[7, 2], got[8, 2])
    assert 1.2 < height < 1.9   # a standing human, Z-up, metres


def test_bench_serve_reports_the_human_reactor(online, actor_clip):
    """``humanx bench serve`` (its ``run_bench``) on the shipped planner, the human reactor:
    every figure is there and sane over a short run fed at 30 Hz."""
    from humanx_jax.bench.serve import run_bench

    res = run_bench(actor_clip, seconds=3.0, replan_every=10, log=lambda *a: None,
                    online=online)
    assert res["errors"] == 0 and res["stepper"] == "kinematic" and res["robot"] is None
    assert res["robot_frames"] == 0 and res["frames"] >= 80 and res["rate_hz"] > 25
    assert res["plans"] >= 3 and res["loop_dropped"] == 0
    for k in ("frame_ms_p50", "frame_ms_p99", "latency_ms_p50", "client_latency_ms_p50",
              "plan_ms_p50"):
        assert np.isfinite(res[k]) and res[k] > 0, (k, res[k])
    assert res["frame_ms_p50"] <= res["frame_ms_p99"] <= res["frame_ms_max"]
    assert res["rss_mb_max"] >= res["rss_mb_start"] > 100

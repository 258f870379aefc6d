"""Floor and up direction from the stream itself (issue 25, part 2): the estimator on the built-in
set and a real CMU capture moved into a camera frame, the stream state machine, the live loop
fed a camera-frame stream (the same reactor as the world-frame stream), the ``calibrate``
message on the real server, and ``humanx react`` on a capture whose floor is not at zero."""

from __future__ import annotations

import json
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from websockets.sync.client import connect

from humanx_jax import calibration as C
from humanx_jax.live import protocol as P
from humanx_jax.live.loop import LiveLoop, LoopConfig
from humanx_jax.live.server import LiveServer, start_in_thread
from humanx_jax.live.sources import FileSource, StreamSource
from tests.test_live import Reader, _strict
from tests.test_live import actor_clip, online  # noqa: F401 (its fixtures, shared)

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"
HEIGHT, PITCH = 1.2, 15.0   # the camera: 1.2 m above the floor, pitched 15 degrees down
LIFT = np.array([0.0, 0.0, 1.2], np.float32)   # a capture whose floor is 1.2 m below z = 0


def camera_rotation(pitch_deg: float = PITCH, roll_deg: float = 0.0) -> np.ndarray:
    """World -> camera rotation (3, 3): a pitch about X, then a roll about Y."""
    a, b = np.radians(pitch_deg), np.radians(roll_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    return rx @ ry


def to_camera(world, pitch_deg: float = PITCH, roll_deg: float = 0.0, height: float = HEIGHT):
    """world (..., 3) -> camera-frame joints (the camera ``height`` m above the floor) and the
    true up (3,) in the camera frame."""
    R = camera_rotation(pitch_deg, roll_deg)
    return (np.asarray(world, np.float64) - [0.0, 0.0, height]) @ R.T, R @ [0.0, 0.0, 1.0]


def angle_deg(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b),
                                              -1, 1))))


def check_recovered(world, missing=(), roll: float = 5.0):
    """Estimate on ``world`` (T, 22, 3) moved into a pitched and rolled camera frame with the
    ``missing`` joints NaN: -> (up error deg, floor error m, calibration)."""
    cam, true_up = to_camera(world, PITCH, roll)
    cam[:, list(missing)] = np.nan
    cal = C.estimate(cam, level_deg=0.0)
    return angle_deg(cal.up, true_up), cal.floor - (-HEIGHT), cal


# ------------------------------------------------------------------ the transform

def test_transform_rotates_up_to_z_and_keeps_nan_rows():
    up = np.array([0.1, -0.3, 0.9])
    R = C.rotation_to_z(up)
    np.testing.assert_allclose(R @ (up / np.linalg.norm(up)), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(C.rotation_to_z([0, 0, -1]) @ [0, 0, -1], [0, 0, 1])
    cal = C.make_calibration(up, -1.3)
    frame = np.random.default_rng(0).normal(size=(22, 3)).astype(np.float32)
    frame[[10, 11]] = np.nan
    frame[4, 1] = np.nan                      # one NaN coordinate: the whole row is missing
    out = cal.apply(frame)
    assert out.shape == (22, 3) and out.dtype == np.float32
    assert np.isnan(out[[4, 10, 11]]).all() and np.isfinite(np.delete(out, [4, 10, 11], 0)).all()
    clip = np.stack([frame, frame])
    np.testing.assert_allclose(cal.apply(clip)[1], out, atol=1e-6)
    # a point on the floor plane (up . x = floor) lands at z = 0; yaw is left alone
    u = up / np.linalg.norm(up)
    assert abs(cal.apply((-1.3 * u)[None])[0, 2]) < 1e-6
    assert abs(cal.apply(np.array([[0.0, 0.0, 0.0]]))[0, 2] - 1.3) < 1e-6
    # from a transform and back; bad settings are clear errors
    again = C.from_transform(cal.rotation, cal.translation)
    np.testing.assert_allclose(again.apply(frame), out, atol=1e-5, equal_nan=True)
    with pytest.raises(ValueError, match="rotation matrix"):
        C.from_transform(np.eye(3) * 2, [0, 0, 0])
    with pytest.raises(ValueError, match="up must be"):
        C.make_calibration([0, 0, 0], 0.0)
    with pytest.raises(ValueError, match="floor"):
        C.make_calibration([0, 0, 1], float("nan"))


def test_parse_setting(tmp_path):
    assert C.parse_setting("auto") == "auto" and C.parse_setting("off") == "off"
    cal = C.parse_setting("0,0.2588,0.9659,-1.2")
    assert cal.status == "manual" and abs(cal.floor + 1.2) < 1e-9 and abs(cal.tilt_deg - 15) < 0.1
    f = tmp_path / "cal.json"
    f.write_text(json.dumps({"calibration": cal.as_dict()}))   # what /stats holds
    back = C.parse_setting(str(f))
    np.testing.assert_allclose(back.rotation, cal.rotation, atol=1e-5)
    np.testing.assert_allclose(back.translation, cal.translation, atol=1e-5)
    with pytest.raises(FileNotFoundError, match="UX,UY,UZ,FLOOR"):
        C.parse_setting("sideways")
    f.write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        C.parse_setting(str(f))


# ------------------------------------------------------------------ the estimator

@pytest.mark.parametrize("kind", ["handshake", "walk_together", "push"])
def test_estimator_recovers_floor_and_up_on_builtin_clip(kind):
    from humanx_jax.data import synth

    world = synth.generate_clip(kind, 7).actor.joints
    for missing, cue in (((), "feet"), ((10, 11), "ankles")):
        up_err, floor_err, cal = check_recovered(world, missing)
        assert up_err < 2.0 and abs(floor_err) < 0.02, (kind, missing, up_err, floor_err)
        assert cal.cue == cue
    # without ankles or feet the knees give a rough estimate (documented as such)
    up_err, floor_err, cal = check_recovered(world, (7, 8, 10, 11))
    assert cal.cue == "knees" and up_err < 6.0 and abs(floor_err) < 0.1


def test_estimator_recovers_floor_and_up_on_real_cmu_capture():
    path = CMU / "amc2bvh" / "18_01.bvh"
    if not path.exists():
        pytest.skip("CMU data not present (../shared/data/cmu)")
    from humanx_jax.data.loaders import load_actor

    world = load_actor(path, fps=120).joints      # "walk, shake hands"; floor at z = 0
    for missing in ((), (10, 11)):
        up_err, floor_err, cal = check_recovered(world, missing)
        assert up_err < 2.0 and abs(floor_err) < 0.02, (missing, up_err, floor_err)
    # the same capture as it was loaded (already Z-up, floor 0): taken as level, no tilt added
    cal = C.estimate_clip(world)
    assert cal.level and abs(cal.floor) < 0.02
    np.testing.assert_allclose(cal.apply(world)[..., :2], world[..., :2], atol=1e-6)


def test_stream_estimates_locks_refreshes_and_rejects_outliers(actor_clip):
    cam, true_up = to_camera(actor_clip)
    cam[:, [10, 11]] = np.nan
    st = C.stream_start("auto")
    assert C.stream_calibration(st).status == "estimating"
    st = C.stream_observe(st, np.full((22, 3), np.nan))          # nothing usable: ignored
    assert st.seen == 0
    for i in range(C.LOCK_FRAMES):
        st = C.stream_observe(st, cam[i])
        assert st.cal.status == ("locked" if i == C.LOCK_FRAMES - 1 else "estimating")
    assert angle_deg(st.cal.up, true_up) < 2.0 and abs(st.cal.floor + HEIGHT) < 0.02
    locked = st.cal
    # after the lock a refresh every REFRESH_FRAMES; a jump of the floor by 0.5 m is rejected
    lifted = cam + 0.5 * true_up
    for i in range(C.LOCK_FRAMES, C.LOCK_FRAMES + 2 * C.REFRESH_FRAMES):
        st = C.stream_observe(st, lifted[i % len(cam)])
    assert st.rejected >= 1 and abs(st.cal.floor - locked.floor) < 0.02
    # manual and off never change
    man = C.stream_start(C.make_calibration([0, 0, 1], 0.3))
    assert C.stream_observe(man, cam[0]) is man and man.cal.status == "manual"
    off = C.stream_start("off")
    np.testing.assert_allclose(C.stream_calibration(off).apply(cam[0]), cam[0], atol=1e-12)
    # a stream already in world coordinates is left level with its floor at 0
    st = C.stream_start("auto")
    for i in range(C.LOCK_FRAMES):
        st = C.stream_observe(st, actor_clip[i])
    assert st.cal.level and abs(st.cal.floor) < 0.01


# ------------------------------------------------------------------ the live loop

def _run_stream(online, frames, calibration, n, missing=(10, 11)):
    """Feed ``n`` frames (with ``missing`` joints NaN) through the protocol, a StreamSource and
    the live loop's kinematic path on fixed ticks, a plan every 20 frames from frame 19 (the
    planner's RNG reset first: deterministic). -> (reactor (n, 22, 3), actor (n, 22, 3), loop)."""
    online.reset()
    src = StreamSource(calibration=calibration)
    live = LiveLoop(online, src, config=LoopConfig(replan_every=10))
    reactor, actor, now = [], [], 1000.0
    for i in range(n):
        j = np.array(frames[i], np.float64)
        j[list(missing)] = np.nan
        msg = P.decode(json.dumps({"type": "actor", "t": i / 30, "joints": j.tolist()}))
        assert src.push(P.parse_actor(msg), now) == "ok"
        f = live.tick(now)
        now += 1 / 30
        reactor.append(f["reactor"])
        actor.append(f["actor"])
        if i >= 19 and (i - 19) % 20 == 0:
            assert live.plan_once()
    return np.asarray(reactor), np.asarray(actor), live


def test_camera_frame_stream_gives_the_world_reactor(online, actor_clip):
    """The same stream, feet missing, sent in world coordinates (calibration off) and in a
    camera frame (floor 1.2 m down, pitched 15 degrees; calibration auto): the same reactor
    within 5 cm, the same actor within 5 cm, never NaN."""
    n = 150
    cam, _ = to_camera(actor_clip[:n])
    r_world, a_world, _ = _run_stream(online, actor_clip, "off", n)
    r_cam, a_cam, live = _run_stream(online, cam, "auto", n)
    assert np.isfinite(r_cam).all() and np.isfinite(a_cam).all()
    assert live.counts["plans"] == 7
    moved = np.linalg.norm(r_world - r_world[0], axis=-1).max()
    # the reactor really reacts (not a frozen pose, which would make the match trivial): the
    # session-30 planner moves a joint 0.16 m on this stream, the one before it 0.3 m or more
    assert moved > 0.1
    assert np.linalg.norm(r_cam - r_world, axis=-1).max() < 0.05
    assert np.linalg.norm(a_cam - a_world, axis=-1).max() < 0.05
    cal = live.stats()["calibration"]
    assert cal["status"] == "locked" and cal["cue"] == "ankles" and cal["mode"] == "auto"
    assert abs(cal["floor"] + HEIGHT) < 0.02 and abs(cal["tilt_deg"] - PITCH) < 2.0
    # without calibration the actor stands under the floor (the bug of issue 25)
    _, a_raw, _ = _run_stream(online, cam, "off", 25)
    assert a_raw[:, 0, 2].max() < -0.1


# ------------------------------------------------------------------ the calibrate message

def test_calibrate_message_sets_resets_and_shows_in_stats(online, actor_clip):
    live = LiveLoop(online, StreamSource(calibration="auto"), config=LoopConfig(replan_every=10))
    th = start_in_thread(LiveServer(live))
    base = f"http://127.0.0.1:{th.server.port}"

    def stats():
        return json.loads(urllib.request.urlopen(base + "/stats", timeout=5).read())

    cam, true_up = to_camera(actor_clip)
    try:
        with connect(th.url) as ws:
            r = Reader(ws)
            hello = _strict(ws.recv(timeout=5))
            assert hello["calibration"]["status"] == "estimating"
            for i in range(C.LOCK_FRAMES + 5):
                ws.send(json.dumps({"type": "actor", "t": i / 30, "joints": cam[i].tolist()}))
                time.sleep(0.004)
            last_t = (C.LOCK_FRAMES + 4) / 30
            f = r.wait_for(lambda m: m["type"] == "frame" and m["actor_t"] is not None
                           and abs(m["actor_t"] - last_t) < 1e-6, 10.0)
            assert f["stats"]["calibration"]["status"] == "locked"
            assert abs(np.asarray(f["actor"])[[7, 8], 2].min()) < 0.1     # on the floor
            s = stats()["calibration"]
            assert s["status"] == "locked" and angle_deg(s["up"], true_up) < 2.0
            assert abs(s["floor"] + HEIGHT) < 0.02 and len(s["rotation"]) == 3
            # set: the true camera transform, given as up + floor
            restarts = live.counts.get("restarts", 0)
            ws.send(json.dumps({"type": "calibrate", "up": true_up.tolist(), "floor": -HEIGHT}))
            m = r.wait_for(lambda m: m["type"] == "calibration")
            assert m["calibration"]["status"] == "manual" and m["calibration"]["mode"] == "manual"
            assert live.counts["restarts"] == restarts + 1      # a new interaction
            t0 = C.LOCK_FRAMES + 5
            for i in range(t0, t0 + 5):
                ws.send(json.dumps({"type": "actor", "t": i / 30, "joints": cam[i].tolist()}))
            f = r.wait_for(lambda m: m["type"] == "frame" and m["actor_t"] is not None
                           and abs(m["actor_t"] - (t0 + 4) / 30) < 1e-6, 10.0)
            np.testing.assert_allclose(f["actor"], actor_clip[t0 + 4], atol=2e-3)
            assert stats()["calibration"]["status"] == "manual"
            # reset: estimate again from the next frames
            ws.send(json.dumps({"type": "calibrate", "mode": "auto"}))
            m = r.wait_for(lambda m: m["type"] == "calibration")
            assert m["calibration"]["status"] == "estimating" and m["calibration"]["frames"] == 0
            # off, and malformed settings (the connection stays open)
            ws.send(json.dumps({"type": "calibrate", "mode": "off"}))
            m = r.wait_for(lambda m: m["type"] == "calibration")
            assert m["calibration"]["status"] == "off"
            for bad in ({"mode": "sideways"}, {"up": [0, 0, 0], "floor": 0},
                        {"up": ["a", 0, 1], "floor": 0}, {"floor": 1.0},
                        {"rotation": [[2, 0, 0], [0, 1, 0], [0, 0, 1]], "translation": [0, 0, 0]}):
                ws.send(json.dumps({"type": "calibrate", **bad}))
            ws.send(json.dumps({"type": "ping", "t": 1}))
            r.wait_for(lambda m: m["type"] == "pong")
            assert [e["code"] for e in r.errors] == ["schema"] * 5
            assert stats()["calibration"]["status"] == "off"
    finally:
        th.close()


def test_file_source_calibrates_a_lifted_replay(actor_clip):
    src = FileSource(actor_clip + LIFT, calibration="auto")
    got = [src.latest(100.0 + (i + 0.5) / 30).joints for i in range(40)]
    assert src.calibrator.snapshot()["status"] == "estimating"
    np.testing.assert_allclose(got[-1], actor_clip[39], atol=0.01)


# ------------------------------------------------------------------ humanx react

def test_react_on_a_lifted_capture_gives_the_original_output(tmp_path, online, actor_clip,
                                                             monkeypatch):
    """``humanx react --actor FILE`` (kinematic path, the shipped planner, the compiled planner
    shared) on a capture 1.2 m above its floor writes the same actor and reactor as on the
    original; ``--calibration off`` keeps the lift."""
    import humanx_jax.react as react
    from humanx_jax.cli import build_parser
    from humanx_jax.motion import Motion, load_npz, save_npz

    monkeypatch.setattr(react, "load_online_planner", lambda *a, **k: (online, {}))
    clip = actor_clip[:70]
    save_npz(tmp_path / "orig.npz", Motion(clip, name="orig"))
    save_npz(tmp_path / "lifted.npz", Motion(clip + LIFT, name="lifted"))

    def run(name, *extra):
        out = tmp_path / f"{name}{len(extra)}.out.npz"
        args = build_parser().parse_args(["react", "--actor", str(tmp_path / f"{name}.npz"),
                                          "--out", str(out), "--no-physics", *extra])
        assert args.func(args) == 0
        return load_npz(out)

    a, b = run("orig"), run("lifted")
    np.testing.assert_allclose(b.actor.joints, a.actor.joints, atol=1e-4)
    np.testing.assert_allclose(b.reactor.joints, a.reactor.joints, atol=1e-3)
    assert abs(a.actor.joints[:, [10, 11], 2].min()) < 0.01
    off = run("lifted", "--calibration", "off")
    np.testing.assert_allclose(off.actor.joints, clip + LIFT, atol=1e-5)
    # a recording in a camera frame (1.2 m up, pitched 15 degrees) comes back to the world
    cam, _ = to_camera(actor_clip)
    moved, cal, note = react.calibrate_actor(cam.astype(np.float32))
    assert np.linalg.norm(moved - actor_clip, axis=-1).max() < 0.02
    assert cal["status"] == "estimate" and "rotated and shifted" in note

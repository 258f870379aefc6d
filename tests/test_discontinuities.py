"""Broken frames in real input: jumps faster than the physical bound, and frames without the person.

Every fixture is made here by breaking a good motion: a bind frame at the origin prepended to a
real CMU capture (and to a synthetic BVH, so the logic is tested without the captures), an
interior teleport (short: interpolated; long: an error naming the frame), a trailing origin
frame, a recording whose first seconds are empty, an npz whose ``text`` is one string, and
``humanx data check --json`` reporting a discontinuity. All through the real loaders.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fixtures as F  # noqa: E402

from humanx_jax.cli import main  # noqa: E402
from humanx_jax.data import bvh, interhuman as ih, interx as ix, loaders, ops  # noqa: E402
from humanx_jax.data.commands import load_with_repairs  # noqa: E402
from humanx_jax.motion import Interaction, Motion, MotionFormatError, load_npz, save_npz  # noqa
from humanx_jax.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, REST_POSITIONS  # noqa: E402

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


def walk(frames: int = 90, fps: float = 30.0, speed: float = 1.2) -> np.ndarray:
    """A rest-pose body gliding along +X at ``speed`` m/s, arms swinging. -> (T, 22, 3)."""
    t = np.arange(frames) / fps
    j = np.repeat(REST_POSITIONS[None].astype(np.float64), frames, 0)
    j[..., 0] += speed * t[:, None]
    for k in (18, 19, 20, 21):  # elbows and wrists swing
        j[:, k, 0] += 0.1 * np.sin(2 * np.pi * t)
    return j.astype(np.float32)


def repair_warnings(caught) -> list[ops.FrameRepairWarning]:
    return [w.message for w in caught if isinstance(w.message, ops.FrameRepairWarning)]


# ---------------------------------------------------------------------------------------------
# The rules (pure functions)
# ---------------------------------------------------------------------------------------------

def test_one_bound_scaled_by_the_frame_rate():
    assert ops.MAX_FRAME_DISPLACEMENT == 0.5
    assert ops.displacement_bound(30.0) == pytest.approx(0.5)
    assert ops.displacement_bound(120.0) == pytest.approx(0.125)
    j = walk(10)
    j[5:] += np.float32(0.2)       # 0.2 m in one frame: fine at 30 fps, a jump at 120 fps
    assert ops.find_discontinuities(j, 30.0) == []
    assert [f for f, _ in ops.find_discontinuities(j, 120.0)] == [5]
    # One joint's glitch (a knee flipping about its hip) is not the person moving.
    k = walk(10)
    k[5, 5] += np.float32(1.0)
    assert ops.find_discontinuities(k, 30.0) == []


def test_repair_rules():
    good = walk(60)
    r = ops.repair_discontinuities(good, 30.0)
    assert (r.start, r.stop, r.events) == (0, 60, ())
    j = good.copy()
    j[0] = 0.0                                      # bind frame at the origin
    j[-1] = 0.0                                     # trailing origin frame
    j[20:23] += np.float32([3.0, 0.0, 0.0])         # a 3-frame teleport and back
    r = ops.repair_discontinuities(j, 30.0, max_gap=5, first_frame=100)
    assert (r.start, r.stop) == (1, 59)
    assert [(e["action"], e["frames"], e["frame"]) for e in r.events] == [
        ("trimmed", [100, 100], 101), ("interpolated", [120, 122], 120),
        ("trimmed", [159, 159], 159)]
    assert r.replaced[20:23].all() and r.replaced.sum() == 3
    np.testing.assert_allclose(r.joints[1:59], good[1:59], atol=0.03)   # arm swing is not linear
    np.testing.assert_allclose(r.joints[1:59, :18], good[1:59, :18], atol=1e-5)
    # Too long an excursion, a teleport that stays, a jump that does not come back.
    for lo, hi, frame in ((20, 40, 20), (30, 60, 30)):
        j = good.copy()
        j[lo:hi] += np.float32([3.0, 0.0, 0.0])
        with pytest.raises(ops.DiscontinuityError, match=rf"clip\.bvh.*frame {frame}\b") as e:
            ops.repair_discontinuities(j, 30.0, name="clip.bvh")
        assert e.value.frame == frame and e.value.distance == pytest.approx(3.04, abs=1e-3)
    j = good.copy()
    j[20:23] += np.float32([3.0, 0.0, 0.0])
    j[23:] += np.float32([0.0, 6.0, 0.0])
    with pytest.raises(ops.DiscontinuityError, match=r"frame 20: .*excursion"):
        ops.repair_discontinuities(j, 30.0)
    # An excursion right after a bind frame: interpolated, then the bind frame trimmed.
    j = good.copy()
    j[0] = 0.0
    j[10:12] += np.float32([0.0, 2.0, 0.0])
    r = ops.repair_discontinuities(j, 30.0)
    assert (r.start, r.stop) == (1, 60) and r.replaced.sum() == 2


# ---------------------------------------------------------------------------------------------
# BVH: a bind frame at the origin prepended to a capture
# ---------------------------------------------------------------------------------------------

def _with_frame(path: Path, out: Path, values=None, where: str = "start") -> Path:
    """A copy of a BVH with one more frame line (all channels 0 by default: the bind pose at
    the origin) at the start or the end."""
    lines = path.read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s.strip().lower().startswith("frames:"))
    n = int(lines[k].split(":")[1])
    nch = len(lines[k + 2].split())
    row = " ".join(["0"] * nch) if values is None else values
    lines[k] = f"Frames: {n + 1}"
    body = lines[k + 2:k + 2 + n]
    body = [row] + body if where == "start" else body + [row]
    out.write_text("\n".join(lines[:k + 2] + body) + "\n")
    return out


def _project_bvh(path: Path, joints: np.ndarray, fps: float) -> Path:
    """A BVH of the project skeleton in centimetres, Z up: every joint a 3-channel pivot at its
    rest offset, the root translated along ``joints``' pelvis (rest pose, no rotation)."""
    off = np.zeros((NUM_JOINTS, 3))
    off[1:] = REST_POSITIONS[1:] - REST_POSITIONS[list(PARENTS[1:])]
    children = {j: [c for c in range(NUM_JOINTS) if PARENTS[c] == j] for j in range(NUM_JOINTS)}
    lines, order = ["HIERARCHY"], []

    def write(j, depth):
        ind = "  " * depth
        if j == 0:
            lines.extend(["ROOT pelvis", "{", "  OFFSET 0 0 0", "  CHANNELS 6 Xposition "
                          "Yposition Zposition Zrotation Yrotation Xrotation"])
        else:
            o = " ".join(f"{x * 100:.4f}" for x in off[j])
            lines.extend([f"{ind}JOINT {JOINT_NAMES[j]}", f"{ind}{{", f"{ind}  OFFSET {o}",
                          f"{ind}  CHANNELS 3 Zrotation Yrotation Xrotation"])
        order.append(j)
        if not children[j]:
            lines.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET 0 0 1", f"{ind}  }}"])
        for c in children[j]:
            write(c, depth + 1)
        lines.append(f"{ind}}}")

    write(0, 0)
    lines += ["MOTION", f"Frames: {len(joints)}", f"Frame Time: {1.0 / fps:.8f}"]
    for p in joints[:, 0]:
        lines.append(" ".join(f"{x * 100:.4f}" for x in p) + " 0" * (3 + 3 * (NUM_JOINTS - 1)))
    path.write_text("\n".join(lines) + "\n")
    return path


def _check_bind_frame_trimmed(good: Path, broken: Path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ref = bvh.load_bvh(good, **kw)
    assert not repair_warnings(caught)
    raw = bvh.parse_bvh(broken)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = loaders.load_any(broken, **kw)
    (w,) = repair_warnings(caught)
    assert broken.name in str(w) and "trimmed frame 0 " in str(w)
    (ev,) = w.events
    assert (ev["action"], ev["frames"], ev["frame"]) == ("trimmed", [0, 0], 1)
    assert ev["distance_m"] > 1.0
    assert raw.values.shape[0] == bvh.parse_bvh(good).values.shape[0] + 1
    # The good frames are kept exactly: same frames, same floor.
    assert m.num_frames == ref.num_frames
    np.testing.assert_allclose(m.joints, ref.joints, atol=1e-5)


def test_bind_frame_prepended_to_a_synthetic_bvh(tmp_path):
    j = walk(60, fps=60.0) + np.float32([2.0, 0.5, 0.0])  # starts 2 m from the origin
    good = _project_bvh(tmp_path / "walk.bvh", j, 60.0)
    broken = _with_frame(good, tmp_path / "bind.bvh")
    jmap = {n: n for n in JOINT_NAMES}
    _check_bind_frame_trimmed(good, broken, joint_map=jmap)
    # The same bind frame at the end, and an interior one: trimmed / interpolated.
    tail = _with_frame(good, tmp_path / "tail.bvh", where="end")
    with pytest.warns(ops.FrameRepairWarning, match=r"tail\.bvh: trimmed frame 60 "):
        m = bvh.load_bvh(tail, joint_map=jmap)
    assert m.num_frames == 30


@pytest.mark.skipif(not (CMU / "iclone" / "002_01.bvh").exists(),
                    reason=f"CMU captures not found at {CMU}")
def test_bind_frame_prepended_to_a_cmu_capture(tmp_path):
    src = CMU / "iclone" / "002_01.bvh"
    broken = _with_frame(src, tmp_path / "002_01_bind.bvh")
    _check_bind_frame_trimmed(src, broken)


def test_bvh_long_teleport_names_frame_and_line(tmp_path):
    j = walk(60, fps=30.0)
    j[30:] += np.float32([0.0, 3.0, 0.0])                # moves 3 m in one frame and stays
    path = _project_bvh(tmp_path / "tele.bvh", j, 30.0)
    lines = path.read_text().splitlines()
    line = lines.index("Frame Time: 0.03333333") + 1 + 30 + 1
    with pytest.raises(ops.DiscontinuityError,
                       match=rf"tele\.bvh.*frame 30.*3\.00 m.*line {line}\]") as e:
        bvh.load_bvh(path, joint_map={n: n for n in JOINT_NAMES})
    assert e.value.frame == 30
    # The CLI shows it as one line (a ValueError), no traceback.
    assert isinstance(e.value, MotionFormatError) and isinstance(e.value, ValueError)


# ---------------------------------------------------------------------------------------------
# Project npz: teleports, a trailing origin frame, an empty start, a one-string text
# ---------------------------------------------------------------------------------------------

def test_short_interior_teleport_is_interpolated(tmp_path):
    good = walk(90)
    j = good.copy()
    j[40:43] += np.float32([0.0, 2.5, 0.0])
    save_npz(tmp_path / "tele.npz", Motion(j))
    with pytest.warns(ops.FrameRepairWarning,
                      match=r"tele\.npz: interpolated frames 40\.\.42 \(a jump of 2\.50 m"):
        m = loaders.load_any(tmp_path / "tele.npz")
    assert m.num_frames == 90
    np.testing.assert_allclose(m.joints[:, :18], good[:, :18], atol=1e-5)
    assert ops.find_discontinuities(m.joints, 30.0) == []


def test_long_interior_teleport_is_an_error_naming_the_frame(tmp_path, capsys):
    j = walk(90)
    j[50:] += np.float32([4.0, 0.0, 0.0])
    f = tmp_path / "jump.npz"
    save_npz(f, Motion(j))
    with pytest.raises(ops.DiscontinuityError, match=r"jump\.npz.*frame 50.*4\.04 m"):
        loaders.load_any(f)
    # Through the CLI: one line on stderr, exit code 2, no traceback.
    assert main(["react", "--actor", str(f), "--out", str(tmp_path / "r.npz")]) == 2
    err = capsys.readouterr().err
    assert "frame 50" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_trailing_origin_frame_is_trimmed(tmp_path):
    good = walk(60) + np.float32([1.5, -1.0, 0.0])
    j = np.concatenate([good, np.zeros((1, NUM_JOINTS, 3), np.float32)])
    save_npz(tmp_path / "tail.npz", Motion(j))
    with pytest.warns(ops.FrameRepairWarning, match=r"tail\.npz: trimmed frame 60 "):
        m = loaders.load_any(tmp_path / "tail.npz")
    np.testing.assert_array_equal(m.joints, good)


def test_empty_first_seconds_are_trimmed_not_refused(tmp_path):
    """A depth-camera recording whose person is found at frame 45 (1.5 s): the rest is kept."""
    good = walk(300)
    j = good.copy()
    j[:45] = np.nan
    j[298:] = np.nan                                 # and lost again for the last two frames
    j[100:103, 7] = np.nan                           # a short interior gap: still filled
    f = tmp_path / "late.npz"
    save_npz(f, Motion(j, text=("a person walks",)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = loaders.load_actor(f)                    # what `humanx react --actor` calls
    (w,) = repair_warnings(caught)
    assert "late.npz" in str(w) and "trimmed frames 0..44" in str(w)
    assert "trimmed frames 298..299" in str(w)
    assert any("filled 3 frame" in str(c.message) for c in caught)
    assert m.num_frames == 253 and m.text == ("a person walks",)
    np.testing.assert_allclose(m.joints, good[45:298], atol=1e-5)
    # A long interior gap is still an error; so is a recording with nobody in it.
    j2 = good.copy()
    j2[:45] = np.nan
    j2[150:170] = np.nan
    save_npz(f, Motion(j2))
    with pytest.raises(MotionFormatError, match=r"late\.npz.*frame 150"):
        loaders.load_any(f)
    save_npz(f, Motion(np.full_like(good, np.nan)))
    with pytest.raises(MotionFormatError, match=r"late\.npz.*no frame"):
        loaders.load_any(f)


def test_two_people_are_trimmed_in_step(tmp_path):
    a, b = walk(80), walk(80) + np.float32([0.0, 1.2, 0.0])
    a2 = a.copy()
    a2[:10] = np.nan                                 # the actor is found late
    b2 = b.copy()
    b2[-1] = 0.0                                     # the reactor's last frame is at the origin
    save_npz(tmp_path / "pair.npz", Interaction(Motion(a2), Motion(b2), text=("hello",)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        it = loaders.load_any(tmp_path / "pair.npz")
    msgs = [str(w) for w in repair_warnings(caught)]
    assert any("(actor): trimmed frames 0..9" in s for s in msgs)
    assert any("(reactor): trimmed frame 79" in s for s in msgs)
    assert it.num_frames == 69
    np.testing.assert_allclose(it.actor.joints, a[10:79], atol=1e-6)
    np.testing.assert_allclose(it.reactor.joints, b[10:79], atol=1e-6)


def test_single_string_text_npz(tmp_path):
    j = walk(30)
    f = tmp_path / "one.npz"
    np.savez(f, joints=j, fps=30.0, text="the other person bumps fists")
    assert load_npz(f).text == ("the other person bumps fists",)
    assert loaders.load_actor(f).text == ("the other person bumps fists",)
    np.savez(f, actor_joints=j, reactor_joints=j + 1.0, text="two people wave")
    it = loaders.load_any(f)
    assert it.text == ("two people wave",) and it.actor.text == ("two people wave",)
    np.savez(f, joints=j, text=[])
    assert load_npz(f).text == ()
    np.savez(f, joints=j, text=np.zeros(2))
    with pytest.raises(MotionFormatError, match=r"one\.npz.*'text' must be a string"):
        load_npz(f)


# ---------------------------------------------------------------------------------------------
# Dataset formats: InterHuman (30 fps) and Inter-X skeletons (120 fps)
# ---------------------------------------------------------------------------------------------

def test_interhuman_bind_frame_trims_both_people(tmp_path):
    base = tmp_path / "ih" / "motions_processed"
    rng = np.random.default_rng(0)
    for name, dy in (("person1", 0.0), ("person2", 1.0)):
        arr = rng.normal(size=(40, 492)).astype(np.float32)      # InterHuman's (T, 492)
        arr[:, 0:66] = (walk(40) + np.float32([0.0, dy, 0.0])).reshape(40, 66)
        arr[:, 186:312] = np.tile([1.0, 0.0, 0.0, 0.0, 1.0, 0.0], 21)   # identity 6D
        (base / name).mkdir(parents=True)
        np.save(base / name / "1.npy", arr)
    f1 = base / "person1" / "1.npy"
    ref = ih.load_interhuman_clip(tmp_path / "ih", "1", align_floor=False)
    arr = np.load(f1)
    arr[0, 0:66] = (REST_POSITIONS - REST_POSITIONS[0]).reshape(66)   # a bind frame at the origin
    np.save(f1, arr)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        it = ih.load_interhuman_clip(tmp_path / "ih", "1", align_floor=False)
    w1, w2 = repair_warnings(caught)
    assert "person1/1.npy: trimmed frame 0 " in str(w1)
    assert "person2/1.npy: kept frames 1..39" in str(w2)
    assert it.num_frames == 39
    np.testing.assert_allclose(it.actor.joints, ref.actor.joints[1:], atol=1e-6)
    np.testing.assert_allclose(it.reactor.joints, ref.reactor.joints[1:], atol=1e-6)
    np.testing.assert_allclose(it.actor.rotations, ref.actor.rotations[1:], atol=1e-6)


def test_interx_teleport_at_120_fps(tmp_path):
    clip = F.INTERX_CLIPS[0]
    folder = tmp_path / "ix" / "skeletons" / clip
    folder.mkdir(parents=True)
    for name, dy in (("P1", 0.0), ("P2", 1.0)):   # 2 s at 120 fps, Y up, as Inter-X stores it
        j = walk(241, fps=120.0) + np.float32([0.0, dy, 0.0])
        np.save(folder / f"{name}.npy", F.to_y_up(F.optitrack_points(j)).astype(np.float32))
    root, sk = tmp_path / "ix", folder / "P2.npy"
    pts = np.load(sk)
    ref = ix.load_interx_skeleton(root, clip, order=0, align_floor=False)
    bad = pts.copy()
    bad[60:63] += np.array([0.3, 0.0, 0.0])     # 0.3 m in 1/120 s: a teleport at 120 fps
    np.save(sk, bad)
    with pytest.warns(ops.FrameRepairWarning, match=r"P2\.npy: interpolated frames 60\.\.62.*"
                                                    r"bound 0\.125 m per frame at 120 fps"):
        it = ix.load_interx_skeleton(root, clip, order=0, align_floor=False)
    assert it.num_frames == ref.num_frames
    np.testing.assert_allclose(it.reactor.joints, ref.reactor.joints, atol=0.02)
    bad = pts.copy()
    bad[120:] += np.array([0.3, 0.0, 0.0])     # and stays there, 1 s from either end
    np.save(sk, bad)
    with pytest.raises(ops.DiscontinuityError, match=r"P2\.npy.*frame 120\b"):
        ix.load_interx_skeleton(root, clip, order=0)


# ---------------------------------------------------------------------------------------------
# humanx data check
# ---------------------------------------------------------------------------------------------

def test_data_check_reports_discontinuities(tmp_path, capsys):
    j = walk(90)
    j[60:] += np.float32([0.0, 0.0, 3.0])
    save_npz(tmp_path / "jump.npz", Motion(j))
    assert main(["data", "check", str(tmp_path / "jump.npz"), "--json"]) == 1
    (row,) = json.loads(capsys.readouterr().out)
    assert "frame 60" in row["error"]
    (d,) = row["discontinuities"]
    assert d["frame"] == 60 and d["distance_m"] == pytest.approx(3.0, abs=1e-3)
    assert d["action"] == "error"
    assert main(["data", "check", str(tmp_path / "jump.npz")]) == 1
    out = capsys.readouterr().out
    assert "frame 60: 3 m" in out and "not loaded" in out
    # A repaired file: what was trimmed, with frame and distance (no round trip needed here).
    k = np.concatenate([np.zeros((1, NUM_JOINTS, 3), np.float32), walk(60) + 2.0])
    save_npz(tmp_path / "bind.npz", Motion(k))
    item, report = load_with_repairs(tmp_path / "bind.npz")
    assert item.num_frames == 60 and "error" not in report
    (d,) = report["discontinuities"]
    assert (d["frame"], d["action"], d["frames"]) == (1, "trimmed", [0, 0])
    assert d["distance_m"] > 2.0 and d["bound_m"] == 0.5 and d["fps"] == 30.0
    assert d["source"].endswith("bind.npz")


# ---------------------------------------------------------------------------------------------
# The tracker's motion library refuses a reference across a jump
# ---------------------------------------------------------------------------------------------

def test_motion_lib_never_builds_across_a_jump():
    from envs import motion_lib as ML

    j = walk(60)
    j[30:] += np.float32([3.0, 0.0, 0.0])
    with pytest.raises(MotionFormatError, match=r"'broken' jumps 3\.04 m into frame 30"):
        ML.from_motions([Motion(j, name="broken")])
    with pytest.raises(MotionFormatError, match=r"jumps 3\.04 m into frame 30"):
        ML.from_interactions([Interaction(Motion(walk(60)), Motion(j), name="pair")])

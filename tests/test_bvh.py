"""The generic BVH loader: synthetic files with known answers, malformed input, real CMU data."""

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from humanx_jax import rotations as R
from humanx_jax.data import bvh
from humanx_jax.motion import MotionFormatError
from humanx_jax.skeleton import (FOOT_JOINTS, JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS,
                                 REST_POSITIONS, heading_direction, rest_offsets, standing_height)

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


# ---------------------------------------------------------------------------------------------
# Writing synthetic BVH text
# ---------------------------------------------------------------------------------------------

def _fmt(v):
    return " ".join(f"{x:.6f}" if isinstance(x, float) else str(x) for x in v)


def _tiny(order_b="Xrotation Yrotation Zrotation",
          root_channels="Xposition Yposition Zposition Zrotation Yrotation Xrotation",
          frames=("1 2 3 90 0 0 90 0 90",), header_frames=None, frame_time="0.033333",
          sep="\t"):
    """Root ``a`` with 6 channels, child ``b`` at offset (10, 0, 0), End Site at (0, 5, 0)."""
    n = len(frames) if header_frames is None else header_frames
    return "\n".join([
        "HIERARCHY",
        "ROOT a", "{", f"{sep}OFFSET 0 0 0", f"{sep}CHANNELS 6 {root_channels}",
        f"{sep}JOINT b", f"{sep}{{", f"{sep}{sep}OFFSET 10.0 0.0 0.0",
        f"{sep}{sep}CHANNELS {len(order_b.split())} {order_b}",
        f"{sep}{sep}End Site", f"{sep}{sep}{{", f"{sep}{sep}{sep}OFFSET 0 5 0", f"{sep}{sep}}}",
        f"{sep}}}", "}",
        "MOTION", f"Frames: {n}", f"Frame Time: {frame_time}",
        *frames, "",
    ])


_ZUP_TO_YUP = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float64)  # inverse of y->z


def _smpl_bvh(path, frames, fps=60.0, up="z", unit=0.01, orders=None, mirror=False,
              nan_frames=(), nan_joint=0):
    """A BVH of the project skeleton itself (joint names = project names), rest = T-pose.

    frames: list of (root_xyz in metres (Z-up world), yaw about up in degrees). Offsets and
    translations are written in ``unit`` metres per file unit with the given up axis. orders: per
    joint a rotation channel order (e.g. "ZXY"); all non-root rotations are zero.
    """
    off = rest_offsets().astype(np.float64)            # (22, 3), row 0 = pelvis position
    if mirror:
        off[:, 1] *= -1.0
    conv = np.eye(3) if up == "z" else _ZUP_TO_YUP
    off = off @ conv.T / unit
    orders = orders or ["ZYX"] * NUM_JOINTS
    children = {j: [c for c in range(NUM_JOINTS) if PARENTS[c] == j] for j in range(NUM_JOINTS)}
    lines, chan_order = ["HIERARCHY"], []

    def write(j, depth):
        ind = "  " * depth
        rot = " ".join(f"{a}rotation" for a in orders[j])
        if j == 0:
            lines.extend([f"ROOT {JOINT_NAMES[j]}", "{", f"{ind}  OFFSET 0 0 0",
                          f"{ind}  CHANNELS 6 Xposition Yposition Zposition {rot}"])
        else:
            lines.extend([f"{ind}JOINT {JOINT_NAMES[j]}", f"{ind}{{",
                          f"{ind}  OFFSET {_fmt([float(x) for x in off[j]])}",
                          f"{ind}  CHANNELS 3 {rot}"])
        chan_order.append(j)
        if not children[j]:
            lines.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET 0 0 1", f"{ind}  }}"])
        for c in children[j]:
            write(c, depth + 1)
        lines.append(f"{ind}}}")

    write(0, 0)
    up_axis = "Z" if up == "z" else "Y"
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {1.0 / fps:.8f}"]
    for f, (xyz, yaw) in enumerate(frames):
        vals = []
        for j in chan_order:
            angles = {"X": 0.0, "Y": 0.0, "Z": 0.0}
            if j == 0:
                pos = (np.asarray(xyz, np.float64) + REST_POSITIONS[0]) @ conv.T / unit
                vals += [float(x) for x in pos]
                angles[up_axis] = float(yaw)
            vals += [angles[a] for a in orders[j]]
        row = _fmt(vals).split()
        if f in nan_frames:
            row[3 + nan_joint] = "nan"  # a root rotation channel: every joint becomes NaN
        lines.append(" ".join(row))
    Path(path).write_text("\n".join(lines) + "\n")
    return path


_IDENTITY_MAP = {n: n for n in JOINT_NAMES}


def _expected(frames_30, yaw_deg=0.0):
    """Rest pose rotated about +Z by yaw and translated, feet aligned to the floor."""
    out = []
    for xyz in frames_30:
        p = np.asarray(R.rotate_z(REST_POSITIONS - REST_POSITIONS[0], math.radians(yaw_deg)))
        out.append(p + REST_POSITIONS[0] + np.asarray(xyz))
    out = np.stack(out)
    out[..., 2] -= out[:10, list(FOOT_JOINTS), 2].min()
    return out


# ---------------------------------------------------------------------------------------------
# Parsing and forward kinematics on hand-made files
# ---------------------------------------------------------------------------------------------

def test_fk_rotation_order_xyz(tmp_path):
    p = tmp_path / "tiny.bvh"
    p.write_text(_tiny("Xrotation Yrotation Zrotation"))
    f = bvh.parse_bvh(p)
    assert f.skeleton.names == ("a", "b", "b_end")
    assert f.skeleton.parents == (-1, 0, 1)
    pos = bvh.bvh_forward_kinematics(f.skeleton, f.values)
    # Root at (1, 2, 3) turned 90 deg about Z: b at (1, 2, 3) + Rz(90) (10, 0, 0) = (1, 12, 3).
    np.testing.assert_allclose(pos[0, 1], [1, 12, 3], atol=1e-9)
    # b = Rx(90) Ry(0) Rz(90): Rz(90) (0,5,0) = (-5,0,0); Rx keeps it; root Rz(90) -> (0,-5,0).
    np.testing.assert_allclose(pos[0, 2], [1, 7, 3], atol=1e-9)


def test_fk_rotation_order_zyx(tmp_path):
    p = tmp_path / "tiny.bvh"
    # Same angles in file order Z, Y, X (values "90 0 90" now mean Z=90, Y=0, X=90).
    p.write_text(_tiny("Zrotation Yrotation Xrotation"))
    f = bvh.parse_bvh(p)
    pos = bvh.bvh_forward_kinematics(f.skeleton, f.values)
    # Rz(90) Rx(90) (0,5,0): Rx -> (0,0,5), Rz keeps it, root Rz keeps it: (1, 12, 8).
    np.testing.assert_allclose(pos[0, 2], [1, 12, 8], atol=1e-9)


def test_position_channels_anywhere_and_whitespace(tmp_path):
    p = tmp_path / "odd.bvh"
    text = _tiny("Zrotation Xrotation Yrotation",
                 root_channels="Zrotation Xposition Yrotation Yposition Xrotation Zposition",
                 frames=("90   1\t0 2 0   3 0 0 0",), sep="   ")
    p.write_text(text.replace("\n", "\r\n"))  # Windows line ends too
    f = bvh.parse_bvh(p)
    pos = bvh.bvh_forward_kinematics(f.skeleton, f.values)
    np.testing.assert_allclose(pos[0, 0], [1, 2, 3], atol=1e-9)
    np.testing.assert_allclose(pos[0, 1], [1, 12, 3], atol=1e-9)
    np.testing.assert_allclose(pos[0, 2], [-4, 12, 3], atol=1e-9)


def test_euler_convention_matches_rotations_module():
    # The loader composes channels with SciPy on the host; it must equal the project convention.
    rng = np.random.default_rng(1)
    ang = rng.uniform(-180, 180, size=(7, 3))
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "ZXZ"):
        ours = np.asarray(R.euler_to_matrix(np.deg2rad(ang).astype(np.float32), order))
        np.testing.assert_allclose(Rotation.from_euler(order, ang, degrees=True).as_matrix(),
                                   ours, atol=1e-5)


def test_fk_partial_rotation_channels(tmp_path):
    p = tmp_path / "two.bvh"
    p.write_text(_tiny("Yrotation Zrotation", frames=("0 0 0 0 0 0 0 90",)))
    f = bvh.parse_bvh(p)
    pos = bvh.bvh_forward_kinematics(f.skeleton, f.values)
    np.testing.assert_allclose(pos[0, 2], [10 - 5, 0, 0], atol=1e-9)  # Rz(90) (0,5,0) = (-5,0,0)


@pytest.mark.parametrize("up,unit", [("z", 0.01), ("y", 0.01), ("y", 1.0), ("z", 0.001)])
def test_load_synthetic_known_positions(tmp_path, up, unit):
    # 61 frames at 60 fps walking +x at 1 m/s, turned 90 deg left (about up).
    T = 61
    frames = [((t / 60.0, 0.0, 0.0), 90.0) for t in range(T)]
    orders = ["ZYX", "XYZ", "YZX", "ZXY", "XZY", "YXZ"] * 4
    path = _smpl_bvh(tmp_path / f"walk_{up}.bvh", frames, fps=60.0, up=up, unit=unit,
                     orders=orders[:NUM_JOINTS])
    m = bvh.load_bvh(path, joint_map=_IDENTITY_MAP)
    assert m.fps == 30.0 and m.rotations is None and m.name == f"walk_{up}"
    assert m.num_frames == 31  # floor(60 * 30 / 60) + 1
    expect = _expected([(i / 30.0, 0.0, 0.0) for i in range(31)], yaw_deg=90.0)
    np.testing.assert_allclose(m.joints, expect, atol=2e-5)
    # Facing: the T-pose faces +X, turned 90 deg left it faces +Y.
    np.testing.assert_allclose(np.asarray(heading_direction(m.joints[0])), [0, 1, 0], atol=1e-5)


def test_load_overrides_fps_unit_up_name(tmp_path):
    frames = [((t / 120.0, 0.0, 0.0), 0.0) for t in range(13)]
    path = _smpl_bvh(tmp_path / "x.bvh", frames, fps=120.0, up="y", unit=0.01)
    # Header says 120 fps; claim 60: the clip is twice as long, so 13 frames -> 7 at 30 fps.
    m = bvh.load_bvh(path, fps=60.0, joint_map=_IDENTITY_MAP, up="y", unit=0.01, name="custom")
    assert m.name == "custom" and m.num_frames == 7
    np.testing.assert_allclose(m.joints, _expected([(2 * i / 120.0, 0, 0) for i in range(7)]),
                               atol=2e-5)
    # A wrong unit is taken at its word (half the size).
    m2 = bvh.load_bvh(path, joint_map=_IDENTITY_MAP, unit=0.005)
    assert standing_height(m2.joints) == pytest.approx(0.5 * standing_height(m.joints), rel=1e-4)


def test_mirrored_file_is_fixed_by_handedness(tmp_path):
    frames = [((t / 30.0, 0.0, 0.0), 0.0) for t in range(10)]
    good = bvh.load_bvh(_smpl_bvh(tmp_path / "g.bvh", frames, fps=30.0), joint_map=_IDENTITY_MAP)
    path = _smpl_bvh(tmp_path / "m.bvh", frames, fps=30.0, mirror=True)
    raw = bvh.load_bvh(path, joint_map=_IDENTITY_MAP, mirror=False)
    assert bvh.left_is_left(raw.joints) < -0.9   # L joints on the right: toes point backwards
    fixed = bvh.load_bvh(path, joint_map=_IDENTITY_MAP)
    assert bvh.left_is_left(fixed.joints) > 0.9
    np.testing.assert_allclose(fixed.joints, good.joints, atol=1e-5)


def test_joint_map_blend_and_builtin_detection(tmp_path):
    frames = [((0.0, 0.0, 0.0), 0.0)] * 3
    path = _smpl_bvh(tmp_path / "b.bvh", frames, fps=30.0)
    jm = dict(_IDENTITY_MAP, spine2=("spine1", "spine3", 0.5))
    m = bvh.load_bvh(path, joint_map=jm)
    mid = 0.5 * (m.joints[0, JOINT_INDEX["spine1"]] + m.joints[0, JOINT_INDEX["spine3"]])
    np.testing.assert_allclose(m.joints[0, JOINT_INDEX["spine2"]], mid, atol=1e-6)
    assert bvh.detect_rig(list(JOINT_NAMES)) is None
    names_cc = {n for e in bvh.CC_BASE_MAP.values() for n in ([e] if isinstance(e, str) else e[:2])}
    assert bvh.detect_rig(sorted(names_cc) + ["extra"]) == "cc_base"
    names_cmu = {n for e in bvh.CMU_ASF_MAP.values()
                 for n in ([e] if isinstance(e, str) else e[:2])}
    assert bvh.detect_rig(sorted(names_cmu)) == "cmu_asf"
    with pytest.raises(ValueError, match="not project joints"):
        bvh.load_bvh(path, joint_map={"L_thumb": "spine1"})


def test_short_nan_gap_is_filled_with_warning(tmp_path):
    frames = [((t / 30.0, 0.0, 0.0), 0.0) for t in range(20)]
    path = _smpl_bvh(tmp_path / "gap.bvh", frames, fps=30.0, nan_frames=(5, 6, 7))
    with pytest.warns(UserWarning, match=r"gap\.bvh.*3 frame"):
        m = bvh.load_bvh(path, joint_map=_IDENTITY_MAP)
    assert not np.isnan(m.joints).any()
    np.testing.assert_allclose(m.joints, _expected([(t / 30.0, 0, 0) for t in range(20)]),
                               atol=2e-5)


# ---------------------------------------------------------------------------------------------
# Malformed input: MotionFormatError naming the file and the line / frame
# ---------------------------------------------------------------------------------------------

def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_truncated_file(tmp_path):
    p = _write(tmp_path, "trunc.bvh", _tiny(frames=("0 0 0 0 0 0 0 0 0",) * 3, header_frames=5))
    with pytest.raises(MotionFormatError, match=r"trunc\.bvh.*truncated.*Frames: 5.*3 frame.*"
                                                r"line \d+.*frame 3"):
        bvh.parse_bvh(p)


def test_extra_frame_lines_are_ignored_with_warning(tmp_path):
    rows = ("1 2 3 0 0 0 0 0 0", "4 5 6 0 0 0 0 0 0", "7 8 9 0 0 0 0 0 0")
    p = _write(tmp_path, "extra.bvh", _tiny(frames=rows, header_frames=2))
    with pytest.warns(UserWarning, match=r"extra\.bvh: header says Frames: 2.*line 21"):
        f = bvh.parse_bvh(p)
    np.testing.assert_array_equal(f.values[:, :3], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(f.lines, [19, 20])


def test_wrong_value_count_names_line_and_frame(tmp_path):
    rows = ["0 0 0 0 0 0 0 0 0", "0 0 0 0 0 0 0 0", "0 0 0 0 0 0 0 0 0"]
    text = _tiny(frames=rows)
    p = _write(tmp_path, "count.bvh", text)
    line = text.splitlines().index(rows[1]) + 1
    with pytest.raises(MotionFormatError, match=rf"count\.bvh: line {line} \(frame 1\): 8 values"):
        bvh.parse_bvh(p)


def test_non_number_names_line(tmp_path):
    rows = ["0 0 0 0 0 0 0 0 0", "0 0 0 0 x 0 0 0 0"]
    text = _tiny(frames=rows)
    p = _write(tmp_path, "word.bvh", text)
    line = text.splitlines().index(rows[1]) + 1
    with pytest.raises(MotionFormatError, match=rf"word\.bvh: line {line} \(frame 1\): 'x'"):
        bvh.parse_bvh(p)


def test_missing_motion_section(tmp_path):
    text = _tiny().split("MOTION")[0]
    p = _write(tmp_path, "nomotion.bvh", text)
    with pytest.raises(MotionFormatError, match=r"nomotion\.bvh: no MOTION section"):
        bvh.load_bvh(p)


def test_bad_header_lines(tmp_path):
    p = _write(tmp_path, "ftime.bvh", _tiny(frame_time="fast"))
    with pytest.raises(MotionFormatError, match=r"ftime\.bvh: line 18: bad frame time"):
        bvh.parse_bvh(p)
    p = _write(tmp_path, "frames.bvh", _tiny().replace("Frames: 1", "Frames: many"))
    with pytest.raises(MotionFormatError, match=r"frames\.bvh: line 17: .*not an integer"):
        bvh.parse_bvh(p)
    p = _write(tmp_path, "brace.bvh", _tiny().replace("\t\t}\n", "\n", 1))
    with pytest.raises(MotionFormatError, match=r"brace\.bvh: line \d+: hierarchy not closed"):
        bvh.parse_bvh(p)
    p = _write(tmp_path, "chan.bvh", _tiny("Xrotation Yrotation Wrotation"))
    with pytest.raises(MotionFormatError, match=r"chan\.bvh: line 9: unknown channel 'Wrotation'"):
        bvh.parse_bvh(p)
    p = _write(tmp_path, "tok.bvh", _tiny().replace("JOINT b", "BONE b"))
    with pytest.raises(MotionFormatError, match=r"tok\.bvh: line 6: unexpected 'BONE'"):
        bvh.parse_bvh(p)


def test_unknown_rig_lists_missing_joints(tmp_path):
    p = _write(tmp_path, "rig.bvh", _tiny())
    with pytest.raises(MotionFormatError, match=r"rig\.bvh: unknown rig.*pelvis.*R_wrist"):
        bvh.load_bvh(p)
    # A partial map still names what is missing, and a map naming absent BVH joints says so.
    with pytest.raises(MotionFormatError, match=r"no BVH joint for project joints \['L_hip'"):
        bvh.load_bvh(p, joint_map={"pelvis": "a"})
    with pytest.raises(MotionFormatError, match=r"not in the file: \['zz'\]"):
        bvh.load_bvh(p, joint_map={n: "zz" if n == "head" else "a" for n in JOINT_NAMES})


def test_long_nan_gap_names_file_frame_and_line(tmp_path):
    frames = [((t / 30.0, 0.0, 0.0), 0.0) for t in range(30)]
    path = _smpl_bvh(tmp_path / "hole.bvh", frames, fps=30.0, nan_frames=range(10, 17))
    text = path.read_text().splitlines()
    line = text.index(next(s for s in text if "nan" in s)) + 1
    with pytest.raises(MotionFormatError, match=rf"hole\.bvh.*7 frames.*frame 10.*line {line}"):
        bvh.load_bvh(path, joint_map=_IDENTITY_MAP)


# ---------------------------------------------------------------------------------------------
# Real CMU captures (skipped when ../shared/data/cmu is absent)
# ---------------------------------------------------------------------------------------------

def _cmu_files():
    if not CMU.is_dir():
        return []
    files = [(p, None, 60.0) for p in sorted((CMU / "iclone").glob("*.bvh"))]
    amc = CMU / "amc2bvh" / "18_01.bvh"
    if amc.exists():
        files.append((amc, 120.0, 120.0))
    return files


_LOAD_SECONDS = []


@pytest.fixture(scope="module")
def cmu_loaded():
    import time

    files = _cmu_files()
    if not files:
        pytest.skip(f"CMU data not found at {CMU}")
    out = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t = time.perf_counter()
        for p, fps, src in files:
            out[p.stem] = bvh.load_bvh(p, fps=fps)
        _LOAD_SECONDS.append(time.perf_counter() - t)
    assert not [w for w in caught if "NaN" in str(w.message)]  # clean files: nothing filled
    return {k: (m, bvh.parse_bvh(p), src) for (p, _, src), (k, m) in zip(files, out.items())}


# Links whose ends are joints of the same rigid BVH bone (or adjacent pivots) keep their length
# exactly. The spine/neck links of the built-in maps span two BVH joints (SMPL-like points along
# the CC_Base spine; the CC neck->head link spans NeckTwist02 even with the plain names), so their
# length follows the spine's flexion by a few millimetres.
_MULTI_SEGMENT = {"spine1", "spine2", "spine3", "neck", "head", "L_collar", "R_collar"}


def test_cmu_all_files(cmu_loaded):
    assert len(cmu_loaded) == 31
    for stem, (m, parsed, src) in cmu_loaded.items():
        j = m.joints
        n_src = parsed.values.shape[0]
        assert m.fps == 30.0
        assert m.num_frames == math.floor((n_src - 1) * 30.0 / src) + 1, stem
        assert not np.isnan(j).any(), stem
        h = standing_height(j)
        assert 1.4 < h < 2.0, (stem, h)
        low = j[:, list(FOOT_JOINTS), 2].min(axis=1)             # lowest foot joint per frame
        assert abs(low[:10].min()) < 0.03, (stem, low[:10].min())
        if stem in ("005_05", "005_06"):
            # Modern dance: in the data the feet go through the floor for a few dozen frames
            # (005_05: a pointed toe 9.7 cm below its ankle with the ankle at floor level;
            # 005_06: the standing ankle 1-5 cm under the floor while the other leg is high).
            assert np.percentile(low, 1) > -0.07, (stem, np.percentile(low, 1))
            assert low.min() > -0.10, (stem, low.min())
        else:
            assert low.min() > -0.05, (stem, low.min())
        lengths = np.linalg.norm(j[:, 1:] - j[:, list(PARENTS[1:])], axis=-1)   # (T, 21)
        sd = lengths.std(axis=0)
        for k in range(1, NUM_JOINTS):
            limit = 0.005 if JOINT_NAMES[k] in _MULTI_SEGMENT else 0.001
            assert sd[k - 1] < limit, (stem, JOINT_NAMES[k], sd[k - 1])


def test_cmu_walks_face_their_travel(cmu_loaded):
    for stem in ("002_01", "005_01", "006_01"):
        if stem not in cmu_loaded:
            continue
        j = cmu_loaded[stem][0].joints
        disp = j[1:, 0, :2] - j[:-1, 0, :2]                      # pelvis travel per frame
        head = np.asarray(heading_direction(j[:-1]))[:, :2]
        assert float(np.mean(np.sum(head * disp, axis=-1))) > 0, stem
        total = j[-1, 0, :2] - j[0, 0, :2]
        assert np.linalg.norm(total) > 3.0, stem                 # they really walk (3.8-5.1 m)
        mean_head = head.mean(axis=0)
        cos = mean_head @ total / (np.linalg.norm(mean_head) * np.linalg.norm(total))
        assert cos > 0.9, (stem, cos)
    # The backward dribble walks the other way.
    if "006_06" in cmu_loaded:
        j = cmu_loaded["006_06"][0].joints
        head = np.asarray(heading_direction(j)).mean(axis=0)[:2]
        assert head @ (j[-1, 0, :2] - j[0, 0, :2]) < 0


def test_cmu_smpl_like_geometry(cmu_loaded):
    """Joints sit where SMPL's do: hips below the pelvis, spine up, shoulders under the neck,
    knees bending forward, toes forward, L on the left."""
    for stem in ("002_04", "18_01"):
        if stem not in cmu_loaded:
            continue
        j = cmu_loaded[stem][0].joints.astype(np.float64)
        fwd = np.asarray(heading_direction(j.astype(np.float32)), np.float64)
        left = np.cross([0.0, 0.0, 1.0], fwd)
        z = j[..., 2] - j[:, :1, 2]
        I = JOINT_INDEX
        med = lambda a: float(np.median(a))  # noqa: E731
        assert -0.13 < med(z[:, I["L_hip"]]) < -0.06 and -0.13 < med(z[:, I["R_hip"]]) < -0.06
        assert 0 < med(z[:, I["spine1"]]) < med(z[:, I["spine2"]]) < med(z[:, I["spine3"]])
        assert med(z[:, I["spine3"]]) < med(z[:, I["L_shoulder"]]) < med(z[:, I["neck"]])
        assert med(z[:, I["neck"]]) < med(z[:, I["head"]])
        assert med(z[:, I["L_collar"]]) < med(z[:, I["L_shoulder"]]) + 0.01
        for side, sign in (("L", 1.0), ("R", -1.0)):
            lat = np.sum((j[:, I[f"{side}_shoulder"]] - j[:, I["neck"]]) * left, axis=-1)
            assert sign * med(lat) > 0.12, (stem, side)
            lat_c = np.sum((j[:, I[f"{side}_collar"]] - j[:, I["neck"]]) * left, axis=-1)
            assert 0.02 < sign * med(lat_c) < sign * med(lat), (stem, side)  # collar inside
            knee = j[:, I[f"{side}_knee"]] - 0.5 * (j[:, I[f"{side}_hip"]]
                                                    + j[:, I[f"{side}_ankle"]])
            assert med(np.sum(knee * fwd, axis=-1)) > 0.02, (stem, side)   # knees bend forward
            toe = j[:, I[f"{side}_foot"]] - j[:, I[f"{side}_ankle"]]
            assert med(np.sum(toe * fwd, axis=-1)) > 0.05, (stem, side)    # toes point forward
        assert bvh.left_is_left(j) > 0.9


def test_cmu_autodetection(cmu_loaded):
    for stem, (m, parsed, _) in cmu_loaded.items():
        names = parsed.skeleton.names
        assert bvh.detect_rig(names) == ("cmu_asf" if stem == "18_01" else "cc_base"), stem
    # The CC files keep a Z-up hierarchy but their root rotation turns the body Y-up: up is
    # detected from the posed data. Overriding with the same values changes nothing.
    p = CMU / "iclone" / "002_01.bvh"
    auto = cmu_loaded["002_01"][0]
    same = bvh.load_bvh(p, up="y", unit=0.01, fps=60.0, joint_map="cc_base")
    np.testing.assert_allclose(same.joints, auto.joints, atol=1e-6)


def test_cmu_load_speed(cmu_loaded):
    # All 31 files (40 MB of text): ~2 s on the shared 2-core machine; generous bound for load.
    assert _LOAD_SECONDS and _LOAD_SECONDS[0] < 20.0, _LOAD_SECONDS

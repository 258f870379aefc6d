"""A generic BVH loader: any hierarchy, any channel layout, onto the project's 22 joints.

``load_bvh(path)`` parses the file, runs forward kinematics over the BVH hierarchy (vectorised
over frames), maps BVH joints onto the 22 SMPL joints of :mod:`humanx_jax.skeleton` with a name
map (built in: the CMU ASF names and the Character Creator "CC_Base" rig; or the caller's), and
converts to the project frame: Z up, metres, 30 fps, feet on the floor. It returns joint
positions only (``rotations=None``); rotations are derived from positions elsewhere.

BVH semantics used here:

* a joint's world position is ``parent_position + parent_rotation @ translation`` where the
  translation is its ``OFFSET``, with any ``X/Y/Zposition`` channels replacing that component
  (the usual exporter convention: position channels carry the full local translation);
* a joint's local rotation is the product of its rotation channels in the order they appear
  (``Zrotation Yrotation Xrotation`` gives ``Rz @ Ry @ Rx``, angles in degrees), the same
  convention as :func:`humanx_jax.rotations.euler_to_matrix`;
* ``End Site`` blocks become leaf joints named ``<parent>_end`` (usable in joint maps).

A joint map sends each project joint name to a BVH joint name, or to ``(name_a, name_b, t)``: the
point a fraction ``t`` of the way from joint ``a`` to joint ``b`` (for rigs whose joints sit in
other places along the spine than SMPL's; the point moves rigidly with the bone a->b).

Auto-detection, each overridable: the rig from the joint names (``joint_map=``), the up axis from
the posed data (``up=``: the mean head-above-ankles direction; rest offsets are not used since
rigs like CC_Base keep their rest orientation in the rotation channels), the unit from the body
height (``unit=``, metres per BVH unit), the frame rate from ``Frame Time`` (``fps=``), and the
handedness (``mirror=``: a left-handed file, or one whose L/R are swapped, shows up as the L_*
joints lying on the body's right, judged by the toes pointing backwards relative to the
hips/shoulders heading; it is mirrored across the sagittal plane).
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from pathlib import Path

import numpy as np

from scipy.spatial.transform import Rotation

from humanx_jax.data import ops
from humanx_jax.motion import Motion, MotionFormatError
from humanx_jax.skeleton import (JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, heading_direction,
                                 standing_height)

# One CMU ASF length unit: ASF files say ``length 0.45``, i.e. 1 unit = (1 / 0.45) inch.
CMU_UNIT = 0.0254 / 0.45

# ---------------------------------------------------------------------------------------------
# Built-in joint maps (project joint -> BVH joint, or (a, b, t) = a point along the bone a->b)
# ---------------------------------------------------------------------------------------------

# CMU ASF (amc2bvh). In ASF/BVH a joint sits at the *start* of its bone: ``lfemur`` is the hip
# (its offset from the root is the pelvis bone ``lhipjoint``), ``ltibia`` the knee, ``lfoot`` the
# ankle, ``ltoes`` the ball of the foot, ``lhumerus`` the shoulder, ``lradius`` the elbow,
# ``lwrist`` the wrist. ``lowerback`` and ``lclavicle``/``lowerneck`` have zero offsets (they sit
# on the root and the thorax), so the spine and collars use points along bones instead, placed to
# match SMPL's proportions (see the module tests for the check against the data).
CMU_ASF_MAP: dict[str, str | tuple[str, str, float]] = {
    "pelvis": "hip",
    "L_hip": "lfemur", "R_hip": "rfemur",
    "L_knee": "ltibia", "R_knee": "rtibia",
    "L_ankle": "lfoot", "R_ankle": "rfoot",
    "L_foot": "ltoes", "R_foot": "rtoes",
    # Root -> upperneck (the neck base: the shoulders sit just below it, as in SMPL) is split at
    # SMPL's fractions of pelvis -> neck (0.21 / 0.48 / 0.58). ``lowerback`` sits on the root.
    "spine1": ("lowerback", "upperback", 0.6),
    "spine2": ("upperback", "thorax", 0.3),
    "spine3": ("upperback", "thorax", 0.6),
    "neck": "upperneck",
    "head": "head",
    # ``lclavicle`` sits on the thorax; SMPL's collar is ~45% of the way out to the shoulder.
    "L_collar": ("lclavicle", "lhumerus", 0.45), "R_collar": ("rclavicle", "rhumerus", 0.45),
    "L_shoulder": "lhumerus", "R_shoulder": "rhumerus",
    "L_elbow": "lradius", "R_elbow": "rradius",
    "L_wrist": "lwrist", "R_wrist": "rwrist",
}

# Character Creator 3/4 "CC_Base" rig (iClone exports). The rig's joints sit elsewhere along the
# spine than SMPL's: CC_Base_Pelvis is level with the hip joints (SMPL's pelvis is ~9 cm above
# them) and Waist/Spine01 are close together, so pelvis and spine1-3 are points along the bones,
# placed at SMPL's fractions of the hip -> neck-base height (0.15 / 0.33 / 0.56 / 0.65).
CC_BASE_MAP: dict[str, str | tuple[str, str, float]] = {
    "pelvis": ("CC_Base_Pelvis", "CC_Base_Waist", 0.75),
    "L_hip": "CC_Base_L_Thigh", "R_hip": "CC_Base_R_Thigh",
    "L_knee": "CC_Base_L_Calf", "R_knee": "CC_Base_R_Calf",
    "L_ankle": "CC_Base_L_Foot", "R_ankle": "CC_Base_R_Foot",
    "L_foot": "CC_Base_L_ToeBase", "R_foot": "CC_Base_R_ToeBase",
    "spine1": ("CC_Base_Spine01", "CC_Base_Spine02", 0.3),
    "spine2": ("CC_Base_Spine02", "CC_Base_NeckTwist01", 0.1),
    "spine3": ("CC_Base_Spine02", "CC_Base_NeckTwist01", 0.27),
    "neck": "CC_Base_NeckTwist01",
    "head": "CC_Base_Head",
    "L_collar": "CC_Base_L_Clavicle", "R_collar": "CC_Base_R_Clavicle",
    "L_shoulder": "CC_Base_L_Upperarm", "R_shoulder": "CC_Base_R_Upperarm",
    "L_elbow": "CC_Base_L_Forearm", "R_elbow": "CC_Base_R_Forearm",
    "L_wrist": "CC_Base_L_Hand", "R_wrist": "CC_Base_R_Hand",
}

BUILTIN_MAPS: dict[str, dict] = {"cmu_asf": CMU_ASF_MAP, "cc_base": CC_BASE_MAP}

# Metres per unit tried by unit auto-detection (the one giving the most human height wins).
_UNIT_CANDIDATES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "cmu": CMU_UNIT}
_TYPICAL_HEIGHT = 1.7

# Rotations taking a file's up axis onto +Z (proper rotations: handedness is kept).
_UP_TO_Z = {
    "z": np.eye(3),
    "y": ops.Y_UP_TO_Z_UP_MATRIX.astype(np.float64),                # (x, y, z) -> (x, -z, y)
    "x": np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], np.float64),    # (x, y, z) -> (y, z, x)
    "-z": np.diag([1.0, -1.0, -1.0]),
    "-y": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float64),  # (x, y, z) -> (x, z, -y)
    "-x": np.array([[0, -1, 0], [0, 0, 1], [-1, 0, 0]], np.float64),
}

_HEADING_SAMPLES = 64

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclasses.dataclass(frozen=True)
class BVHSkeleton:
    """The hierarchy of a BVH file. J joints (End Sites included, as ``<parent>_end``).

    names: (J,) joint names; parents: (J,) parent index (-1 for a root; parents come first);
    offsets: (J, 3) OFFSET in file units; channels: per joint, its channel names in file order;
    channel_start: (J,) index of the joint's first channel in a frame line.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: tuple[int, ...]

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclasses.dataclass(frozen=True)
class BVHFile:
    """A parsed BVH: skeleton, frame values (N, C) float64 in file units/degrees, frame time (s),
    and the line number (1-based) of each frame's line (N,)."""

    skeleton: BVHSkeleton
    values: np.ndarray
    frame_time: float
    lines: np.ndarray


# ---------------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------------

def _hierarchy_tokens(lines: list[str], start: int, stop: int):
    for ln in range(start, stop):
        for tok in lines[ln].split():
            yield tok, ln + 1


def _parse_hierarchy(path: str, lines: list[str], stop: int) -> BVHSkeleton:
    toks = list(_hierarchy_tokens(lines, 0, stop))
    if not toks or toks[0][0].upper() != "HIERARCHY":
        ln = toks[0][1] if toks else 1
        raise MotionFormatError(f"{path}: line {ln}: expected 'HIERARCHY' at the start of the file")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    stack: list[int] = []   # open joints
    pending: int | None = None  # joint declared, waiting for '{'
    i = 1
    n = len(toks)

    def need(k: int, what: str):
        if i + k >= n:
            raise MotionFormatError(f"{path}: line {toks[-1][1]}: file ends inside the hierarchy "
                                    f"(expected {what})")

    def number(tok, ln, what):
        try:
            v = float(tok)
        except ValueError:
            raise MotionFormatError(f"{path}: line {ln}: {what}: {tok!r} is not a number") from None
        if not math.isfinite(v):
            raise MotionFormatError(f"{path}: line {ln}: {what} is not finite ({tok!r})")
        return v

    while i < n:
        tok, ln = toks[i]
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            need(1, "a joint name")
            if key == "JOINT" and not stack:
                raise MotionFormatError(f"{path}: line {ln}: JOINT outside any ROOT")
            name = toks[i + 1][0]
            if name in names:
                raise MotionFormatError(f"{path}: line {ln}: duplicate joint name {name!r}")
            names.append(name)
            parents.append(stack[-1] if (stack and key == "JOINT") else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            pending = len(names) - 1
            i += 2
        elif key == "END":
            need(1, "'Site'")
            if not stack:
                raise MotionFormatError(f"{path}: line {ln}: End Site outside any joint")
            parent = stack[-1]
            base = f"{names[parent]}_end"
            name, k = base, 1
            while name in names:
                k += 1
                name = f"{base}{k}"
            names.append(name)
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            pending = len(names) - 1
            i += 2
        elif tok == "{":
            if pending is None:
                raise MotionFormatError(f"{path}: line {ln}: '{{' without a joint")
            stack.append(pending)
            pending = None
            i += 1
        elif tok == "}":
            if not stack:
                raise MotionFormatError(f"{path}: line {ln}: unbalanced '}}'")
            stack.pop()
            i += 1
        elif key == "OFFSET":
            need(3, "three OFFSET values")
            if not stack:
                raise MotionFormatError(f"{path}: line {ln}: OFFSET outside a joint")
            offsets[stack[-1]] = [number(toks[i + 1 + a][0], toks[i + 1 + a][1], "OFFSET")
                                  for a in range(3)]
            i += 4
        elif key == "CHANNELS":
            need(1, "a channel count")
            if not stack:
                raise MotionFormatError(f"{path}: line {ln}: CHANNELS outside a joint")
            try:
                count = int(toks[i + 1][0])
            except ValueError:
                raise MotionFormatError(f"{path}: line {ln}: channel count {toks[i + 1][0]!r} "
                                        "is not an integer") from None
            need(1 + count, f"{count} channel names")
            chans = tuple(t for t, _ in toks[i + 2:i + 2 + count])
            for c, (_, cl) in zip(chans, toks[i + 2:i + 2 + count]):
                if c not in _CHANNELS:
                    raise MotionFormatError(f"{path}: line {cl}: unknown channel {c!r} (expected "
                                            f"one of {', '.join(_CHANNELS)})")
            if sum(c.endswith("rotation") for c in chans) > 3:
                raise MotionFormatError(f"{path}: line {ln}: more than 3 rotation channels")
            channels[stack[-1]] = chans
            i += 2 + count
        else:
            raise MotionFormatError(f"{path}: line {ln}: unexpected {tok!r} in the hierarchy")
    if stack or pending is not None:
        raise MotionFormatError(f"{path}: line {toks[-1][1]}: hierarchy not closed before MOTION "
                                "(missing '}')")
    if not names:
        raise MotionFormatError(f"{path}: no joints in the hierarchy")
    start, acc = [], 0
    for c in channels:
        start.append(acc)
        acc += len(c)
    return BVHSkeleton(tuple(names), tuple(parents), np.asarray(offsets, np.float64),
                       tuple(channels), tuple(start))


_FRAMES_RE = re.compile(r"^\s*Frames\s*:\s*(\S+)\s*$", re.IGNORECASE)
_FTIME_RE = re.compile(r"^\s*Frame\s+Time\s*:\s*(\S+)\s*$", re.IGNORECASE)


def parse_bvh(path) -> BVHFile:
    """Read a BVH file into its hierarchy and frame values (no kinematics).

    Raises MotionFormatError naming the file and line for: a malformed hierarchy, no MOTION
    section, a bad ``Frames:``/``Frame Time:`` header, a frame line with the wrong number of
    values or a non-number, and fewer frame lines than ``Frames:`` says. NaN values are kept.
    """
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise MotionFormatError(f"{path}: cannot read ({e})") from e
    lines = text.splitlines()
    motion_ln = next((k for k, s in enumerate(lines) if s.strip().upper() == "MOTION"), None)
    if motion_ln is None:
        raise MotionFormatError(f"{path}: no MOTION section (file has {len(lines)} lines)")
    skel = _parse_hierarchy(path, lines, motion_ln)

    k = motion_ln + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    m = _FRAMES_RE.match(lines[k]) if k < len(lines) else None
    if m is None:
        raise MotionFormatError(f"{path}: line {k + 1}: expected 'Frames: <count>' after MOTION")
    try:
        n_frames = int(m.group(1))
    except ValueError:
        raise MotionFormatError(f"{path}: line {k + 1}: frame count {m.group(1)!r} is not an "
                                "integer") from None
    if n_frames < 1:
        raise MotionFormatError(f"{path}: line {k + 1}: Frames: {n_frames} (need at least 1)")
    k += 1
    m = _FTIME_RE.match(lines[k]) if k < len(lines) else None
    if m is None:
        raise MotionFormatError(f"{path}: line {k + 1}: expected 'Frame Time: <seconds>'")
    try:
        frame_time = float(m.group(1))
    except ValueError:
        frame_time = float("nan")
    if not (frame_time > 0 and math.isfinite(frame_time)):
        raise MotionFormatError(f"{path}: line {k + 1}: bad frame time {m.group(1)!r}")
    k += 1

    nch = skel.num_channels
    rows: list[list[str]] = []
    line_no: list[int] = []
    for ln in range(k, len(lines)):
        parts = lines[ln].split()
        if not parts:
            continue
        if len(rows) == n_frames:
            # Extra lines after the declared frames: tolerated (some exporters append a
            # trailer) but never read as frames.
            warnings.warn(f"{path}: header says Frames: {n_frames}; ignoring the lines from "
                          f"line {ln + 1} on", stacklevel=2)
            break
        if len(parts) != nch:
            raise MotionFormatError(
                f"{path}: line {ln + 1} (frame {len(rows)}): {len(parts)} values, the hierarchy "
                f"has {nch} channels")
        rows.append(parts)
        line_no.append(ln + 1)
    if len(rows) < n_frames:
        raise MotionFormatError(
            f"{path}: truncated: header says Frames: {n_frames} but only {len(rows)} frame lines "
            f"follow (file ends at line {len(lines)}, frame {len(rows)} missing)")
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        for f, parts in enumerate(rows):
            for tok in parts:
                try:
                    float(tok)
                except ValueError:
                    raise MotionFormatError(f"{path}: line {line_no[f]} (frame {f}): {tok!r} is "
                                            "not a number") from None
        raise
    return BVHFile(skel, values, frame_time, np.asarray(line_no, np.int64))


# ---------------------------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------------------------

def _local_rotations(skel: BVHSkeleton, values: np.ndarray, joints=None) -> np.ndarray:
    """Local rotation matrices. values: (N, C) degrees -> (N, J, 3, 3) (identity where a joint has
    no rotation channel or is not in ``joints``, a set of indices; default all)."""
    N, J = values.shape[0], len(skel.names)
    out = np.broadcast_to(np.eye(3), (N, J, 3, 3)).copy()
    groups: dict[str, list[tuple[int, list[int]]]] = {}
    for j, chans in enumerate(skel.channels):
        if joints is not None and j not in joints:
            continue
        rot = [(c[0], skel.channel_start[j] + a) for a, c in enumerate(chans)
               if c.endswith("rotation")]
        if not rot:
            continue
        order = "".join(ax for ax, _ in rot)
        cols = [col for _, col in rot]
        # Pad 1-2 rotation channels to three with zero angles about the unused axes.
        for ax in "XYZ":
            if len(order) == 3:
                break
            if ax not in order:
                order += ax
                cols.append(-1)
        groups.setdefault(order, []).append((j, cols))
    padded = np.concatenate([values, np.zeros((N, 1))], axis=1)  # column -1 reads 0
    for order, members in groups.items():
        idx = np.array([j for j, _ in members])
        cols = np.array([c for _, c in members])              # (M, 3)
        angles = padded[:, cols].reshape(-1, 3)               # (N * M, 3) degrees
        # SciPy on the host (uppercase = intrinsic, R = R_a0 @ R_a1 @ R_a2): the same convention
        # as rotations.euler_to_matrix (checked in tests/test_bvh.py), without JAX compiling a
        # kernel for every new frame count.
        mats = Rotation.from_euler(order, angles, degrees=True).as_matrix()
        out[:, idx] = mats.reshape(N, len(members), 3, 3)
    return out


def _with_ancestors(skel: BVHSkeleton, names) -> set[int]:
    keep: set[int] = set()
    for n in names:
        j = skel.index(n)
        while j >= 0 and j not in keep:
            keep.add(j)
            j = skel.parents[j]
    return keep


def bvh_forward_kinematics(skel: BVHSkeleton, values, names=None) -> np.ndarray:
    """World positions of BVH joints (End Sites included) in file units and axes.

    values: (N, C) frame values as in the file (rotations in degrees). names: optional BVH joint
    names that are needed; only they and their ancestors are computed (the other rows are NaN).
    Returns (N, J, 3) float64.
    """
    values = np.asarray(values, np.float64)
    N, J = values.shape[0], len(skel.names)
    keep = set(range(J)) if names is None else _with_ancestors(skel, names)
    rot = _local_rotations(skel, values, keep)
    trans = np.broadcast_to(skel.offsets, (N, J, 3)).copy()
    for j, chans in enumerate(skel.channels):
        for a, c in enumerate(chans):
            if c.endswith("position"):
                trans[:, j, "XYZ".index(c[0])] = values[:, skel.channel_start[j] + a]
    pos = np.full((N, J, 3), np.nan)
    glob = np.empty((N, J, 3, 3))
    for j, p in enumerate(skel.parents):  # parents come before children (file order)
        if j not in keep:
            continue
        if p < 0:
            pos[:, j] = trans[:, j]
            glob[:, j] = rot[:, j]
        else:
            pos[:, j] = pos[:, p] + np.einsum("nab,nb->na", glob[:, p], trans[:, j])
            glob[:, j] = glob[:, p] @ rot[:, j]
    return pos


# ---------------------------------------------------------------------------------------------
# Rig mapping
# ---------------------------------------------------------------------------------------------

def _map_names(entry) -> tuple[str, ...]:
    return (entry,) if isinstance(entry, str) else (entry[0], entry[1])


def detect_rig(names) -> str | None:
    """Name of the built-in joint map whose joints all exist in ``names`` (None if none fits)."""
    have = set(names)
    for rig, jmap in BUILTIN_MAPS.items():
        if all(n in have for e in jmap.values() for n in _map_names(e)):
            return rig
    return None


def _resolve_map(path: str, skel: BVHSkeleton, joint_map) -> tuple[dict, str]:
    """The joint map to use: a built-in one detected from the names, updated by ``joint_map``."""
    rig = detect_rig(skel.names)
    if isinstance(joint_map, str):
        if joint_map not in BUILTIN_MAPS:
            raise ValueError(f"unknown built-in joint map {joint_map!r}; "
                             f"have {sorted(BUILTIN_MAPS)}")
        rig, joint_map = joint_map, None
    jmap = dict(BUILTIN_MAPS[rig]) if rig else {}
    if joint_map:
        bad = sorted(set(joint_map) - set(JOINT_NAMES))
        if bad:
            raise ValueError(f"joint_map has keys that are not project joints: {bad}; "
                             f"project joints are {list(JOINT_NAMES)}")
        jmap.update(joint_map)
        rig = rig or "custom"
    have = set(skel.names)
    missing = [j for j in JOINT_NAMES if j not in jmap]
    absent = sorted({n for j in JOINT_NAMES if j in jmap for n in _map_names(jmap[j])} - have)
    if missing or absent:
        shown = ", ".join(skel.names[:12]) + (" ..." if len(skel.names) > 12 else "")
        msg = f"{path}: unknown rig (BVH joints: {shown})"
        if missing:
            msg += f"; no BVH joint for project joints {missing}"
        if absent:
            msg += f"; joint map names BVH joints not in the file: {absent}"
        raise MotionFormatError(msg + "; pass joint_map={project_joint: bvh_joint, ...}")
    return jmap, rig


def map_joints(skel: BVHSkeleton, positions, jmap: dict) -> np.ndarray:
    """Project joints from BVH joint positions. positions: (N, J, 3) -> (N, 22, 3).

    jmap: project joint name -> BVH joint name or (name_a, name_b, t) (a point along a->b).
    """
    positions = np.asarray(positions)
    out = np.empty((positions.shape[0], NUM_JOINTS, 3), positions.dtype)
    for name, entry in jmap.items():
        k = JOINT_INDEX[name]
        if isinstance(entry, str):
            out[:, k] = positions[:, skel.index(entry)]
        else:
            a, b, t = entry
            pa, pb = positions[:, skel.index(a)], positions[:, skel.index(b)]
            out[:, k] = pa + float(t) * (pb - pa)
    return out


# ---------------------------------------------------------------------------------------------
# Frame conversion
# ---------------------------------------------------------------------------------------------

def detect_up(joints) -> str:
    """Up axis ('x', 'y', 'z', '-x', '-y', '-z') of mapped joints (N, 22, 3) in file axes.

    The mean direction from the ankles to the head over all frames (people are upright most of
    the time, and even lying down the average over a clip rarely points sideways).
    """
    j = np.asarray(joints, np.float64)
    v = np.nanmean(j[:, JOINT_INDEX["head"]] - 0.5 * (j[:, JOINT_INDEX["L_ankle"]]
                                                      + j[:, JOINT_INDEX["R_ankle"]]), axis=0)
    a = int(np.argmax(np.abs(v)))
    return ("-" if v[a] < 0 else "") + "xyz"[a]


def detect_unit(joints_z_up) -> tuple[str, float]:
    """(name, metres per unit) making the standing height most human. joints: (N, 22, 3) Z-up."""
    h = standing_height(joints_z_up)
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"cannot measure the skeleton height (got {h})")
    best = min(_UNIT_CANDIDATES.items(), key=lambda kv: abs(math.log(h * kv[1] / _TYPICAL_HEIGHT)))
    return best


def left_is_left(joints) -> float:
    """Mean agreement in [-1, 1] between the body heading (hips/shoulders, L - R) and the toes.

    joints: (N, 22, 3) Z-up. Positive: the L_* joints are on the body's left (the toes point
    where skeleton.heading_direction says the body faces). Negative: mirrored.
    """
    j = np.asarray(joints, np.float64)
    # A fixed number of evenly spaced frames: one JAX compile per process, not per clip length.
    j = j[np.linspace(0, len(j) - 1, _HEADING_SAMPLES).round().astype(np.int64)]
    fwd = np.asarray(heading_direction(j.astype(np.float32)), np.float64)
    toe = 0.5 * ((j[:, 10] - j[:, 7]) + (j[:, 11] - j[:, 8]))
    toe[:, 2] = 0.0
    toe /= np.maximum(np.linalg.norm(toe, axis=-1, keepdims=True), 1e-8)
    return float(np.nanmean(np.sum(fwd * toe, axis=-1)))


def _snap_fps(fps: float) -> float:
    """1 / Frame Time, snapped to the nearest integer rate when within 0.1% (0.016667 -> 60)."""
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) <= 1e-3 * r else float(fps)


# ---------------------------------------------------------------------------------------------
# The loader
# ---------------------------------------------------------------------------------------------

def _with_line(e: MotionFormatError, bvh: BVHFile) -> MotionFormatError:
    """``e`` with the line of its frame appended (same type and attributes)."""
    f = getattr(e, "frame", None)
    if f is None or not 0 <= f < len(bvh.lines):
        return e
    msg = f"{e} [frame {f} is line {int(bvh.lines[f])}]"
    if isinstance(e, ops.DiscontinuityError):
        return ops.DiscontinuityError(msg, e.frame, e.distance)
    err = MotionFormatError(msg)
    err.frame = f
    return err


def load_bvh(path, fps: float | None = None, joint_map=None, up: str | None = None,
             unit: float | None = None, name: str | None = None, mirror: bool | None = None,
             max_gap: int = 5) -> Motion:
    """Load a BVH file as a project Motion: (T, 22, 3) Z-up metres at 30 fps, feet on the floor.

    path: the .bvh file. fps: the capture rate, overriding ``Frame Time`` (for files with a wrong
    header). joint_map: project joint -> BVH joint name or (a, b, t); updates the auto-detected
    built-in map (or names one: "cmu_asf", "cc_base"). up: the file's up axis ("y", "z", or
    "x"/"-y"/...; default auto). unit: metres per file unit (default auto: CMU ASF names -> the
    CMU unit, otherwise the unit among m/cm/mm/CMU giving the most human height). name: the
    Motion's name (default the file stem). mirror: mirror left/right after conversion (default
    auto, when the L_* joints are found on the body's right). max_gap: longest run of NaN frames
    filled by interpolation, and of frames rebuilt after a jump.

    Leading and trailing frames with a NaN are trimmed, with a warning. Then, in metres at the
    file's own rate, every step is checked against the physical bound
    (:func:`humanx_jax.data.ops.repair_discontinuities`): a bind or origin frame at either end
    is trimmed, a short excursion interpolated (both with a
    :class:`~humanx_jax.data.ops.FrameRepairWarning` naming the file and the frames), a long
    jump is a :class:`~humanx_jax.data.ops.DiscontinuityError` naming the frame and its line.

    Raises MotionFormatError naming the file (and line/frame) for malformed input or an unknown
    rig. Returns Motion(joints, fps=30, rotations=None, name=...).
    """
    path = str(path)
    bvh = parse_bvh(path)
    skel = bvh.skeleton
    jmap, rig = _resolve_map(path, skel, joint_map)
    src_fps = float(fps) if fps is not None else _snap_fps(1.0 / bvh.frame_time)
    if not (src_fps > 0 and math.isfinite(src_fps)):
        raise ValueError(f"{path}: fps must be positive, got {fps}")

    needed = sorted({n for e in jmap.values() for n in _map_names(e)})
    raw = map_joints(skel, bvh_forward_kinematics(skel, bvh.values, needed), jmap)  # (N, 22, 3)
    n_src = raw.shape[0]
    start, events = 0, []
    if not np.isfinite(raw).all():
        # Leading/trailing frames without every joint are trimmed; interior gaps are filled.
        start, stop = ops.complete_range(raw)
        if stop == 0:
            raise MotionFormatError(f"{path}: no frame has every mapped joint (all {n_src} "
                                    "frames have a NaN)")
        if start > 0:
            events.append({"kind": "missing", "action": "trimmed", "frames": [0, start - 1]})
        if stop < n_src:
            events.append({"kind": "missing", "action": "trimmed", "frames": [stop, n_src - 1]})
        raw = raw[start:stop]
        if not np.isfinite(raw).all():
            try:
                raw, _ = ops.fill_nan_gaps(raw, max_gap=max_gap, name=path, first_frame=start)
            except MotionFormatError as e:
                raise _with_line(e, bvh) from None
            raw = raw.astype(np.float64)

    up_axis = (up or detect_up(raw)).lower()
    if up_axis not in _UP_TO_Z:
        raise ValueError(f"{path}: up must be one of {sorted(_UP_TO_Z)}, got {up!r}")
    joints = raw @ _UP_TO_Z[up_axis].T
    if unit is None:
        try:
            unit = CMU_UNIT if rig == "cmu_asf" else detect_unit(joints)[1]
        except ValueError as e:
            raise MotionFormatError(f"{path}: {e}; pass unit=") from None
    joints = joints * float(unit)
    # The physical bound, in metres at the file's own rate, before resampling.
    try:
        rep = ops.repair_discontinuities(joints, src_fps, max_gap, path, first_frame=start)
    except ops.DiscontinuityError as e:
        raise _with_line(e, bvh) from None
    joints = rep.joints[rep.start:rep.stop].astype(np.float64)
    events = sorted(events + list(rep.events), key=lambda e: e["frames"][0])
    if events:
        warnings.warn(ops.FrameRepairWarning(f"{path}: {ops.describe_events(events)}", path,
                                             events), stacklevel=2)
    if mirror is None:
        mirror = left_is_left(joints) < 0.0
    if mirror:
        joints[..., 1] *= -1.0

    motion = Motion(joints.astype(np.float32), fps=src_fps,
                    name=name if name is not None else Path(path).stem)
    motion = ops.resample(motion, 30.0)
    return ops.align_floor(motion)

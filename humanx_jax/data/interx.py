"""Inter-X (Xu et al., CVPR 2024) loaders: skeletons, processed h5, raw SMPL-X parameters.

Layout of a dataset root (as released)::

    motions/<clip>/P1.npz, P2.npz     SMPL-X parameters, 120 fps, Y up: root_orient (T, 3),
                                      pose_body (T, 63) or (T, 21, 3), trans (T, 3), betas,
                                      gender (hands, jaw, eyes too; unused here)
    skeletons/<clip>/P1.npy, P2.npy   (T, 64, 3) joint positions, 120 fps, Y up, metres
    annots/interaction_order.pkl      dict clip -> 0 (P1 is the actor) or 1 (P2 is the actor)
    texts/<clip>.txt                  text descriptions, one per line
    splits/train.txt, val.txt, ...    clip names

plus the processed release (``processed_data/motions/{train,val,test}.h5``), see
:func:`load_interx_h5`. Every loader returns an Interaction in the project frame: Z up,
metres, 30 fps, both people on one floor, actor/reactor roles from the interaction order.

Axes. Inter-X's world is Y up; points go to Z up with
:func:`humanx_jax.data.ops.y_up_to_z_up` (matrix :func:`y_up_matrix`, ``W``). SMPL-X's body
frame (its zero pose) faces +Z with its left on +X and +Y up, the project's rest body faces
+X with its left on +Y and +Z up: ``C`` = :data:`SMPL_TO_BODY` maps the first onto the
second. So an SMPL-X root rotation ``R0`` becomes ``W R0 C^T`` and a local joint rotation
``Rj`` becomes ``C Rj C^T`` (:func:`smplx_to_quats`); with these, forward kinematics on the
project's rest skeleton gives the same posture as the SMPL-X body, in the Z-up world.

Skeletons. The (T, 64, 3) files are the optical motion capture skeleton, not SMPL joints: the
order is the one Inter-X's own skeleton viewer draws (its ``OPTITRACK_LIMBS``; indices of the
64-joint array): 0 hips; 1-4 one leg (thigh, shin, foot, toe) and 5 its toe end; 6-9 the
other leg and 10 its toe end; 11 abdomen, 12 chest; 13-16 one arm (shoulder, upper arm,
forearm, hand) and 17-36 its fingers; 37-40 the other arm and 41-60 its fingers; 61 neck,
62 head, 63 head end. ``layout="optitrack"`` (default) maps them onto the project's 22
joints (:data:`OPTITRACK_TO_PROJECT`): hips -> pelvis, thigh -> hip, shin -> knee,
foot -> ankle, toe -> foot, abdomen -> spine1, chest -> spine3, spine2 placed between them at
the rest pose's ratio, shoulder -> collar, upper arm -> shoulder, forearm -> elbow,
hand -> wrist, neck, head. Which leg and which arm is the left one is measured from the data
(toes point forward; left = up x forward), so it does not depend on the order.
``layout="smpl"`` instead takes the first 22 of the 64 as the SMPL body joints in SMPL order,
for files written that way. Units are found from the body size (metres, centimetres or
millimetres; ``unit=`` overrides).
"""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax import rotations as R
from humanx_jax import skeleton
from humanx_jax.data import readers
from humanx_jax.motion import Interaction, Motion, MotionFormatError
from humanx_jax.skeleton import NUM_JOINTS, REST_POSITIONS

INTERX_FPS = 120.0      # raw release: motions/ and skeletons/
H5_FPS = 30.0           # processed release: downsampled by 4
H5_ROWS = 56
H5_TRANSLATION_ROW = 55
SKELETON_JOINTS = 64
PEOPLE = ("P1", "P2")

# SMPL(-X) body frame (faces +Z, left +X, up +Y) -> project body frame (faces +X, left +Y, up +Z):
# project = C @ smpl, i.e. x' = z, y' = x, z' = y.
SMPL_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], np.float32)

# Optical skeleton joint (index into the 64) for each project joint, with the "A" chains
# (indices 1-4 and 13-16) taken as the left side; swapped per clip when the data says so.
OPTITRACK_TO_PROJECT: dict[str, int] = {
    "pelvis": 0, "L_hip": 1, "L_knee": 2, "L_ankle": 3, "L_foot": 4,
    "R_hip": 6, "R_knee": 7, "R_ankle": 8, "R_foot": 9,
    "spine1": 11, "spine3": 12,
    "L_collar": 13, "L_shoulder": 14, "L_elbow": 15, "L_wrist": 16,
    "R_collar": 37, "R_shoulder": 38, "R_elbow": 39, "R_wrist": 40,
    "neck": 61, "head": 62,
}
_LEG_A, _LEG_B = (1, 2, 3, 4), (6, 7, 8, 9)
_ARM_A, _ARM_B = (13, 14, 15, 16), (37, 38, 39, 40)
# spine2 between spine1 and spine3 at the rest pose's ratio of the two bone lengths.
_d1 = float(np.linalg.norm(REST_POSITIONS[6] - REST_POSITIONS[3]))
_d2 = float(np.linalg.norm(REST_POSITIONS[9] - REST_POSITIONS[6]))
SPINE2_RATIO = _d1 / (_d1 + _d2)
_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


# --------------------------------------------------------------------------------------------
# Axes and rotations
# --------------------------------------------------------------------------------------------

def y_up_matrix() -> np.ndarray:
    """W (3, 3): Inter-X's Y-up world -> the project's Z-up world, ``p_z = W @ p_y``.

    Read off :func:`humanx_jax.data.ops.y_up_to_z_up`, so points and rotations use one map.
    """
    from humanx_jax.data import ops

    return np.asarray(ops.y_up_to_z_up(np.eye(3, dtype=np.float32)), np.float32).T


def to_z_up(points) -> np.ndarray:
    """points: (..., 3) in Inter-X's Y-up world -> (..., 3) Z up."""
    return np.asarray(points, np.float32) @ y_up_matrix().T


def smplx_to_quats(root_orient, body_pose, w=None):
    """SMPL-X axis-angle pose -> the project's local quaternions.

    root_orient: (T, 3) global orientation in the Y-up world. body_pose: (T, 21, 3) local
    rotations of SMPL-X body joints 1..21 (the same joints, order and parents as the project's).
    w: (3, 3) world map (default :func:`y_up_matrix`). jnp; works under jit.
    -> (T, 22, 4) (w, x, y, z) in the project's rest frame, root in the Z-up world.
    """
    w = jnp.asarray(y_up_matrix() if w is None else w)
    c = jnp.asarray(SMPL_TO_BODY)
    r0 = R.axis_angle_to_matrix(jnp.asarray(root_orient, jnp.float32))
    rb = R.axis_angle_to_matrix(jnp.asarray(body_pose, jnp.float32))
    q0 = R.matrix_to_quat(w @ r0 @ c.T)
    qb = R.matrix_to_quat(c @ rb @ c.T)
    return jnp.concatenate([q0[:, None], qb], axis=1)


@jax.jit
def _quats_jit(root_orient, body_pose, w):
    return smplx_to_quats(root_orient, body_pose, w)


@jax.jit
def _h5_fk_jit(root_orient, body_pose, trans, w):
    """-> (joints (T, 22, 3) by FK on the rest skeleton, local quats (T, 22, 4))."""
    quats = smplx_to_quats(root_orient, body_pose, w)
    joints, _ = skeleton.forward_kinematics(quats, trans @ w.T, skeleton.rest_offsets())
    return joints, quats


def _quats(root_orient, body_pose) -> np.ndarray:
    """smplx_to_quats on the host, compiled once per bucket of clip lengths."""
    w = y_up_matrix()
    return readers.call_bucketed(lambda a, b: _quats_jit(a, b, w), root_orient, body_pose)


# --------------------------------------------------------------------------------------------
# Annotations
# --------------------------------------------------------------------------------------------

def read_interaction_order(path) -> dict[str, int]:
    """``annots/interaction_order.pkl`` -> {clip: 0 or 1} (0: P1 is the actor).

    The file is a Python pickle: load only files from a source you trust.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            d = pickle.load(f)  # noqa: S301 - the dataset's own annotation format
    except FileNotFoundError:
        raise
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise MotionFormatError(f"{path}: not a readable pickle ({e})") from e
    if not isinstance(d, Mapping):
        raise MotionFormatError(f"{path}: expected a dict clip -> 0/1, got {type(d).__name__}")
    out = {}
    for k, v in d.items():
        try:
            iv = int(np.asarray(v).reshape(()))
        except (TypeError, ValueError) as e:
            raise MotionFormatError(f"{path}: clip {k!r} has order {v!r}, expected 0 or 1") from e
        if iv not in (0, 1):
            raise MotionFormatError(f"{path}: clip {k!r} has order {iv}, expected 0 or 1")
        out[str(k)] = iv
    return out


def _p1_acts(order, clip: str, root: Path | None) -> bool:
    """Whether P1 is the actor. order: None, 0/1, a dict clip -> 0/1, or a pkl path."""
    src = "order"
    if order is None:
        pkl = None if root is None else root / "annots" / "interaction_order.pkl"
        if pkl is None or not pkl.is_file():
            missing = "" if pkl is None else f"{pkl} is missing; "
            warnings.warn(f"Inter-X clip {clip}: no interaction order given ({missing}pass "
                          "order=0 or 1); taking P1 as the actor", stacklevel=3)
            return True
        order, src = read_interaction_order(pkl), str(pkl)
    elif isinstance(order, (str, Path)):
        src = str(order)
        order = read_interaction_order(order)
    if isinstance(order, Mapping):
        if clip not in order:
            raise MotionFormatError(f"{src}: no interaction order for clip {clip!r}")
        order = order[clip]
    value = int(order)
    if value not in (0, 1):
        raise ValueError(f"interaction order must be 0 (P1 acts) or 1 (P2 acts), got {order!r}")
    return value == 0


def _texts(texts, clip: str, root: Path | None) -> tuple[str, ...]:
    """texts: None (``root/texts/<clip>.txt``), a folder of ``<clip>.txt``, or the lines."""
    if texts is None:
        return () if root is None else readers.read_lines(root / "texts" / f"{clip}.txt")
    if isinstance(texts, (str, Path)) and Path(texts).is_dir():
        return readers.read_lines(Path(texts) / f"{clip}.txt")
    if isinstance(texts, str):
        return (texts,)
    return tuple(str(t) for t in texts)


def interx_clips(root, split: str | None = None) -> list[str]:
    """Clip names of an Inter-X root, sorted.

    split: None -> every clip folder under ``skeletons/`` or ``motions/``; otherwise the names
    in ``splits/<split>.txt`` (e.g. "train", "val", "test", "all"), in file order.
    """
    root = Path(root)
    if split is not None:
        f = root / "splits" / f"{split}.txt"
        if not f.is_file():
            raise FileNotFoundError(f"{f}: no such Inter-X split file")
        return list(dict.fromkeys(readers.read_lines(f)))
    names: set[str] = set()
    for sub in ("skeletons", "motions"):
        d = root / sub
        if d.is_dir():
            names.update(p.name for p in d.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not names and not ((root / "skeletons").is_dir() or (root / "motions").is_dir()):
        raise FileNotFoundError(
            f"{root}: no skeletons/ or motions/ folder (is it an Inter-X root?)")
    return sorted(names)


# --------------------------------------------------------------------------------------------
# Skeletons (T, 64, 3)
# --------------------------------------------------------------------------------------------

def _side_sign(pts) -> tuple[float, float]:
    """Evidence that the A leg / A arm is on the body's left. pts: (T, 64, 3) Z up, metres.

    Forward is where the toes point (toe - ankle of both feet, horizontal); left = up x
    forward. Returns the median over frames of (A - B) . left for the hips and the upper arms:
    positive means A is the left side.
    """
    fwd = (pts[:, _LEG_A[3]] - pts[:, _LEG_A[2]]) + (pts[:, _LEG_B[3]] - pts[:, _LEG_B[2]])
    left = np.stack([-fwd[:, 1], fwd[:, 0], np.zeros_like(fwd[:, 0])], -1)
    left /= np.maximum(np.linalg.norm(left, axis=-1, keepdims=True), 1e-9)
    leg = np.nanmedian(np.sum((pts[:, _LEG_A[0]] - pts[:, _LEG_B[0]]) * left, -1))
    arm = np.nanmedian(np.sum((pts[:, _ARM_A[1]] - pts[:, _ARM_B[1]]) * left, -1))
    return float(leg), float(arm)


def optitrack_to_project(points) -> np.ndarray:
    """Inter-X optical skeleton -> the project's 22 joints.

    points: (T, 64, 3) already Z up (any unit). -> (T, 22, 3) in the same unit, left/right
    decided from the data (see the module docstring). NaN in points the map does not use
    (fingers, end sites) is ignored; NaN in used points stays NaN.
    """
    p = np.asarray(points, np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN medians
        leg, arm = _side_sign(p)
    idx = dict(OPTITRACK_TO_PROJECT)
    if leg < 0:  # the A leg is the right one
        for side_a, side_b in (("L_hip", "R_hip"), ("L_knee", "R_knee"), ("L_ankle", "R_ankle"),
                               ("L_foot", "R_foot")):
            idx[side_a], idx[side_b] = idx[side_b], idx[side_a]
    if arm < 0:
        for side_a, side_b in (("L_collar", "R_collar"), ("L_shoulder", "R_shoulder"),
                               ("L_elbow", "R_elbow"), ("L_wrist", "R_wrist")):
            idx[side_a], idx[side_b] = idx[side_b], idx[side_a]
    out = np.empty((p.shape[0], NUM_JOINTS, 3), np.float64)
    for j, n in enumerate(skeleton.JOINT_NAMES):
        if n != "spine2":
            out[:, j] = p[:, idx[n]]
    out[:, 6] = out[:, 3] + SPINE2_RATIO * (out[:, 9] - out[:, 3])
    return out.astype(np.float32)


def _unit_scale(joints, unit: str | float | None, path: Path) -> float:
    """Metres per file unit, from ``unit`` or from the body's size."""
    if unit is not None:
        if isinstance(unit, str):
            if unit not in _UNITS:
                raise ValueError(f"unit must be one of {sorted(_UNITS)} or a number, got {unit!r}")
            return _UNITS[unit]
        return float(unit)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        finite = joints[np.isfinite(joints).all(axis=(1, 2))]
    if len(finite) == 0:
        raise MotionFormatError(f"{path}: no frame has all body joints finite")
    h = skeleton.standing_height(finite)
    for scale in (1.0, 0.01, 0.001):
        if 0.8 <= h * scale <= 2.5:
            return scale
    raise MotionFormatError(
        f"{path}: implied standing height {h:.3g} is not a person's in m, cm or mm; "
        "pass unit= (metres per file unit)")


def read_interx_skeleton_person(path, fps: float | None = None, layout: str = "optitrack",
                                unit: str | float | None = None, max_gap: int = 5,
                                name: str | None = None) -> Motion:
    """One Inter-X skeleton file at its own frame rate (Z up, metres; no resampling).

    path: ``skeletons/<clip>/P{1,2}.npy``, (T, 64, 3), Y up. fps: source rate (default 120).
    layout: "optitrack" or "smpl" (see the module docstring). -> Motion (T, 22, 3), no rotations.
    """
    path = Path(path)
    if layout not in ("optitrack", "smpl"):
        raise ValueError(f"layout must be 'optitrack' or 'smpl', got {layout!r}")
    arr = readers.read_numpy(path, "Inter-X skeleton file")
    if arr.ndim != 3 or arr.shape[1:] != (SKELETON_JOINTS, 3) or arr.shape[0] < 1:
        raise MotionFormatError(
            f"{path}: an Inter-X skeleton file must be (T, {SKELETON_JOINTS}, 3) with T >= 1, "
            f"got shape {arr.shape}")
    pts = to_z_up(np.asarray(arr, np.float32))
    pts[~np.isfinite(pts)] = np.nan
    joints = optitrack_to_project(pts) if layout == "optitrack" else pts[:, :NUM_JOINTS]
    joints = joints * np.float32(_unit_scale(joints, unit, path))
    joints = readers.finite_joints(joints, path, max_gap)
    return Motion(joints, fps=fps or INTERX_FPS, name=name or f"{path.parent.name}/{path.stem}")


def load_interx_skeleton_person(path, fps: float | None = None, layout: str = "optitrack",
                                unit: str | float | None = None, align_floor: bool = True,
                                max_gap: int = 5, name: str | None = None) -> Motion:
    """One Inter-X skeleton file as a project Motion (30 fps, on the floor)."""
    m = read_interx_skeleton_person(path, fps=fps, layout=layout, unit=unit, max_gap=max_gap,
                                    name=name)
    return readers.finish_single(m, align_floor=align_floor, max_gap=max_gap, source=str(path))


def load_interx_skeleton(root, clip: str, order=None, texts=None, fps: float | None = None,
                         layout: str = "optitrack", unit: str | float | None = None,
                         align_floor: bool = True, max_gap: int = 5) -> Interaction:
    """One Inter-X clip from ``skeletons/<clip>/P1.npy, P2.npy`` (no body model needed).

    root: the Inter-X root. order: None (read ``annots/interaction_order.pkl``; P1 acts, with a
    warning, when it is missing), 0 (P1 acts), 1 (P2 acts), a dict or a pkl path.
    texts: None (``texts/<clip>.txt``), a folder, or the lines. fps: source rate (default 120).
    -> Interaction at 30 fps, Z up, metres, one floor for both; rotations are not stored
    (derive them from positions).
    """
    root = Path(root)
    clip = str(clip)
    people = [read_interx_skeleton_person(root / "skeletons" / clip / f"{p}.npy", fps=fps,
                                          layout=layout, unit=unit, max_gap=max_gap,
                                          name=f"{clip}/{p}") for p in PEOPLE]
    return readers.finish_pair(people[0], people[1], actor_is_first=_p1_acts(order, clip, root),
                               text=_texts(texts, clip, root), name=clip, align_floor=align_floor,
                               max_gap=max_gap,
                               sources=[root / "skeletons" / clip / f"{p}.npy" for p in PEOPLE])


# --------------------------------------------------------------------------------------------
# Processed h5 (T, 56, 6)
# --------------------------------------------------------------------------------------------

def interx_h5_clips(h5_path) -> list[str]:
    """Clip keys of a processed Inter-X h5 file, sorted."""
    import h5py

    h5_path = Path(h5_path)
    if not h5_path.is_file():
        raise FileNotFoundError(f"{h5_path}: no such file")
    try:
        with h5py.File(h5_path, "r") as f:
            return sorted(f.keys())
    except OSError as e:
        raise MotionFormatError(f"{h5_path}: not a readable HDF5 file ({e})") from e


def _h5_person(data: np.ndarray, slot: int, path: Path, clip: str, fps: float, max_gap: int,
               name: str) -> Motion:
    aa = data[:, :, 3 * slot:3 * slot + 3]
    used = np.concatenate([aa[:, :NUM_JOINTS], aa[:, H5_TRANSLATION_ROW:]], axis=1)
    used = readers.finite_rows(used, f"{path}[{clip}]",
                               f"person {slot + 1} rotations/translation", max_gap)
    w = y_up_matrix()
    joints, quats = readers.call_bucketed(lambda a, b, c: _h5_fk_jit(a, b, c, w), used[:, 0],
                                          used[:, 1:NUM_JOINTS], used[:, NUM_JOINTS])
    return Motion(joints, fps=fps, rotations=quats, name=name)


def load_interx_h5(h5_path, clip: str, texts=None, order=None, fps: float | None = None,
                   align_floor: bool = True, max_gap: int = 5) -> Interaction:
    """One clip of Inter-X's processed h5 release (``processed_data/motions/*.h5``).

    What the file holds (as Inter-X's ``preprocess/1_prepare_data.py`` writes it): one
    dataset per clip name, (T, 56, 6) float32, already downsampled to 30 fps, SMPL-X's Y-up
    world. Row r and columns ``0:3`` belong to P1, columns ``3:6`` to P2. Rows 0..54 are
    axis-angle rotations of the 55 SMPL-X joints (0 root/global orientation, 1-21 body,
    22 jaw, 23-24 eyes, 25-39 left hand, 40-54 right hand); row 55 is the root translation
    (SMPL-X ``transl``, both people shifted by P1's first-frame translation, vertical offset
    put on the ground by Inter-X). Only rows 0-21 and 55 are used.
    (The ``*_regen.h5`` variant made for reaction generation stores the actor in columns
    3:6 with the reactor first: load it with ``order=1``.)

    No positions are stored, so joints come from forward kinematics on the project's rest
    skeleton (:func:`humanx_jax.skeleton.forward_kinematics` with ``rest_offsets()``): bone
    lengths are the neutral rest's, not the person's, and the pelvis is put at the
    translation, so its height is only right after ``align_floor`` (default).

    texts: None (no text), a folder holding ``<clip>.txt`` (Inter-X's ``texts/``), or the lines.
    order: None (P1 acts, with a warning), 0/1, a dict clip -> 0/1, or the path of
    ``interaction_order.pkl``. fps: source rate (default 30).
    -> Interaction with joints (T, 22, 3) and rotations (T, 22, 4) per person.
    """
    import h5py

    h5_path = Path(h5_path)
    clip = str(clip)
    if not h5_path.is_file():
        raise FileNotFoundError(f"{h5_path}: no such file")
    try:
        f = h5py.File(h5_path, "r")
    except OSError as e:
        raise MotionFormatError(f"{h5_path}: not a readable HDF5 file ({e})") from e
    with f:
        if clip not in f:
            keys = sorted(f.keys())
            raise MotionFormatError(
                f"{h5_path}: no clip {clip!r} (it holds {len(keys)} clips, e.g. "
                f"{', '.join(keys[:3]) or 'none'})")
        data = np.asarray(f[clip][()])
    if data.ndim != 3 or data.shape[1:] != (H5_ROWS, 6) or data.shape[0] < 1:
        raise MotionFormatError(
            f"{h5_path}[{clip}]: expected (T, {H5_ROWS}, 6) with T >= 1, got shape {data.shape}")
    src_fps = fps or H5_FPS
    people = [_h5_person(data, s, h5_path, clip, src_fps, max_gap, f"{clip}/{p}")
              for s, p in enumerate(PEOPLE)]
    return readers.finish_pair(people[0], people[1], actor_is_first=_p1_acts(order, clip, None),
                               text=_texts(texts, clip, None), name=clip, align_floor=align_floor,
                               max_gap=max_gap,
                               sources=[f"{h5_path}[{clip}] {p}" for p in PEOPLE])


# --------------------------------------------------------------------------------------------
# Raw SMPL-X parameters (needs the body model)
# --------------------------------------------------------------------------------------------

class SMPLXUnavailable(FileNotFoundError):
    """The SMPL-X body model (the ``smplx`` package or its model files) is not available."""


_HOW_TO_GET_SMPLX = (
    "To use raw Inter-X SMPL-X parameters: `pip install smplx` (it needs PyTorch), download the "
    "SMPL-X model files (SMPLX_NEUTRAL.npz, ...) from https://smpl-x.is.tue.mpg.de (free "
    "registration) and pass their folder with --smplx-model DIR (smplx_model=DIR in Python). "
    "Without them, load Inter-X's skeletons/ (format interx-skeleton) or its processed h5 "
    "(format interx-h5) instead.")


def read_smplx_params(path, max_gap: int = 5) -> dict[str, np.ndarray | str]:
    """Validated SMPL-X parameters of one Inter-X ``P{1,2}.npz``.

    -> {"root_orient": (T, 3), "pose_body": (T, 21, 3), "trans": (T, 3), "betas": (B,),
    "gender": str}, float32, NaN gaps filled (MotionFormatError for missing keys, wrong
    shapes, or long gaps, naming the file).
    """
    path = Path(path)
    data = readers.read_numpy(path, "Inter-X SMPL-X parameter file")
    with data:
        missing = [k for k in ("root_orient", "pose_body", "trans") if k not in data.files]
        if missing:
            raise MotionFormatError(
                f"{path}: missing key(s) {', '.join(missing)} (has {sorted(data.files)})")
        root = np.asarray(data["root_orient"], np.float64)
        body = np.asarray(data["pose_body"], np.float64)
        trans = np.asarray(data["trans"], np.float64)
        betas = (np.asarray(data["betas"], np.float64).reshape(-1) if "betas" in data.files
                 else np.zeros(10))
        gender = "neutral"
        if "gender" in data.files:
            try:
                gender = str(np.asarray(data["gender"]).reshape(-1)[0])
            except ValueError:  # stored as a pickled object: not needed, keep neutral
                pass
    t = root.shape[0] if root.ndim == 2 else -1
    if root.ndim != 2 or root.shape[1] != 3 or t < 1:
        raise MotionFormatError(f"{path}: root_orient must be (T, 3), got {root.shape}")
    if body.shape in ((t, 63), (t, 21, 3)):
        body = body.reshape(t, 21, 3)
    else:
        raise MotionFormatError(
            f"{path}: pose_body must be (T, 63) or (T, 21, 3) with T = {t}, got {body.shape}")
    if trans.shape != (t, 3):
        raise MotionFormatError(f"{path}: trans must be (T, 3) with T = {t}, got {trans.shape}")
    packed = readers.finite_rows(np.concatenate([root[:, None], body, trans[:, None]], 1), path,
                                 "SMPL-X parameters", max_gap)
    return {"root_orient": packed[:, 0], "pose_body": packed[:, 1:22], "trans": packed[:, 22],
            "betas": betas.astype(np.float32), "gender": gender.lower()}


def _smplx_model_file(smplx_model, gender: str) -> tuple[Path | None, list[str]]:
    problems = []
    if smplx_model is None:
        problems.append("no SMPL-X model folder was given")
        return None, problems
    d = Path(smplx_model)
    if not d.is_dir():
        problems.append(f"the SMPL-X model folder {d} does not exist")
        return None, problems
    tried = []
    for folder in (d, d / "smplx"):
        for ext in ("npz", "pkl"):
            f = folder / f"SMPLX_{gender.upper()}.{ext}"
            tried.append(str(f))
            if f.is_file():
                return f, problems
    problems.append(f"no SMPLX_{gender.upper()}.npz/.pkl in {d} (looked for {', '.join(tried)})")
    return None, problems


def _smplx_joints(params: dict, smplx_model, gender: str | None, path: Path,
                  chunk: int = 512) -> np.ndarray:
    """SMPL-X body joints 0..21 in Inter-X's Y-up world. -> (T, 22, 3) metres."""
    g = (gender or "neutral").lower()
    model_file, problems = _smplx_model_file(smplx_model, g)
    try:
        import smplx
        import torch
    except ImportError as e:
        problems.insert(0, f"the smplx package is not installed ({e})")
    if problems:
        raise SMPLXUnavailable(f"{path}: cannot compute joints: {'; '.join(problems)}. "
                               + _HOW_TO_GET_SMPLX)
    t = params["root_orient"].shape[0]
    n = min(chunk, t)
    model = smplx.SMPLX(model_path=str(model_file), gender=g, ext=model_file.suffix[1:],
                        num_betas=params["betas"].shape[0], use_pca=False, batch_size=n)
    betas = torch.as_tensor(np.repeat(params["betas"][None], n, 0))
    zeros = {k: torch.zeros(n, d) for k, d in (
        ("left_hand_pose", 45), ("right_hand_pose", 45), ("jaw_pose", 3), ("leye_pose", 3),
        ("reye_pose", 3), ("expression", model.num_expression_coeffs))}
    out = []
    with torch.no_grad():
        for s in range(0, t, n):  # chunks of frames (host side); the last one padded to n
            idx = np.minimum(np.arange(s, s + n), t - 1)
            sel = {k: torch.as_tensor(np.asarray(params[k], np.float32)[idx].reshape(n, -1))
                   for k in ("root_orient", "pose_body", "trans")}
            res = model(global_orient=sel["root_orient"], body_pose=sel["pose_body"],
                        transl=sel["trans"], betas=betas, **zeros)
            out.append(res.joints[: min(n, t - s), :NUM_JOINTS].cpu().numpy())
    return np.concatenate(out, 0)


def read_interx_smplx_person(path, smplx_model, fps: float | None = None,
                             gender: str | None = None, max_gap: int = 5,
                             name: str | None = None) -> Motion:
    """One Inter-X ``P{1,2}.npz`` at its own frame rate (Z up, metres; no resampling).

    Parameters are validated first (MotionFormatError naming the file), then joints come from
    the SMPL-X body model (the ``smplx`` package with the model files in ``smplx_model``; hands,
    jaw and eyes at zero, which does not move the 22 body joints); SMPLXUnavailable says how to
    get them when missing. gender: None -> the neutral model (as Inter-X's own processing);
    "file" -> the file's ``gender``; or "male"/"female"/"neutral". fps: source rate (default 120).
    -> Motion with joints (T, 22, 3) from the body model and rotations (T, 22, 4).
    """
    path = Path(path)
    params = read_smplx_params(path, max_gap=max_gap)
    g = params["gender"] if gender == "file" else gender
    joints_y = _smplx_joints(params, smplx_model, g, path)
    joints = readers.finite_joints(to_z_up(joints_y), path, max_gap)
    quats = _quats(params["root_orient"], params["pose_body"])
    return Motion(joints, fps=fps or INTERX_FPS, rotations=quats,
                  name=name or f"{path.parent.name}/{path.stem}")


def load_interx_smplx_person(path, smplx_model=None, fps: float | None = None,
                             gender: str | None = None, align_floor: bool = True,
                             max_gap: int = 5, name: str | None = None) -> Motion:
    """One Inter-X ``P{1,2}.npz`` as a project Motion (30 fps, on the floor)."""
    m = read_interx_smplx_person(path, smplx_model, fps=fps, gender=gender, max_gap=max_gap,
                                 name=name)
    return readers.finish_single(m, align_floor=align_floor, max_gap=max_gap, source=str(path))


def load_interx_smplx(root, clip: str, smplx_model=None, order=None, texts=None,
                      fps: float | None = None, gender: str | None = None,
                      align_floor: bool = True, max_gap: int = 5) -> Interaction:
    """One Inter-X clip from the raw SMPL-X parameters ``motions/<clip>/P1.npz, P2.npz``.

    smplx_model: folder with the SMPL-X model files (``SMPLX_NEUTRAL.npz`` ..., directly or
    in ``smplx/``); needs the ``smplx`` package. order, texts: as :func:`load_interx_skeleton`.
    gender: as :func:`read_interx_smplx_person`. -> Interaction at 30 fps, Z up, one floor.
    """
    root = Path(root)
    clip = str(clip)
    people = [read_interx_smplx_person(root / "motions" / clip / f"{p}.npz", smplx_model, fps=fps,
                                       gender=gender, max_gap=max_gap, name=f"{clip}/{p}")
              for p in PEOPLE]
    return readers.finish_pair(people[0], people[1], actor_is_first=_p1_acts(order, clip, root),
                               text=_texts(texts, clip, root), name=clip, align_floor=align_floor,
                               max_gap=max_gap,
                               sources=[root / "motions" / clip / f"{p}.npz" for p in PEOPLE])


def load_interx_clip(root, clip: str, source: str = "skeleton", **kw) -> Interaction:
    """One Inter-X clip from its skeletons ("skeleton", :func:`load_interx_skeleton`) or its
    SMPL-X parameters ("smplx", :func:`load_interx_smplx`)."""
    if source == "skeleton":
        return load_interx_skeleton(root, clip, **kw)
    if source == "smplx":
        return load_interx_smplx(root, clip, **kw)
    raise ValueError(f"source must be 'skeleton' or 'smplx', got {source!r}")


__all__: Sequence[str] = (
    "INTERX_FPS", "H5_FPS", "SMPL_TO_BODY", "OPTITRACK_TO_PROJECT", "SMPLXUnavailable",
    "y_up_matrix", "to_z_up", "smplx_to_quats", "read_interaction_order", "interx_clips",
    "interx_h5_clips", "optitrack_to_project", "read_interx_skeleton_person",
    "load_interx_skeleton_person", "load_interx_skeleton", "load_interx_h5",
    "read_smplx_params", "read_interx_smplx_person", "load_interx_smplx_person",
    "load_interx_smplx", "load_interx_clip",
)

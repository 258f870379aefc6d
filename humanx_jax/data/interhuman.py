"""InterHuman (InterGen, Liang et al. 2024) loader.

Layout of a dataset root::

    motions_processed/person1/<id>.npy   (T, 492) float32, 30 fps, Z up, metres
    motions_processed/person2/<id>.npy   the partner over the same frames
    annots/<id>.txt                      three text descriptions, one per line
    train.txt  val.txt  test.txt         clip ids, one per line
    ignore_list.txt                      clip ids to leave out of every split

Of the 492 columns we read two blocks: ``0:66`` the 22 joint positions (x, y, z per joint in
HumanML3D order, which is the project's order) and ``186:312`` the rotations of body joints
1..21 in the continuous 6D form, each local to its parent.

Rotations. The 6D values are read in the convention of :mod:`humanx_jax.rotations` (the first
two *columns* of the rotation matrix); ``sixd_layout="rows"`` reads them as the first two rows
(PyTorch3D's ``matrix_to_rotation_6d``), which gives the transposed (inverse) rotations. The
root (joint 0) is not stored, so it is derived from positions: a body frame with X forward,
Y left and Z up built from the across-hips vector (L_hip - R_hip) and the pelvis -> spine1
direction, relative to the same frame of the project's rest pose (so the rest pose gives the
identity). InterHuman's rest frame (the SMPL template it was fitted with) need not be the
project's rest frame, so its 21 local rotations are kept as given and may not reproduce the
stored positions under :func:`humanx_jax.skeleton.forward_kinematics`; the representation
derives rotations from positions where they disagree. Positions are authoritative.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax import rotations as R
from humanx_jax.data import readers
from humanx_jax.motion import Interaction, Motion, MotionFormatError
from humanx_jax.skeleton import NUM_JOINTS, REST_POSITIONS

INTERHUMAN_FPS = 30.0
INTERHUMAN_DIM = 492
POSITION_COLUMNS = slice(0, 66)
ROTATION_COLUMNS = slice(186, 312)
SPLITS = ("train", "val", "test", "all")


def _body_frame(joints):
    """Rotation matrices of the hips/spine body frame. joints: (..., 22, 3) -> (..., 3, 3).

    Columns are the frame's axes in world: X forward, Y left, Z up, with up = pelvis -> spine1
    and left = L_hip - R_hip made orthogonal to up; forward = left x up.
    """
    j = jnp.asarray(joints)
    up = j[..., 3, :] - j[..., 0, :]
    up = up / jnp.maximum(jnp.linalg.norm(up, axis=-1, keepdims=True), 1e-8)
    left = j[..., 1, :] - j[..., 2, :]
    left = left - jnp.sum(left * up, axis=-1, keepdims=True) * up
    left = left / jnp.maximum(jnp.linalg.norm(left, axis=-1, keepdims=True), 1e-8)
    fwd = jnp.cross(left, up)
    return jnp.stack([fwd, left, up], axis=-1)


def root_orientation_from_joints(joints):
    """Global root (pelvis) orientation from hip and spine positions.

    joints: (..., 22, 3) world positions. -> (..., 4) (w, x, y, z) quaternions: the rotation
    taking the rest pose's hips/spine frame (:data:`humanx_jax.skeleton.REST_POSITIONS`) onto
    the observed one, so a body posed by forward kinematics with root rotation q gives back q.
    jnp; works under jit and vmap.
    """
    m = _body_frame(joints)
    m_rest = _body_frame(jnp.asarray(REST_POSITIONS, m.dtype))
    return R.matrix_to_quat(m @ m_rest.T)


@jax.jit
def _convert(d6, joints):
    """d6: (T, 21, 6), joints: (T, 22, 3) -> (local quats (T, 21, 4), root quats (T, 4))."""
    return R.sixd_to_quat(d6), root_orientation_from_joints(joints)


def _read_array(path: Path) -> np.ndarray:
    arr = readers.read_numpy(path, "InterHuman motion file")
    if arr.ndim != 2 or arr.shape[1] != INTERHUMAN_DIM or arr.shape[0] < 1:
        raise MotionFormatError(
            f"{path}: an InterHuman person file must be (T, {INTERHUMAN_DIM}) with T >= 1, "
            f"got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise MotionFormatError(f"{path}: expected numbers, got dtype {arr.dtype}")
    return arr


def read_interhuman_person(path, fps: float | None = None, sixd_layout: str = "columns",
                           max_gap: int = 5, name: str | None = None) -> Motion:
    """One InterHuman person file at its own frame rate (no resampling, no floor alignment).

    path: ``.../person{1,2}/<id>.npy`` of shape (T, 492). fps: source frame rate (default 30).
    sixd_layout: "columns" (default, the project's 6D) or "rows" (see the module docstring).
    -> Motion with joints (T, 22, 3) and rotations (T, 22, 4) (root derived from the hips);
    leading/trailing frames with a missing value are NaN (``readers.finish_single`` /
    ``finish_pair`` trim them), interior gaps are filled (``readers.finite_joints``).
    """
    path = Path(path)
    if sixd_layout not in ("columns", "rows"):
        raise ValueError(f"sixd_layout must be 'columns' or 'rows', got {sixd_layout!r}")
    arr = _read_array(path)
    t = arr.shape[0]
    joints = readers.finite_joints(arr[:, POSITION_COLUMNS].reshape(t, NUM_JOINTS, 3), path,
                                   max_gap)
    d6 = readers.finite_rows(arr[:, ROTATION_COLUMNS].reshape(t, NUM_JOINTS - 1, 6), path,
                             "6D rotations (columns 186:312)", max_gap)
    norms = np.linalg.norm(d6.reshape(t, NUM_JOINTS - 1, 2, 3), axis=-1)
    if (norms < 1e-6).any():
        f, jnt = np.argwhere((norms < 1e-6).any(-1))[0]
        raise MotionFormatError(
            f"{path}: degenerate 6D rotation (a zero column) at frame {f}, joint {jnt + 1}")
    local, root = readers.call_bucketed(_convert, d6, joints)
    if sixd_layout == "rows":
        local = local * np.array([1.0, -1.0, -1.0, -1.0], np.float32)  # conjugate = transpose
    rot = np.concatenate([root[:, None], local], axis=1)
    return Motion(joints, fps=fps or INTERHUMAN_FPS, rotations=rot,
                  name=name or f"{path.parent.name}/{path.stem}")


def load_interhuman_person(path, fps: float | None = None, align_floor: bool = True,
                           sixd_layout: str = "columns", max_gap: int = 5,
                           name: str | None = None) -> Motion:
    """One InterHuman person file as a project Motion: 30 fps, on the floor.

    Arguments as :func:`read_interhuman_person`; align_floor: move the lowest foot joint of
    the first frames to z = 0 (:func:`humanx_jax.data.ops.align_floor`).
    """
    m = read_interhuman_person(path, fps=fps, sixd_layout=sixd_layout, max_gap=max_gap, name=name)
    return readers.finish_single(m, align_floor=align_floor, max_gap=max_gap, source=str(path))


def load_interhuman_clip(root, clip_id, swap: bool = False, fps: float | None = None,
                         align_floor: bool = True, sixd_layout: str = "columns",
                         max_gap: int = 5) -> Interaction:
    """One InterHuman clip as an Interaction (Z up, metres, 30 fps).

    root: the dataset root (holding ``motions_processed/``). clip_id: e.g. "1234".
    swap: False -> person1 is the actor and person2 the reactor; True -> the other way round.
    fps: source frame rate (default 30). align_floor: one vertical shift for both people
    that puts the lower one's feet on z = 0. The text is ``annots/<id>.txt`` (one description
    per line; empty when the file is missing).
    """
    root = Path(root)
    clip_id = str(clip_id)
    base = root / "motions_processed"
    people = [read_interhuman_person(base / p / f"{clip_id}.npy", fps=fps, sixd_layout=sixd_layout,
                                     max_gap=max_gap, name=f"{clip_id}/{p}")
              for p in ("person1", "person2")]
    if people[0].num_frames != people[1].num_frames:
        raise MotionFormatError(
            f"{base / 'person1' / (clip_id + '.npy')} has {people[0].num_frames} frames but "
            f"{base / 'person2' / (clip_id + '.npy')} has {people[1].num_frames}")
    text = readers.read_lines(root / "annots" / f"{clip_id}.txt")
    return readers.finish_pair(people[0], people[1], actor_is_first=not swap, text=text,
                               name=clip_id, align_floor=align_floor, max_gap=max_gap,
                               sources=[base / p / f"{clip_id}.npy"
                                        for p in ("person1", "person2")])


def _ids(path: Path) -> list[str]:
    return list(readers.read_lines(path))


def interhuman_split(root, split: str) -> list[str]:
    """Clip ids of a split, in file order, without those in ``ignore_list.txt``.

    split: "train", "val", "test" (``<split>.txt`` at the root) or "all" (every
    ``motions_processed/person1/*.npy``). Raises FileNotFoundError when the split file is absent.
    """
    root = Path(root)
    if split not in SPLITS:
        raise ValueError(f"unknown InterHuman split {split!r}; expected one of {', '.join(SPLITS)}")
    if split == "all":
        folder = root / "motions_processed" / "person1"
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: no such folder (is {root} an InterHuman root?)")
        ids = sorted((p.stem for p in folder.glob("*.npy")),
                     key=lambda s: (0, int(s), s) if s.isdigit() else (1, 0, s))
    else:
        f = root / f"{split}.txt"
        if not f.is_file():
            raise FileNotFoundError(f"{f}: no such InterHuman split file")
        ids = _ids(f)
    ignore = set(_ids(root / "ignore_list.txt"))
    seen: set[str] = set()
    out = []
    for i in ids:
        if i not in ignore and i not in seen:
            seen.add(i)
            out.append(i)
    return out


def iter_interhuman(root, split: str, on_error: str = "raise", **kw) -> Iterator[Interaction]:
    """Yield the clips of a split as Interactions (see :func:`load_interhuman_clip` for ``kw``).

    on_error: "raise" (default) stops at the first malformed clip; "skip" warns and goes on.
    """
    import warnings

    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
    for clip_id in interhuman_split(root, split):
        try:
            yield load_interhuman_clip(root, clip_id, **kw)
        except (MotionFormatError, FileNotFoundError) as e:
            if on_error == "raise":
                raise
            warnings.warn(f"skipping InterHuman clip {clip_id}: {e}", stacklevel=2)

"""Writers of tiny, format-faithful fake datasets (InterHuman, Inter-X) for tests.

Every writer builds its people from a *known* motion — forward kinematics of a simple pose
sequence on the project's rest skeleton, in the project frame (Z up, metres) — and stores it
the way the real dataset does (InterHuman: (T, 492) columns; Inter-X: Y up, 120 fps, optical
skeleton / SMPL-X axis-angles / processed h5). The returned description holds the expected
project-frame result at 30 fps, so a loader test can compare against exact numbers.

Other tests may import it: ``from tests.fixtures import write_interhuman`` (or
``import fixtures`` with ``tests/`` on the path).
"""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from humanx_jax import rotations as R
from humanx_jax import skeleton

INTERX_CLIPS = ("G001T000A000R000", "G001T001A005R001")
INTERHUMAN_CLIPS = ("1", "2")
_SMPL_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # (x,y,z)->(x,-z,y)


@dataclasses.dataclass
class KnownMotion:
    """A person in the project frame: local (T, 22, 4), root (T, 3), joints (T, 22, 3)."""

    local: np.ndarray
    root: np.ndarray
    joints: np.ndarray
    fps: float

    def every(self, k: int) -> "KnownMotion":
        return KnownMotion(self.local[::k], self.root[::k], self.joints[::k], self.fps / k)


def _axis_quat(axis, angle) -> np.ndarray:
    """Quaternions (T, 4) of rotations by ``angle`` (T,) about a fixed unit ``axis`` (3,)."""
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    return np.asarray(R.axis_angle_to_quat(jnp.asarray(angle[:, None] * axis[None])), np.float64)


def known_motion(frames: int, fps: float, yaw0: float = 0.0, start=(0.0, 0.0),
                 phase: float = 0.0, speed: float = 0.4) -> KnownMotion:
    """A walking-like motion made by forward kinematics of a simple pose sequence.

    The root walks along its heading ``yaw0`` from ``start`` (x, y) at ``speed`` m/s while
    swaying in yaw and bobbing; hips swing, knees bend, elbows flex, the spine twists.
    -> KnownMotion with local quaternions (T, 22, 4), root (T, 3), joints (T, 22, 3).
    """
    t = np.arange(frames) / fps
    w = 2 * np.pi * 1.0 * t + phase
    n = skeleton.NUM_JOINTS
    local = np.zeros((frames, n, 4))
    local[..., 0] = 1.0
    yaw = yaw0 + 0.25 * np.sin(0.5 * w)
    q_yaw = _axis_quat([0, 0, 1], yaw)
    q_tilt = _axis_quat([0, 1, 0], 0.08 * np.sin(w))
    local[:, 0] = np.asarray(R.quat_mul(jnp.asarray(q_yaw), jnp.asarray(q_tilt)))
    local[:, 1] = _axis_quat([0, 1, 0], 0.4 * np.sin(w))          # L_hip swing
    local[:, 2] = _axis_quat([0, 1, 0], -0.4 * np.sin(w))         # R_hip swing
    local[:, 4] = _axis_quat([0, 1, 0], 0.3 + 0.3 * np.sin(w))    # L_knee bend
    local[:, 5] = _axis_quat([0, 1, 0], 0.3 - 0.3 * np.sin(w))    # R_knee bend
    local[:, 3] = _axis_quat([0, 0, 1], 0.15 * np.sin(w))         # spine twist
    local[:, 16] = _axis_quat([1, 0, 0], -1.1 - 0.1 * np.sin(w))  # L_shoulder: arm down
    local[:, 17] = _axis_quat([1, 0, 0], 1.1 + 0.1 * np.sin(w))   # R_shoulder: arm down
    local[:, 18] = _axis_quat([0, 0, 1], 0.6 + 0.4 * np.sin(w))   # L_elbow
    local[:, 19] = _axis_quat([0, 0, 1], -0.6 + 0.4 * np.sin(w))  # R_elbow
    local[:, 15] = _axis_quat([0, 1, 0], 0.1 * np.sin(w))         # head nod
    dist = speed * t
    root = np.stack([start[0] + dist * np.cos(yaw0), start[1] + dist * np.sin(yaw0),
                     0.92 + 0.02 * np.sin(2 * w)], -1)
    joints, _ = skeleton.forward_kinematics(jnp.asarray(local, jnp.float32),
                                            jnp.asarray(root, jnp.float32),
                                            skeleton.rest_offsets())
    return KnownMotion(local.astype(np.float32), root.astype(np.float32),
                       np.asarray(joints, np.float32), float(fps))


def pair_of_people(frames: int, fps: float, seed: int = 0) -> tuple[KnownMotion, KnownMotion]:
    """Two people facing each other about 1.5 m apart."""
    a = known_motion(frames, fps, yaw0=0.1 * seed, start=(0.0, 0.1 * seed), phase=0.3 * seed)
    b = known_motion(frames, fps, yaw0=np.pi + 0.1 * seed, start=(1.5, 0.2), phase=1.0 + seed,
                     speed=0.2)
    return a, b


def _write_lines(path: Path, lines) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{x}\n" for x in lines), encoding="utf-8")


# --------------------------------------------------------------------------------------------
# InterHuman
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class FakeInterHuman:
    root: Path
    clips: tuple[str, ...]
    people: dict[str, tuple[KnownMotion, KnownMotion]]   # clip -> (person1, person2), 30 fps
    texts: dict[str, tuple[str, ...]]
    splits: dict[str, list[str]]                          # as written, before the ignore list
    ignore: list[str]


def interhuman_array(m: KnownMotion, rng: np.random.Generator) -> np.ndarray:
    """(T, 492) float32: columns 0:66 positions, 186:312 6D rotations of joints 1..21, and
    random values in every other column (which a loader must not read)."""
    t = m.joints.shape[0]
    arr = rng.normal(size=(t, 492)).astype(np.float32)
    arr[:, 0:66] = m.joints.reshape(t, 66)
    arr[:, 186:312] = np.asarray(R.quat_to_6d(jnp.asarray(m.local[:, 1:]))).reshape(t, 126)
    return arr


def write_interhuman(root, frames: int = 40, clips=INTERHUMAN_CLIPS) -> FakeInterHuman:
    """An InterHuman root with ``clips`` (each two people, ``frames`` frames at 30 fps).

    Splits: train = all clips, val = the last, test = the first; ignore_list = the last clip.
    """
    root = Path(root)
    rng = np.random.default_rng(0)
    people, texts = {}, {}
    for i, c in enumerate(clips):
        a, b = pair_of_people(frames, 30.0, seed=i)
        people[c] = (a, b)
        for folder, m in (("person1", a), ("person2", b)):
            p = root / "motions_processed" / folder / f"{c}.npy"
            p.parent.mkdir(parents=True, exist_ok=True)
            np.save(p, interhuman_array(m, rng))
        texts[c] = (f"Two people greet each other ({c}).", f"One waves, the other nods ({c}).",
                    f"A friendly hello ({c}).")
        _write_lines(root / "annots" / f"{c}.txt", texts[c])
    splits = {"train": list(clips), "val": [clips[-1]], "test": [clips[0]]}
    for s, ids in splits.items():
        _write_lines(root / f"{s}.txt", ids)
    ignore = [clips[-1]]
    _write_lines(root / "ignore_list.txt", ignore)
    return FakeInterHuman(root, tuple(clips), people, texts, splits, ignore)


# --------------------------------------------------------------------------------------------
# Inter-X
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class FakeInterX:
    root: Path
    h5_path: Path
    clips: tuple[str, ...]
    people: dict[str, tuple[KnownMotion, KnownMotion]]   # clip -> (P1, P2) at 120 fps
    order: dict[str, int]                                 # 0: P1 acts
    texts: dict[str, tuple[str, ...]]
    right_first: dict[str, bool]                          # skeleton chains stored right side first


def to_y_up(points) -> np.ndarray:
    """Project Z-up points (..., 3) -> a Y-up world (inverse of (x,y,z)->(x,-z,y))."""
    return np.asarray(points, np.float64) @ _Y_TO_Z  # p_y = W^T p_z, as row vectors: p_z @ W


def optitrack_points(joints, right_first: bool = False) -> np.ndarray:
    """The project's (T, 22, 3) joints laid out as Inter-X's (T, 64, 3) optical skeleton.

    Indices as in Inter-X's skeleton viewer: 0 hips, 1-4 leg (thigh, shin, foot, toe) + 5 toe
    end, 6-9 other leg + 10, 11 abdomen, 12 chest, 13-16 arm (shoulder, upper arm, forearm,
    hand) + 17-36 fingers, 37-40 other arm + 41-60, 61 neck, 62 head, 63 head end. The first
    chains are the left ones unless ``right_first``. Same frame and unit as the input.
    """
    j = np.asarray(joints, np.float64)
    t = j.shape[0]
    p = np.zeros((t, 64, 3))
    legs = [(1, 4, 7, 10), (2, 5, 8, 11)]
    arms = [(13, 16, 18, 20), (14, 17, 19, 21)]
    if right_first:
        legs, arms = legs[::-1], arms[::-1]
    p[:, 0] = j[:, 0]
    for base, chain in zip((1, 6), legs):
        p[:, base:base + 4] = j[:, list(chain)]
        p[:, base + 4] = j[:, chain[3]] + 0.05 * (j[:, chain[3]] - j[:, chain[2]])  # toe end
    p[:, 11] = j[:, 3]
    p[:, 12] = j[:, 9]
    for base, chain in zip((13, 37), arms):
        p[:, base:base + 4] = j[:, list(chain)]
        hand_dir = j[:, chain[3]] - j[:, chain[2]]
        for k in range(20):  # fingers: points beyond the wrist
            p[:, base + 4 + k] = j[:, chain[3]] + (0.02 + 0.005 * k) * hand_dir
    p[:, 61] = j[:, 12]
    p[:, 62] = j[:, 15]
    p[:, 63] = j[:, 15] + np.array([0.0, 0.0, 0.1])
    return p


def smplx_params(m: KnownMotion) -> dict[str, np.ndarray]:
    """SMPL-X style parameters (Y-up world, SMPL body frame) of a known motion.

    The inverse of the loader's map: root ``W^T Q0 C``, joints ``C^T Qj C``, trans ``W^T root``.
    -> root_orient (T, 3), pose_body (T, 63), trans (T, 3) float32.
    """
    c = _SMPL_TO_BODY
    mats = np.asarray(R.quat_to_matrix(jnp.asarray(m.local)), np.float64)
    r0 = _Y_TO_Z.T @ mats[:, 0] @ c
    rb = c.T @ mats[:, 1:] @ c
    aa0 = np.asarray(R.matrix_to_axis_angle(jnp.asarray(r0, jnp.float32)))
    aab = np.asarray(R.matrix_to_axis_angle(jnp.asarray(rb, jnp.float32)))
    t = m.local.shape[0]
    return {"root_orient": aa0.astype(np.float32),
            "pose_body": aab.reshape(t, 63).astype(np.float32),
            "trans": to_y_up(m.root).astype(np.float32)}


def interx_h5_array(p1: KnownMotion, p2: KnownMotion, rng: np.random.Generator) -> np.ndarray:
    """(T, 56, 6) as Inter-X's processed h5: rows 0-54 axis-angles (root, 21 body, jaw, eyes,
    hands), row 55 translation; columns 0:3 P1, 3:6 P2. Jaw/eyes/hands are random."""
    t = p1.local.shape[0]
    out = np.zeros((t, 56, 6), np.float32)
    out[:, 22:55] = 0.1 * rng.normal(size=(t, 33, 6))
    for s, m in enumerate((p1, p2)):
        par = smplx_params(m)
        out[:, 0, 3 * s:3 * s + 3] = par["root_orient"]
        out[:, 1:22, 3 * s:3 * s + 3] = par["pose_body"].reshape(t, 21, 3)
        out[:, 55, 3 * s:3 * s + 3] = par["trans"]
    return out


def write_interx(root, frames: int = 97, clips=INTERX_CLIPS, orders=(0, 1),
                 right_first=(False, True), h5_name: str = "processed/motions/train.h5"
                 ) -> FakeInterX:
    """An Inter-X root with ``clips``: skeletons/ (T, 64, 3) and motions/ P1/P2.npz at 120 fps,
    Y up; annots/interaction_order.pkl (``orders``), texts/, splits/; and the processed h5
    (``h5_name`` under root) holding every clip at 30 fps (every 4th frame)."""
    import h5py

    root = Path(root)
    rng = np.random.default_rng(1)
    people, texts = {}, {}
    h5_path = root / h5_name
    h5_path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(h5_path, "w") as f:
        for i, c in enumerate(clips):
            a, b = pair_of_people(frames, 120.0, seed=i)
            people[c] = (a, b)
            for name, m in (("P1", a), ("P2", b)):
                sk = root / "skeletons" / c / f"{name}.npy"
                sk.parent.mkdir(parents=True, exist_ok=True)
                pts = optitrack_points(m.joints, right_first=right_first[i])
                np.save(sk, to_y_up(pts).astype(np.float32))
                mo = root / "motions" / c / f"{name}.npz"
                mo.parent.mkdir(parents=True, exist_ok=True)
                par = smplx_params(m)
                t = frames
                np.savez(mo, root_orient=par["root_orient"], pose_body=par["pose_body"],
                         trans=par["trans"], pose_lhand=np.zeros((t, 45), np.float32),
                         pose_rhand=np.zeros((t, 45), np.float32),
                         pose_jaw=np.zeros((t, 3), np.float32),
                         pose_eye=np.zeros((t, 6), np.float32),
                         betas=np.zeros((1, 10), np.float32), gender=np.array("neutral"))
            f.create_dataset(c, data=interx_h5_array(a.every(4), b.every(4), rng), dtype="f4")
            texts[c] = (f"One person pushes the other ({c}).", f"A shove and a step back ({c}).")
            _write_lines(root / "texts" / f"{c}.txt", texts[c])
    order = {c: int(o) for c, o in zip(clips, orders)}
    (root / "annots").mkdir(parents=True, exist_ok=True)
    with open(root / "annots" / "interaction_order.pkl", "wb") as fh:
        pickle.dump(order, fh)
    _write_lines(root / "splits" / "train.txt", clips[:1])
    _write_lines(root / "splits" / "test.txt", clips[1:])
    _write_lines(root / "splits" / "all.txt", clips)
    return FakeInterX(root, h5_path, tuple(clips), people, order, texts,
                      dict(zip(clips, right_first)))

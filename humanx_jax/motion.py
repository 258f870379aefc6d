"""Motion containers and the project's own ``.npz`` format.

A :class:`Motion` is one person: ``joints (T, 22, 3) float32`` in the world frame (Z up, metres)
at ``fps`` frames per second (30 after loading), with optional local joint rotations
``rotations (T, 22, 4)`` (``(w, x, y, z)`` quaternions relative to the parent, joint 0 global,
in the rest pose frame of :mod:`humanx_jax.skeleton`) and a body ``scale``.

An :class:`Interaction` is two people over the same frames: ``actor`` and ``reactor`` plus the
text descriptions.

On disk (``.npz``): single person ``joints``, ``fps``, optional ``rotations``, ``scale``, ``text``;
two-person ``actor_joints``, ``reactor_joints``, optional ``actor_rotations``,
``reactor_rotations``, ``actor_scale``, ``reactor_scale``, plus ``fps`` and ``text``.
Files are written to a temporary name and renamed, so a crash never leaves half a file.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import numpy as np

from humanx_jax.skeleton import FPS, NUM_JOINTS


class MotionFormatError(ValueError):
    """Malformed motion input. The message names the file and, where known, the frame or line."""


@dataclasses.dataclass
class Motion:
    joints: np.ndarray  # (T, 22, 3) float32
    fps: float = FPS
    rotations: np.ndarray | None = None  # (T, 22, 4) float32 local quaternions
    scale: float = 1.0
    text: tuple[str, ...] = ()
    name: str = ""

    def __post_init__(self):
        self.joints = np.asarray(self.joints, np.float32)
        if self.joints.ndim != 3 or self.joints.shape[1:] != (NUM_JOINTS, 3):
            raise MotionFormatError(
                f"{self.name or 'motion'}: joints must be (T, 22, 3), got {self.joints.shape}")
        if self.rotations is not None:
            self.rotations = np.asarray(self.rotations, np.float32)
            if self.rotations.shape != (len(self.joints), NUM_JOINTS, 4):
                raise MotionFormatError(
                    f"{self.name or 'motion'}: rotations must be (T, 22, 4) = "
                    f"{(len(self.joints), NUM_JOINTS, 4)}, got {self.rotations.shape}")
        self.fps = float(self.fps)
        self.scale = float(self.scale)
        self.text = tuple(self.text)

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    def slice(self, start: int, stop: int) -> "Motion":
        rot = None if self.rotations is None else self.rotations[start:stop]
        return dataclasses.replace(self, joints=self.joints[start:stop], rotations=rot)


@dataclasses.dataclass
class Interaction:
    actor: Motion
    reactor: Motion
    text: tuple[str, ...] = ()
    name: str = ""

    def __post_init__(self):
        if self.actor.num_frames != self.reactor.num_frames:
            raise MotionFormatError(
                f"{self.name or 'interaction'}: actor has {self.actor.num_frames} frames, "
                f"reactor {self.reactor.num_frames}")
        if abs(self.actor.fps - self.reactor.fps) > 1e-6:
            raise MotionFormatError(f"{self.name or 'interaction'}: actor and reactor fps differ")
        self.text = tuple(self.text)

    @property
    def num_frames(self) -> int:
        return self.actor.num_frames

    @property
    def fps(self) -> float:
        return self.actor.fps

    def swapped(self) -> "Interaction":
        """The same clip with the roles exchanged."""
        return dataclasses.replace(self, actor=self.reactor, reactor=self.actor)


def atomic_write(path, write_fn) -> Path:
    """Call ``write_fn(tmp_path)`` then rename onto ``path`` (same folder), never half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write_fn(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _text_array(text) -> np.ndarray:
    return np.array(list(text), dtype=np.str_)


def save_npz(path, item: Motion | Interaction) -> Path:
    """Write a Motion or Interaction in the project's npz format (atomically)."""
    arrays: dict[str, np.ndarray] = {}
    if isinstance(item, Interaction):
        for role in ("actor", "reactor"):
            m = getattr(item, role)
            arrays[f"{role}_joints"] = m.joints
            arrays[f"{role}_scale"] = np.float32(m.scale)
            if m.rotations is not None:
                arrays[f"{role}_rotations"] = m.rotations
        arrays["fps"] = np.float32(item.fps)
        arrays["text"] = _text_array(item.text)
        arrays["name"] = np.array(item.name)
    else:
        arrays["joints"] = item.joints
        arrays["fps"] = np.float32(item.fps)
        arrays["scale"] = np.float32(item.scale)
        arrays["text"] = _text_array(item.text)
        arrays["name"] = np.array(item.name)
        if item.rotations is not None:
            arrays["rotations"] = item.rotations

    def _write(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    return atomic_write(path, _write)


def _read_text(path: Path, data) -> tuple[str, ...]:
    """The ``text`` entry: one string (a 0-d array, as ``np.savez(..., text="...")`` writes it)
    or a list of strings -> tuple of str."""
    try:
        t = np.asarray(data["text"])
    except ValueError as e:  # an object array, unreadable without pickle
        raise MotionFormatError(f"{path}: 'text' must be a string or strings ({e})") from e
    if t.size == 0:
        return ()
    if t.dtype.kind not in "US":
        raise MotionFormatError(f"{path}: 'text' must be a string or strings, got dtype {t.dtype}")
    return tuple(str(x) for x in np.atleast_1d(t).reshape(-1))


def load_npz(path) -> Motion | Interaction:
    """Read the project's npz format: a Motion (``joints``) or an Interaction (``actor_joints``)."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise MotionFormatError(f"{path}: not a readable .npz file ({e})") from e
    keys = set(data.files)
    fps = float(data["fps"]) if "fps" in keys else 30.0
    text = _read_text(path, data) if "text" in keys else ()
    name = str(data["name"]) if "name" in keys else path.stem

    def person(prefix: str) -> Motion:
        jk = f"{prefix}joints"
        if jk not in keys:
            raise MotionFormatError(f"{path}: missing key {jk!r} (has {sorted(keys)})")
        rot = data[f"{prefix}rotations"] if f"{prefix}rotations" in keys else None
        scale = float(data[f"{prefix}scale"]) if f"{prefix}scale" in keys else 1.0
        try:
            return Motion(data[jk], fps=fps, rotations=rot, scale=scale, text=text, name=name)
        except MotionFormatError as e:
            raise MotionFormatError(f"{path}: {e}") from e

    if "actor_joints" in keys or "reactor_joints" in keys:
        return Interaction(person("actor_"), person("reactor_"), text=text, name=name)
    if "joints" not in keys:
        raise MotionFormatError(
            f"{path}: missing key 'joints' (or 'actor_joints'/'reactor_joints'); "
            f"has {sorted(keys)}")
    return person("")

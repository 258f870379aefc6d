"""One entry point for every motion source, and the checks all dataset loaders share.

``load_any(path)`` guesses the format of a file (or clip folder) and returns a
:class:`~humanx_jax.motion.Motion` for single-person sources or an
:class:`~humanx_jax.motion.Interaction` for two-person ones, always in the project's frame:
Z up, metres, 30 fps. ``load_actor(path)`` is what the CLI's ``--actor FILE`` uses.

Formats (``format=`` names, as the CLI's ``--format`` takes them):

=================  =====================================================================
``bvh``            any BVH file (:func:`humanx_jax.data.bvh.load_bvh`)
``npz``            the project's own npz (:func:`humanx_jax.motion.load_npz`)
``interhuman``     an InterHuman person file ``motions_processed/person{1,2}/<id>.npy``
                   (T, 492), or an InterHuman root folder with ``clip=``
``interx-skeleton`` an Inter-X ``skeletons/<clip>/P{1,2}.npy`` (T, 64, 3), its clip folder,
                   or an Inter-X root folder with ``clip=``
``interx-smplx``   an Inter-X ``motions/<clip>/P{1,2}.npz`` of SMPL-X parameters (needs
                   ``smplx_model=``), its clip folder, or an Inter-X root with ``clip=``
``interx-h5``      Inter-X's processed ``.h5`` (T, 56, 6) per clip; ``clip=`` picks one
=================  =====================================================================

A person file that sits in its dataset's layout next to its partner (``person1``/``person2``,
``P1``/``P2``) is loaded as the whole two-person clip unless ``pair=False``.

Every loader validates its input and raises :class:`~humanx_jax.motion.MotionFormatError`
naming the file (and the frame where one applies) for a wrong shape, missing keys, or NaN
gaps too long to fill; short NaN gaps are filled by linear interpolation with a warning
(:func:`humanx_jax.data.ops.fill_nan_gaps`).

Broken frames. Leading and trailing frames without the person (a joint missing: NaN or inf)
are trimmed with a warning and never refuse the rest; only interior gaps are limited to
``max_gap`` frames. Then, at the source frame rate and before resampling, every step is checked
against one physical bound, :data:`humanx_jax.data.ops.MAX_FRAME_DISPLACEMENT` (0.5 m of body
displacement, the median over the 22 joints, per 30 fps frame; scaled to the source rate):
leading/trailing outlier frames (a bind frame, an origin frame; at most
:data:`~humanx_jax.data.ops.MAX_EDGE_OUTLIER_SECONDS`) are trimmed, an interior excursion of at
most ``max_gap`` frames that comes back is interpolated, each with a
:class:`~humanx_jax.data.ops.FrameRepairWarning` naming the file and the frames; any other jump
is a :class:`~humanx_jax.data.ops.DiscontinuityError` (a MotionFormatError) naming the frame.
The two people of a clip are cut to the same frames. ``humanx data check`` lists what was found.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from humanx_jax.data.readers import (TARGET_FPS, align_floor_pair, bucket_length,  # noqa: F401
                                     call_bucketed, clean_frames, finish_pair, finish_single,
                                     finite_joints, finite_rows, floor_shift, keep_frames,
                                     read_lines, read_numpy, shift_z, to_fps)
from humanx_jax.motion import Interaction, Motion, MotionFormatError, load_npz
FORMATS: tuple[str, ...] = (
    "bvh", "npz", "interhuman", "interx-skeleton", "interx-smplx", "interx-h5",
)
_FORMAT_ALIASES = {
    "interx_h5": "interx-h5", "h5": "interx-h5", "interx-skel": "interx-skeleton",
    "interx_skeleton": "interx-skeleton", "interx_smplx": "interx-smplx", "smplx": "interx-smplx",
    "project": "npz",
}


def _npy_shape(path: Path) -> tuple[int, ...]:
    try:
        return tuple(np.load(path, mmap_mode="r", allow_pickle=False).shape)
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise MotionFormatError(f"{path}: not a readable .npy file ({e})") from e


def _npz_keys(path: Path) -> set[str]:
    try:
        with np.load(path, allow_pickle=False) as data:
            return set(data.files)
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise MotionFormatError(f"{path}: not a readable .npz file ({e})") from e


def guess_format(path) -> str:
    """The format name of a motion file or clip folder (one of :data:`FORMATS`).

    Decides from the extension, then an ``.npy``'s shape ((T, 492) InterHuman, (T, 64, 3)
    Inter-X skeleton) or an ``.npz``'s keys (``joints``/``actor_joints``: project format;
    ``root_orient``/``pose_body``/``trans``: Inter-X SMPL-X). Folders: an InterHuman root
    (``motions_processed/``), an Inter-X root (``skeletons/`` or ``motions/``; skeletons
    preferred) or an Inter-X clip folder (``P1.npy`` or ``P1.npz``).
    Raises MotionFormatError saying what was found when nothing matches.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    if p.is_dir():
        if (p / "motions_processed").is_dir():
            return "interhuman"
        if (p / "P1.npy").is_file() or (p / "P2.npy").is_file():
            return "interx-skeleton"
        if (p / "P1.npz").is_file() or (p / "P2.npz").is_file():
            return "interx-smplx"
        if (p / "skeletons").is_dir():
            return "interx-skeleton"
        if (p / "motions").is_dir():
            return "interx-smplx"
        raise MotionFormatError(
            f"{p}: folder is not a dataset root or clip folder I know (expected "
            "motions_processed/ for InterHuman, skeletons/ or motions/ for Inter-X, or "
            "P1.npy/P1.npz of an Inter-X clip)")
    ext = p.suffix.lower()
    if ext == ".bvh":
        return "bvh"
    if ext in (".h5", ".hdf5"):
        return "interx-h5"
    if ext == ".npy":
        shape = _npy_shape(p)
        if len(shape) == 2 and shape[1] == 492:
            return "interhuman"
        if len(shape) == 3 and shape[1:] == (64, 3):
            return "interx-skeleton"
        raise MotionFormatError(
            f"{p}: .npy of shape {shape} is neither an InterHuman person file (T, 492) nor an "
            "Inter-X skeleton (T, 64, 3)")
    if ext == ".npz":
        keys = _npz_keys(p)
        if "joints" in keys or "actor_joints" in keys or "reactor_joints" in keys:
            return "npz"
        if keys & {"root_orient", "pose_body", "trans"}:
            return "interx-smplx"
        raise MotionFormatError(
            f"{p}: .npz with keys {sorted(keys)} is neither the project format (joints or "
            "actor_joints/reactor_joints) nor Inter-X SMPL-X parameters (root_orient, "
            "pose_body, trans)")
    raise MotionFormatError(
        f"{p}: unknown motion file extension {ext!r} (known: .bvh, .npz, .npy, .h5)")


def _normalise_format(format: str | None) -> str | None:
    if format is None:
        return None
    f = format.strip().lower()
    f = _FORMAT_ALIASES.get(f, f)
    if f not in FORMATS:
        raise ValueError(f"unknown format {format!r}; expected one of {', '.join(FORMATS)}")
    return f


def _partner(p: Path, names: tuple[str, str]) -> Path | None:
    """The other person's file of a two-person layout, or None."""
    a, b = names
    if p.parent.name == a:
        q = p.parent.parent / b / p.name
    elif p.parent.name == b:
        q = p.parent.parent / a / p.name
    elif p.stem == a:
        q = p.with_name(b + p.suffix)
    elif p.stem == b:
        q = p.with_name(a + p.suffix)
    else:
        return None
    return q if q.is_file() else None


def _npz_project(p: Path, fps: float | None, max_gap: int,
                 align_floor: bool) -> Motion | Interaction:
    item = load_npz(p)

    def fix(m: Motion) -> Motion:
        j = finite_joints(m.joints, str(p), max_gap)
        rot = m.rotations
        if rot is not None and not np.isfinite(rot).all():
            rot = finite_rows(rot, str(p), "rotations", max_gap)
        return dataclasses.replace(m, joints=j, rotations=rot, fps=fps or m.fps)

    if isinstance(item, Interaction):
        actor, reactor = fix(item.actor), fix(item.reactor)
        return finish_pair(actor, reactor, actor_is_first=True, text=item.text, name=item.name,
                           align_floor=align_floor, max_gap=max_gap,
                           sources=(f"{p} (actor)", f"{p} (reactor)"))
    return finish_single(fix(item), align_floor=align_floor, max_gap=max_gap, source=str(p))


def load_any(path, format: str | None = None, fps: float | None = None,
             **kw) -> Motion | Interaction:
    """Load any supported motion source into the project frame (Z up, metres, 30 fps).

    path: a file or clip/dataset folder (see the module docstring for what is recognised).
    format: one of :data:`FORMATS` to skip guessing (aliases such as ``h5`` also work).
    fps: the source frame rate, overriding the file's header or the dataset's default
        (e.g. a BVH with a wrong ``Frame Time``); the result is still resampled to 30 fps.
    kw: passed to the format's loader, e.g. ``clip=`` (a dataset root or an h5 file),
        ``swap=`` (InterHuman: person2 acts), ``order=`` / ``texts=`` (Inter-X roles and texts),
        ``smplx_model=`` (raw Inter-X), ``pair=False`` (only this person's file),
        ``align_floor=`` (dataset formats align by default; the project npz is kept as saved
        unless ``align_floor=True``; BVH always aligns), ``max_gap=`` (longest NaN gap to
        fill), and for BVH ``joint_map=``, ``up=``, ``unit=``, ``name=``, ``mirror=``.
        Options given as None count as not given (so a CLI can pass its defaults through), and
        ``smplx_model`` is ignored by formats that do not need it.
    Returns a Motion for single-person sources, an Interaction for two-person ones.
    """
    p = Path(path)
    fmt = _normalise_format(format) or guess_format(p)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    kw = {k: v for k, v in kw.items() if v is not None}
    if fmt != "interx-smplx":
        kw.pop("smplx_model", None)
    pair = kw.pop("pair", None)
    max_gap = kw.get("max_gap", 5)

    if fmt == "bvh":
        from humanx_jax.data.bvh import load_bvh

        if kw.pop("align_floor", True) is not True:
            raise TypeError("format 'bvh' always aligns the floor (no align_floor=False)")
        return load_bvh(p, fps=fps, **kw)
    if fmt == "npz":
        _reject(kw, "npz", allowed={"max_gap", "align_floor"})
        return _npz_project(p, fps, max_gap, bool(kw.get("align_floor", False)))
    if fmt == "interhuman":
        from humanx_jax.data import interhuman as ih

        if p.is_dir():
            clip = _need_clip(kw, p)
            return ih.load_interhuman_clip(p, clip, fps=fps, **kw)
        if pair is not False and _partner(p, ("person1", "person2")) is not None:
            # The whole clip, whichever person's file was named (roles as usual: person1 acts
            # unless swap=True).
            return ih.load_interhuman_clip(p.parent.parent.parent, p.stem, fps=fps, **kw)
        kw.pop("swap", None)
        return ih.load_interhuman_person(p, fps=fps, **kw)
    if fmt in ("interx-skeleton", "interx-smplx"):
        from humanx_jax.data import interx as ix

        loader = ix.load_interx_skeleton if fmt == "interx-skeleton" else ix.load_interx_smplx
        person = (ix.load_interx_skeleton_person if fmt == "interx-skeleton"
                  else ix.load_interx_smplx_person)
        if p.is_dir():
            if "clip" in kw:  # dataset root
                return loader(p, kw.pop("clip"), fps=fps, **kw)
            # a clip folder: <root>/<skeletons|motions>/<clip>/
            return loader(p.parent.parent, p.name, fps=fps, **kw)
        if pair is not False and _partner(p, ("P1", "P2")) is not None:
            return loader(p.parent.parent.parent, p.parent.name, fps=fps, **kw)
        for k in ("order", "texts"):
            kw.pop(k, None)
        return person(p, fps=fps, **kw)
    if fmt == "interx-h5":
        from humanx_jax.data import interx as ix

        clip = kw.pop("clip", None)
        if clip is None:
            clips = ix.interx_h5_clips(p)
            if len(clips) != 1:
                raise ValueError(
                    f"{p}: holds {len(clips)} clips; say which with clip=, e.g. "
                    f"{', '.join(clips[:3])}")
            clip = clips[0]
        return ix.load_interx_h5(p, clip, fps=fps, **kw)
    raise AssertionError(fmt)  # pragma: no cover - _normalise_format guards this


def _need_clip(kw: dict, p: Path) -> str:
    if "clip" not in kw:
        raise ValueError(f"{p}: is a dataset root; say which clip with clip=")
    return str(kw.pop("clip"))


def _reject(kw: dict, fmt: str, allowed: set[str]) -> None:
    extra = set(kw) - allowed
    if extra:
        raise TypeError(f"format {fmt!r} takes no option(s) {', '.join(sorted(extra))}")


def load_actor(path, format: str | None = None, fps: float | None = None, role: str = "actor",
               **kw) -> Motion:
    """The actor motion of any source (for the CLI's ``--actor FILE``).

    A two-person source gives its ``role`` ("actor" or "reactor") person, carrying the clip's
    text; a single-person source gives its Motion. Arguments as :func:`load_any`.
    """
    if role not in ("actor", "reactor"):
        raise ValueError(f"role must be 'actor' or 'reactor', got {role!r}")
    item = load_any(path, format=format, fps=fps, **kw)
    if isinstance(item, Interaction):
        m = getattr(item, role)
        if not m.text and item.text:
            m = dataclasses.replace(m, text=item.text)
        return m
    return item


def load_bvh_split(folder: str | None,
                   holdout: tuple[str, ...]) -> tuple[list[Motion], list[Motion]]:
    """(train Motions, held-out Motions) from a folder of BVH captures (the CMU trials of
    ``tracker.cmu_dir``), each named by its file stem; ([], []) when the
    folder is missing or empty. Held-out names are file stems (e.g. "002_02")."""
    root = Path(folder) if folder else None
    if root is None or not root.is_dir():
        return [], []
    files = sorted(root.glob("*.bvh"))
    unknown = sorted(set(holdout) - {f.stem for f in files})
    if files and unknown:
        raise ValueError(f"the held-out list names trials not in {root}: {unknown}")
    train, held = [], []
    for f in files:
        m = load_any(f)
        m = dataclasses.replace(m, name=f.stem)
        (held if f.stem in holdout else train).append(m)
    return train, held

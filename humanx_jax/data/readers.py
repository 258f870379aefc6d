"""The checks and finishing steps every dataset reader shares (InterHuman, Inter-X, the BVH and
npz paths of :mod:`humanx_jax.data.loaders`): finite frames with short gaps filled, reading
arrays with errors that name the file, resampling to the project's 30 fps, putting the floor at
z = 0, and the repairs of broken frames (see the loaders' module docstring). The readers import
this module; :mod:`humanx_jax.data.loaders` imports the readers (one way, no cycle).
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np

from humanx_jax.motion import Interaction, Motion, MotionFormatError
from humanx_jax.skeleton import FPS as TARGET_FPS


def finite_joints(joints, name: str, max_gap: int = 5) -> np.ndarray:
    """Joint positions with short interior NaN/inf gaps filled; long interior gaps are an error.

    joints: (T, 22, 3). name: the file, for messages. Infinite values count as missing.
    Leading and trailing frames with any joint missing (the person not yet, or no longer, in
    view) are left as NaN, whole frames, for :func:`finish_single` / :func:`finish_pair` to trim
    (with a warning); they never refuse the rest. Between the first and the last complete frame,
    :func:`humanx_jax.data.ops.fill_nan_gaps` fills gaps of at most ``max_gap`` frames (with a
    warning) and raises MotionFormatError naming ``name`` and the first frame of a longer one.
    Raises MotionFormatError when no frame has every joint. -> (T, 22, 3) float32.
    """
    j = np.array(joints, dtype=np.float32)
    j[~np.isfinite(j)] = np.nan
    if not np.isnan(j).any():
        return j
    from humanx_jax.data import ops

    start, stop = ops.complete_range(j)
    if stop == 0:
        raise MotionFormatError(f"{name}: no frame has all {j.shape[1]} body joints (every "
                                f"one of the {len(j)} frames has a missing joint)")
    j[:start] = np.nan
    j[stop:] = np.nan
    if np.isnan(j[start:stop]).any():
        filled, _ = ops.fill_nan_gaps(j[start:stop], max_gap=max_gap, name=str(name),
                                      first_frame=start)
        j[start:stop] = filled
    return j


def finite_rows(x, name: str, what: str = "values", max_gap: int = 5) -> np.ndarray:
    """Per-frame parameters (rotations in 6D or axis-angle, translations) with NaN gaps filled.

    x: (T, ...) array, one row per frame. The same rule as :func:`finite_joints`: a frame with
    any missing value between the first and the last complete row is linearly interpolated from
    its neighbours across gaps of at most ``max_gap`` frames (with a warning); a longer gap
    raises MotionFormatError naming ``name``, ``what`` and the first bad frame. Leading and
    trailing incomplete rows are left NaN (whole rows), for the finishing step to trim.
    -> (T, ...) float32.
    """
    a = np.array(x, dtype=np.float64)
    t = a.shape[0]
    flat = a.reshape(t, -1)
    bad = ~np.isfinite(flat).all(axis=1)
    if not bad.any():
        return a.astype(np.float32)
    if bad.all():
        raise MotionFormatError(f"{name}: {what} are NaN in every frame (from frame 0)")
    good = np.flatnonzero(~bad)
    first, last = int(good[0]), int(good[-1])
    flat[bad] = np.nan
    inner = bad.copy()
    inner[:first] = False
    inner[last + 1:] = False
    if not inner.any():
        return flat.reshape(a.shape).astype(np.float32)
    # Runs of bad frames inside: [start, stop).
    edges = np.diff(np.concatenate([[0], inner.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    for s, e in zip(starts, stops):
        if e - s > max_gap:
            raise MotionFormatError(
                f"{name}: {what} missing (NaN) for {e - s} frames from frame {s} "
                f"(at most {max_gap} can be filled)")
    frames = np.arange(t)
    span = slice(first, last + 1)
    flat[span] = np.stack([np.interp(frames[span], good, flat[good, c])
                           for c in range(flat.shape[1])], 1)
    warnings.warn(f"{name}: filled {int(inner.sum())} frame(s) of missing {what} "
                  f"(first at frame {int(starts[0])}) by interpolation", stacklevel=2)
    return flat.reshape(a.shape).astype(np.float32)


def read_numpy(path, what: str):
    """``np.load`` of a dataset file with the project's errors: FileNotFoundError when absent
    (naming ``what``, e.g. "InterHuman motion file"), MotionFormatError when unreadable."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what}")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise MotionFormatError(f"{path}: not a readable {path.suffix} file ({e})") from e


def bucket_length(num_frames: int, smallest: int = 64) -> int:
    """The padded length used for jitted per-clip conversions: the next power of two.

    Clips of a dataset have many different lengths; padding them to a few bucket lengths lets
    each jitted conversion compile once per bucket instead of once per clip length.
    """
    return max(smallest, 1 << max(0, int(num_frames) - 1).bit_length())


def call_bucketed(fn, *arrays):
    """``fn(*arrays)`` with the frame axis padded to :func:`bucket_length` and cut back.

    fn: a jitted function of arrays whose leading axis is frames, returning arrays (or a tuple
    of them) with the same leading axis. arrays: (T, ...) each, padded by repeating the last
    frame (so padding never creates degenerate values). -> NumPy outputs with leading axis T.
    """
    import jax

    t = int(np.shape(arrays[0])[0])
    n = bucket_length(t)
    padded = []
    for a in arrays:
        a = np.asarray(a)
        padded.append(np.concatenate([a, np.repeat(a[-1:], n - t, axis=0)]) if n > t else a)
    out = fn(*padded)
    return jax.tree.map(lambda o: np.asarray(o)[:t], out)


def read_lines(path) -> tuple[str, ...]:
    """The non-empty, stripped lines of a text file; () when the file does not exist."""
    p = Path(path)
    if not p.is_file():
        return ()
    with open(p, encoding="utf-8", errors="replace") as f:
        return tuple(line.strip() for line in f if line.strip())


def to_fps(motion: Motion, fps: float = TARGET_FPS) -> Motion:
    """Resample to ``fps`` (no-op when already there). Uses :func:`humanx_jax.data.ops.resample`."""
    if abs(motion.fps - fps) < 1e-6:
        return motion
    from humanx_jax.data import ops

    return ops.resample(motion, fps)


def floor_shift(motion: Motion) -> float:
    """The vertical translation :func:`humanx_jax.data.ops.align_floor` would apply (metres)."""
    from humanx_jax.data import ops

    aligned = ops.align_floor(motion)
    return float(np.median(aligned.joints[..., 2] - motion.joints[..., 2]))


def shift_z(motion: Motion, dz: float) -> Motion:
    """The motion moved up by ``dz`` metres (rotations unchanged)."""
    j = motion.joints.copy()
    j[..., 2] += np.float32(dz)
    return dataclasses.replace(motion, joints=j)


def align_floor_pair(actor: Motion, reactor: Motion) -> tuple[Motion, Motion]:
    """Put both people on one floor: the same vertical shift for both.

    Each person's floor is estimated as :func:`humanx_jax.data.ops.align_floor` does (lowest foot
    joint over the first frames); the lower of the two floors is moved to z = 0, so neither
    person starts below the floor and their relative height is kept.
    """
    dz = max(floor_shift(actor), floor_shift(reactor))
    return shift_z(actor, dz), shift_z(reactor, dz)


def _interpolate_quats(q: np.ndarray, replaced: np.ndarray) -> np.ndarray:
    """Rotations of the ``replaced`` frames rebuilt from the frames around each run (normalised
    linear interpolation on one hemisphere). q: (T, J, 4); replaced: (T,) bool, runs never at
    the first or last frame. -> (T, J, 4) float32."""
    from humanx_jax.data import ops

    q = np.array(q, np.float64)
    for a, b in zip(*ops._runs(replaced)):
        q0, q1 = q[a - 1], q[b].copy()
        q1[np.sum(q0 * q1, axis=-1) < 0] *= -1.0
        w = (np.arange(a, b) - (a - 1)) / (b - a + 1.0)
        m = q0[None] + w[:, None, None] * (q1 - q0)[None]
        q[a:b] = m / np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)
    return q.astype(np.float32)


def clean_frames(motion: Motion, max_gap: int = 5, source: str = ""):
    """Where a person is in the clip, with jumps faster than the physical bound handled.

    motion: at its source frame rate (before resampling), joints (T, 22, 3) and rotations
    (T, 22, 4) or None, finite between the first and last complete frame (as
    :func:`finite_joints` leaves them). Leading and trailing frames with a missing joint or
    rotation are to be trimmed; :func:`humanx_jax.data.ops.repair_discontinuities` trims
    leading/trailing outlier frames, interpolates short excursions (rotations too) and raises
    :class:`~humanx_jax.data.ops.DiscontinuityError` for a long jump. source: the file, for
    messages (default the motion's name). Warns nothing.
    -> (motion with the excursions interpolated, full length; start; stop; events): keep
    frames ``[start, stop)``; events as :class:`~humanx_jax.data.ops.FrameRepairWarning`'s.
    """
    from humanx_jax.data import ops

    label = source or motion.name or "motion"
    t = motion.num_frames
    start, stop = ops.complete_range(motion.joints, motion.rotations)
    if stop == 0:
        raise MotionFormatError(f"{label}: no frame has every body joint (all {t} frames have "
                                "a missing joint or rotation)")
    events = []
    if start > 0:
        events.append({"kind": "missing", "action": "trimmed", "frames": [0, start - 1]})
    if stop < t:
        events.append({"kind": "missing", "action": "trimmed", "frames": [stop, t - 1]})
    rep = ops.repair_discontinuities(motion.joints[start:stop], motion.fps, max_gap, label,
                                     first_frame=start)
    joints = np.array(motion.joints, np.float32)
    joints[start:stop] = rep.joints
    rot = motion.rotations
    if rot is not None and rep.replaced.any():
        rot = np.array(rot, np.float32)
        rot[start:stop] = _interpolate_quats(rot[start:stop], rep.replaced)
    out = dataclasses.replace(motion, joints=joints, rotations=rot)
    events = sorted(events + list(rep.events), key=lambda e: e["frames"][0])
    return out, start + rep.start, start + rep.stop, tuple(events)


def _warn_repairs(source: str, events, stacklevel: int = 3) -> None:
    from humanx_jax.data import ops

    if events:
        warnings.warn(ops.FrameRepairWarning(f"{source}: {ops.describe_events(events)}",
                                             source, events), stacklevel=stacklevel)


def keep_frames(people, max_gap: int = 5, sources=()) -> list[Motion]:
    """The frames where every person is present and moves within the physical bound.

    people: Motions over the same frames at their source rate (one, or a clip's two). Each is
    cleaned by :func:`clean_frames`; all are cut to the frames every one keeps, so a two-person
    clip stays in step. One :class:`~humanx_jax.data.ops.FrameRepairWarning` per person that
    lost or had rebuilt frames, naming ``sources`` (the files; default the motions' names) and
    the frames. Raises MotionFormatError when no frame is left. -> the people, trimmed.
    """
    sources = list(sources) or [m.name or f"person {i + 1}" for i, m in enumerate(people)]
    done = [clean_frames(m, max_gap, src) for m, src in zip(people, sources)]
    start = max(d[1] for d in done)
    stop = min(d[2] for d in done)
    if stop <= start:
        raise MotionFormatError(
            f"{' and '.join(sources)}: no frame left where "
            f"{'both people are' if len(people) > 1 else 'the person is'} present "
            f"({', '.join(f'frames {d[1]}..{d[2] - 1}' for d in done)})")
    out = []
    for (m, a, b, events), src in zip(done, sources):
        events = list(events)
        if start > a or stop < b:
            events.append({"kind": "partner", "action": "trimmed",
                           "frames": [start, stop - 1]})
        _warn_repairs(src, events)
        out.append(m.slice(start, stop))
    return out


def finish_pair(first: Motion, second: Motion, *, actor_is_first: bool, text=(), name: str = "",
                align_floor: bool = True, max_gap: int = 5, sources=()) -> Interaction:
    """Trim and repair (:func:`keep_frames`), resample both people to 30 fps, put them on one
    floor and assign the roles.

    first, second: the clip's two people in file order (e.g. person1/person2 or P1/P2), same
    frame count and fps, at the source rate. sources: their two files, for messages.
    -> Interaction(actor, reactor) with ``text`` on it and on both people.
    """
    if first.num_frames != second.num_frames:
        raise MotionFormatError(
            f"{name}: the two people have {first.num_frames} and {second.num_frames} frames")
    first, second = keep_frames([first, second], max_gap, [str(s) for s in sources])
    first, second = to_fps(first), to_fps(second)
    if align_floor:
        first, second = align_floor_pair(first, second)
    text = tuple(text)
    first = dataclasses.replace(first, text=text)
    second = dataclasses.replace(second, text=text)
    actor, reactor = (first, second) if actor_is_first else (second, first)
    return Interaction(actor, reactor, text=text, name=name)


def finish_single(motion: Motion, align_floor: bool = True, max_gap: int = 5,
                  source: str = "") -> Motion:
    """Trim and repair (:func:`keep_frames`), resample one person to 30 fps and put them on the
    floor. motion: at its source rate; source: its file, for messages."""
    (motion,) = keep_frames([motion], max_gap, [str(source)] if source else [])
    motion = to_fps(motion)
    if align_floor:
        motion = shift_z(motion, floor_shift(motion))
    return motion


# --------------------------------------------------------------------------------------------
# Format guessing and the dispatcher
# --------------------------------------------------------------------------------------------

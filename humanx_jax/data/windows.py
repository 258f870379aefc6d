"""Training data: clip arrays on the host, window/span sampling, batched featurisation, statistics.

* :class:`DatasetArrays` -- every clip's frames concatenated on the host (NumPy), with per-clip
  offsets, texts, names, kinds and splits.
* :func:`window_starts` -- where windows of a given length start in each clip.
* :func:`featurise_windows` -- jit-compiled, batched :func:`humanx_jax.representation.canonicalise`
  over (B, T, 22, 3) windows (canonicalisation is per window, so features are made per window,
  never per clip).
* :class:`WindowSampler` -- deterministic shuffled batches of spans of N consecutive windows
  (span = h + N*k frames; window i covers span frames [i*k, i*k + h + k), so its history is the
  last h frames of the previous window).
* :func:`compute_stats`, :func:`save_stats`, :func:`load_stats`, :func:`normalise`,
  :func:`denormalise` -- dataset statistics with one std per feature group (HumanML3D style).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Callable, Iterable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax import representation as rep
from humanx_jax.config import RepresentationConfig
from humanx_jax.data import ik
from humanx_jax.motion import Interaction, MotionFormatError, atomic_write
from humanx_jax.skeleton import NUM_JOINTS

SPLITS = ("train", "val", "test")


# --------------------------------------------------------------------------------- the arrays


_ik_chunk = jax.jit(ik.rotations_from_positions)


def derive_rotations(joints: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """IK rotations of many frames in fixed-size chunks (one compile for any length).

    joints: (F, 22, 3) -> (F, 22, 4) float32 local rotations (``data.ik.rotations_from_positions``).
    """
    joints = np.asarray(joints, np.float32)
    out = np.empty(joints.shape[:-1] + (4,), np.float32)
    for s in range(0, len(joints), chunk):
        part = joints[s:s + chunk]
        n = len(part)
        if n < chunk:
            part = np.concatenate([part, np.repeat(part[-1:], chunk - n, axis=0)], axis=0)
        out[s:s + n] = np.asarray(_ik_chunk(part))[:n]
    return out


@dataclasses.dataclass
class DatasetArrays:
    """Clips concatenated along frames (host NumPy).

    reactor, actor: (F, 22, 3) float32; reactor_rot: (F, 22, 4) float32 (given or IK-derived);
    offsets: (C + 1,) int64, clip c is frames [offsets[c], offsets[c + 1]); texts: per clip a tuple
    of strings; names, kinds, splits: per clip strings. ``text_table`` lists every distinct text
    (sorted); ``text_ids[c]`` are clip c's indices into it.
    """

    reactor: np.ndarray
    actor: np.ndarray
    reactor_rot: np.ndarray
    offsets: np.ndarray
    texts: list
    names: list
    kinds: list
    splits: list
    text_table: list = dataclasses.field(default_factory=list)
    text_ids: list = dataclasses.field(default_factory=list)

    def __post_init__(self):
        F = int(self.offsets[-1])
        for nm, arr, last in (("reactor", self.reactor, 3), ("actor", self.actor, 3),
                              ("reactor_rot", self.reactor_rot, 4)):
            if arr.shape != (F, NUM_JOINTS, last):
                raise MotionFormatError(f"DatasetArrays: {nm} must be {(F, NUM_JOINTS, last)}, "
                                        f"got {arr.shape}")
        C = len(self.offsets) - 1
        for nm in ("texts", "names", "kinds", "splits"):
            if len(getattr(self, nm)) != C:
                raise MotionFormatError(f"DatasetArrays: {nm} has {len(getattr(self, nm))} "
                                        f"entries for {C} clips")
        if not self.text_table:
            self.text_table = sorted({t for ts in self.texts for t in ts if t})
        if not self.text_ids:
            index = {t: i for i, t in enumerate(self.text_table)}
            self.text_ids = [tuple(index[t] for t in ts if t) for ts in self.texts]

    @classmethod
    def from_interactions(cls, interactions: Sequence[Interaction], splits=None, kinds=None,
                          derive_missing_rotations: bool = True) -> "DatasetArrays":
        """Build from Interactions (30 fps). splits/kinds: per clip strings, or callables
        ``f(interaction) -> str`` (default: "train" / ""). Reactor clips without rotations get
        IK rotations (``derive_missing_rotations``) -- otherwise an error names the clip."""
        if not interactions:
            raise ValueError("DatasetArrays: no clips")
        for i, it in enumerate(interactions):
            if abs(it.fps - 30.0) > 1e-6:
                raise MotionFormatError(f"DatasetArrays: clip {i} ({it.name!r}) is at {it.fps} "
                                        "fps; resample to 30 first")
        lengths = np.array([it.num_frames for it in interactions], np.int64)
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        reactor = np.concatenate([it.reactor.joints for it in interactions]).astype(np.float32)
        actor = np.concatenate([it.actor.joints for it in interactions]).astype(np.float32)
        missing = [i for i, it in enumerate(interactions) if it.reactor.rotations is None]
        if missing and not derive_missing_rotations:
            raise MotionFormatError(f"DatasetArrays: clip {missing[0]} "
                                    f"({interactions[missing[0]].name!r}) has no rotations")
        rot = np.empty(reactor.shape[:-1] + (4,), np.float32)
        for i, it in enumerate(interactions):
            if it.reactor.rotations is not None:
                rot[offsets[i]:offsets[i + 1]] = it.reactor.rotations
        if missing:
            idx = np.concatenate([np.arange(offsets[i], offsets[i + 1]) for i in missing])
            rot[idx] = derive_rotations(reactor[idx])

        def per_clip(v, default):
            if v is None:
                return [default] * len(interactions)
            if callable(v):
                return [str(v(it)) for it in interactions]
            v = [str(x) for x in v]
            if len(v) != len(interactions):
                raise ValueError(f"DatasetArrays: {len(v)} labels for {len(interactions)} clips")
            return v

        return cls(reactor=reactor, actor=actor, reactor_rot=rot, offsets=offsets,
                   texts=[tuple(it.text) for it in interactions],
                   names=[it.name for it in interactions],
                   kinds=per_clip(kinds, ""), splits=per_clip(splits, "train"))

    @property
    def num_clips(self) -> int:
        return len(self.offsets) - 1

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    @property
    def num_frames(self) -> int:
        return int(self.offsets[-1])

    def clip_ids(self, split: str | Sequence[str] | None = None) -> np.ndarray:
        """Indices of the clips in ``split`` (a name, several names, or None for all)."""
        if split is None:
            return np.arange(self.num_clips)
        want = {split} if isinstance(split, str) else set(split)
        bad = want - set(SPLITS) - set(self.splits)
        if bad:
            raise ValueError(f"unknown split(s) {sorted(bad)}; "
                             f"clips have {sorted(set(self.splits))}")
        return np.array([i for i, s in enumerate(self.splits) if s in want], np.int64)


def window_starts(lengths, window_len: int, stride: int):
    """Start frames of windows of ``window_len`` every ``stride`` frames within each clip.

    lengths: (C,) clip lengths. Returns (clip (W,) int64, start (W,) int64), clip-major; clips
    shorter than ``window_len`` contribute nothing.
    """
    if window_len < 1 or stride < 1:
        raise ValueError(f"window_starts: window_len and stride must be >= 1, got "
                         f"{window_len}, {stride}")
    lengths = np.asarray(lengths, np.int64)
    clips, starts = [], []
    for c, L in enumerate(lengths):
        if L >= window_len:
            s = np.arange(0, L - window_len + 1, stride, dtype=np.int64)
            clips.append(np.full(len(s), c, np.int64))
            starts.append(s)
    if not clips:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(clips), np.concatenate(starts)


@functools.partial(jax.jit, static_argnames="cfg")
def featurise_windows(reactor_j, actor_j, reactor_rot=None,
                      cfg: RepresentationConfig = RepresentationConfig()):
    """Batched, jit-compiled canonicalisation.

    reactor_j, actor_j: (B, T, 22, 3) world joints; reactor_rot: (B, T, 22, 4) or None (IK).
    Returns (z (B, T, 443), Transform(origin_xy (B, 2), yaw (B,))). One compile per (B, T).
    """
    return rep.canonicalise(reactor_j, actor_j, reactor_rot, cfg)


# ------------------------------------------------------------------------------ the sampler


class WindowSampler:
    """Deterministic shuffled batches of spans of ``n_windows`` consecutive windows.

    A span is ``h + n_windows * k`` consecutive frames of one clip; window i of a span covers its
    frames ``[i*k, i*k + h + k)``. Span starts are every ``stride`` frames (default k) of each
    selected clip; one epoch visits every span once in an order shuffled from (seed, epoch).
    ``batch(step)`` is random access (depends only on seed and step, so resumed runs see the
    same stream); iterating yields batches forever. Each batch is a dict of NumPy arrays:

    * ``reactor``, ``actor``: (B, S, 22, 3) float32, S = h + N*k;
    * ``reactor_rot``: (B, S, 22, 4) float32;
    * ``text_index``: (B,) int64 index into ``dataset.text_table`` (one of the clip's texts,
      picked deterministically; -1 when the clip has none);
    * ``text``: (B, text_dim) float32 from ``text_embed(text_indices)`` or zeros;
    * ``clip``: (B,) int64 clip ids; ``start``: (B,) int64 span start frames within the clip.

    text_embed: optional callable (B,) int64 text indices (-1 = none) -> (B, text_dim) array,
    e.g. a lookup in a precomputed embedding table.

    actor_noise: optional :class:`humanx_jax.data.noise.CameraNoise`; each batch then also has
    ``actor_obs`` (B, S, 22, 3) float32, the actor as a depth camera would deliver it (jitter,
    missing hands and feet filled, dropped frames repeated; ``data.noise.noisy_actor``), drawn
    from (seed, step) like the rest of the batch. ``actor`` stays the clean ground truth.
    """

    def __init__(self, dataset: DatasetArrays, h: int = 20, k: int = 40, n_windows: int = 1,
                 batch: int = 64, seed: int = 0, split: str | Sequence[str] | None = "train",
                 stride: int | None = None, text_embed: Callable | None = None,
                 text_dim: int = 0, actor_noise=None):
        if h < 1 or k < 1 or n_windows < 1 or batch < 1:
            raise ValueError(f"WindowSampler: h, k, n_windows, batch must be >= 1, got "
                             f"{h}, {k}, {n_windows}, {batch}")
        self.dataset = dataset
        self.h, self.k, self.n_windows, self.batch_size = h, k, n_windows, batch
        self.span = h + n_windows * k
        self.seed = int(seed)
        self.text_embed = text_embed
        self.text_dim = int(text_dim)
        self.actor_noise = actor_noise
        clips = dataset.clip_ids(split)
        lengths = dataset.lengths[clips]
        ci, starts = window_starts(lengths, self.span, stride or k)
        if len(ci) == 0:
            raise ValueError(f"WindowSampler: no clip of split {split!r} has the {self.span} "
                             f"frames a span needs (h={h}, k={k}, N={n_windows})")
        self.span_clip = clips[ci]
        self.span_start = starts
        self.batches_per_epoch = -(-len(ci) // batch)

    @property
    def num_spans(self) -> int:
        return len(self.span_clip)

    def window_bounds(self, i: int) -> tuple[int, int]:
        """Frames [start, stop) of window i within a span."""
        return i * self.k, i * self.k + self.h + self.k

    def _order(self, epoch: int) -> np.ndarray:
        rng = np.random.default_rng([self.seed, int(epoch)])
        perm = rng.permutation(self.num_spans)
        pad = self.batches_per_epoch * self.batch_size - len(perm)
        if pad:  # top the last batch up with spans from the start of the permutation
            perm = np.concatenate([perm, perm[:pad]])
        return perm

    def batch(self, step: int) -> dict:
        epoch, j = divmod(int(step), self.batches_per_epoch)
        sel = self._order(epoch)[j * self.batch_size:(j + 1) * self.batch_size]
        ds = self.dataset
        clip = self.span_clip[sel]
        start = self.span_start[sel]
        frames = ds.offsets[clip][:, None] + start[:, None] + np.arange(self.span)[None, :]
        rng = np.random.default_rng([self.seed, int(step), 1])
        tidx = np.full(len(sel), -1, np.int64)
        for b, c in enumerate(clip):
            ids = ds.text_ids[c]
            if ids:
                tidx[b] = ids[rng.integers(0, len(ids))]
        if self.text_embed is not None:
            text = np.asarray(self.text_embed(tidx), np.float32)
            if text.shape[0] != len(sel):
                raise ValueError(f"WindowSampler: text_embed returned {text.shape} for "
                                 f"{len(sel)} samples")
        else:
            text = np.zeros((len(sel), self.text_dim), np.float32)
        out = {"reactor": ds.reactor[frames], "actor": ds.actor[frames],
               "reactor_rot": ds.reactor_rot[frames], "text_index": tidx, "text": text,
               "clip": clip.astype(np.int64), "start": start.astype(np.int64)}
        if self.actor_noise is not None:
            from humanx_jax.data import noise

            out["actor_obs"] = noise.noisy_actor(
                out["actor"], np.random.default_rng([self.seed, int(step), 2]), self.actor_noise)
        return out

    def __iter__(self):
        step = 0
        while True:
            yield self.batch(step)
            step += 1

    def prefetch(self, start: int = 0, workers: int | None = None):
        """Batches ``start, start + 1, ...`` (forever, in order), each made ahead of time by a
        pool of ``workers`` host threads (default: the host's cores less one, 1 to 16), up to
        two per worker in flight. The same arrays as :meth:`batch` (each step's batch depends
        only on (seed, step)); the camera-noise augmentation's NumPy work releases the GIL, so
        the threads make batches in parallel while the devices train."""
        import collections
        import os
        from concurrent.futures import ThreadPoolExecutor

        workers = workers or max(1, min(16, (os.cpu_count() or 2) - 1))
        pool = ThreadPoolExecutor(workers, thread_name_prefix="windows")
        queue, nxt = collections.deque(), int(start)
        try:
            while True:
                while len(queue) < 2 * workers:
                    queue.append(pool.submit(self.batch, nxt))
                    nxt += 1
                yield queue.popleft().result()
        finally:
            pool.shutdown(wait=False, cancel_futures=True)

    def epoch(self, epoch: int):
        """The batches of one epoch, in order."""
        for j in range(self.batches_per_epoch):
            yield self.batch(epoch * self.batches_per_epoch + j)


# ----------------------------------------------------------------------------- statistics

STATS_VERSION = 1


def compute_stats(z_windows, min_std: float = 1e-3, pooled: bool = True) -> dict:
    """Mean and std of features, one std per feature group (HumanML3D style).

    z_windows: an array (..., 443) (any leading axes, e.g. (N, T, 443)) or an iterable of such
    arrays (accumulated in float64, so the data never has to fit in memory at once).
    Continuous groups (:meth:`representation.Layout.groups`) get a per-feature mean and the
    group's mean per-feature std (so features of a group keep their relative scale, e.g. the
    geometry of local positions); binary groups (foot contacts, interaction field) keep their
    raw 0/1 values (mean 0, std 1). Stds are floored at ``min_std``. ``pooled=False`` keeps a
    per-feature std. Returns {"mean": (443,) float32, "std": (443,) float32}.
    """
    if isinstance(z_windows, (np.ndarray, jnp.ndarray)):
        z_windows = [z_windows]
    n = 0
    s1 = np.zeros(rep.FEATURE_DIM, np.float64)
    s2 = np.zeros(rep.FEATURE_DIM, np.float64)
    for z in z_windows:
        z = np.asarray(z, np.float64)
        if z.shape[-1] != rep.FEATURE_DIM:
            raise ValueError(f"compute_stats: features must be (..., {rep.FEATURE_DIM}), got "
                             f"{z.shape}")
        z = z.reshape(-1, rep.FEATURE_DIM)
        if not np.isfinite(z).all():
            bad = np.argwhere(~np.isfinite(z))[0]
            raise ValueError(f"compute_stats: non-finite feature {bad[1]} in row {bad[0]}")
        n += len(z)
        s1 += z.sum(0)
        s2 += (z * z).sum(0)
    if n == 0:
        raise ValueError("compute_stats: no features")
    mean = s1 / n
    std = np.sqrt(np.maximum(s2 / n - mean * mean, 0.0))
    for name, sl in rep.LAYOUT.groups().items():
        if name in rep.BINARY_GROUPS:
            mean[sl], std[sl] = 0.0, 1.0
        elif pooled:
            std[sl] = std[sl].mean()
    std = np.maximum(std, min_std)
    return {"mean": mean.astype(np.float32), "std": std.astype(np.float32)}


def save_stats(path, stats: dict) -> Path:
    """Write {"mean", "std"} (443,) to an npz, atomically."""
    mean = np.asarray(stats["mean"], np.float32)
    std = np.asarray(stats["std"], np.float32)
    if mean.shape != (rep.FEATURE_DIM,) or std.shape != (rep.FEATURE_DIM,):
        raise ValueError(f"save_stats: mean/std must be ({rep.FEATURE_DIM},), got "
                         f"{mean.shape}, {std.shape}")

    def _write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, mean=mean, std=std, version=np.int64(STATS_VERSION),
                     feature_dim=np.int64(rep.FEATURE_DIM))

    return atomic_write(path, _write)


def load_stats(path) -> dict:
    """Read statistics written by :func:`save_stats`. Errors name the file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except Exception as e:  # noqa: BLE001 - re-raised with the file name
        raise MotionFormatError(f"{path}: not a readable statistics .npz ({e})") from e
    for key in ("mean", "std"):
        if key not in data:
            raise MotionFormatError(f"{path}: missing {key!r} (has {sorted(data)})")
        if data[key].shape != (rep.FEATURE_DIM,):
            raise MotionFormatError(f"{path}: {key} must be ({rep.FEATURE_DIM},), got "
                                    f"{data[key].shape} (statistics of another layout?)")
    if not (data["std"] > 0).all():
        raise MotionFormatError(f"{path}: std has non-positive entries")
    return {"mean": data["mean"].astype(np.float32), "std": data["std"].astype(np.float32)}


def normalise(z, stats: dict):
    """(z - mean) / std. z: (..., 443); stats: {"mean", "std"} (443,). Works on jnp and np."""
    return (z - stats["mean"]) / stats["std"]


def denormalise(z, stats: dict):
    """Inverse of :func:`normalise`. z: (..., 443)."""
    return z * stats["std"] + stats["mean"]


def stats_from_sampler(sampler: WindowSampler, n_batches: int = 8,
                       cfg: RepresentationConfig = RepresentationConfig(), **kw) -> dict:
    """Statistics of ground-truth windows (h + k frames, window 0 of each span) of a sampler."""
    win = sampler.h + sampler.k

    def gen() -> Iterable[np.ndarray]:
        for s in range(n_batches):
            b = sampler.batch(s)
            z, _ = featurise_windows(b["reactor"][:, :win], b["actor"][:, :win],
                                     b["reactor_rot"][:, :win], cfg=cfg)
            yield np.asarray(z)

    return compute_stats(gen(), **kw)

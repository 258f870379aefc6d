"""The text-motion evaluator: the embedding space of FID, Diversity, MMDist and R-precision.

The paper extracts motion and text features with Guo et al.'s pretrained HumanML3D evaluator.
That network is PyTorch and single-person, so this project trains its own small one, the same
way (a motion encoder and a text encoder pulled together by a contrastive loss), on two-person
windows:

* **Motion encoder** (:class:`MotionEncoder`, ``flax.linen``): per-frame features of a
  two-person window (:func:`window_features`: both people's joints in the reactor's canonical
  frame at window frame 0 -- ``representation.canonical_transform`` -- plus their per-frame
  velocities: 4 x 66 = 264 numbers per frame, or 132 for the reactor alone with
  ``use_actor=False``), normalised by training statistics, then a stack of stride-2 residual
  1D convolutions, mean+max pooled over time to one ``embed_dim`` (256) vector. Any window
  length T >= 2 works (the network is convolutional); training uses ``window``-frame crops.
* **Text projection** (:class:`TextProjection`): an MLP over the frozen sentence embedding of
  :class:`humanx_jax.text.TextEncoder` (all-MiniLM-L6-v2, 384-d by default).
* Both embeddings are L2-normalised (distances lie in [0, 2]; ``|m - t|^2 = 2 - 2 cos``), and
  trained with a symmetric InfoNCE loss at a fixed temperature. Identical sentences in a batch
  are positives of each other (soft targets), so repeated prompts are not false negatives.

Data: the built-in synthetic set (``humanx_jax.data.synth``), training split only; every step
draws ``batch`` random (clip, crop start, one of its 3 sentences) triples on the host with a
NumPy generator seeded by ``seed`` (deterministic).

Checkpoints (:mod:`humanx_jax.checkpoint`, Orbax): state ``{"params", "stats": {"mean", "std"}}``
and metadata ``{"format", "config", "step", "history", ...}``; :meth:`Evaluator.load` rebuilds the
model from the metadata and restores with a shape check.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from humanx_jax import checkpoint as ckpt
from humanx_jax.representation import canonical_transform, to_canonical
from humanx_jax.skeleton import NUM_JOINTS

FORMAT = "humanx-evaluator-1"


@dataclasses.dataclass(frozen=True)
class EvaluatorConfig:
    """Sizes and training settings of the evaluator (stored in the checkpoint metadata)."""

    embed_dim: int = 256          # embedding size of both encoders
    hidden: int = 256             # conv channels / MLP width
    layers: int = 4               # stride-2 residual conv blocks (receptive field ~ 5 * 2^layers)
    kernel: int = 5
    use_actor: bool = True        # encode both people (True) or the reactor alone
    text_model: str = "minilm"    # TextEncoder.load name or folder
    text_dim: int = 384
    window: int = 120             # training crop length (frames, 30 fps)
    batch: int = 32
    steps: int = 2000
    lr: float = 1e-3
    weight_decay: float = 1e-4
    temperature: float = 0.1
    n_clips: int = 600            # synthetic clips generated when no clips are passed
    data_seed: int = 0
    seed: int = 0

    @classmethod
    def from_dict(cls, d: dict) -> EvaluatorConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"eval.evaluator: unknown config keys {unknown} "
                             f"(known: {sorted(names)})")
        return cls(**d)


# --------------------------------------------------------------------------- features


def feature_dim(use_actor: bool = True) -> int:
    """Per-frame feature size of :func:`window_features`: 264 (two people) or 132."""
    return 4 * NUM_JOINTS * 3 if use_actor else 2 * NUM_JOINTS * 3


def window_features(reactor, actor, use_actor: bool = True):
    """Per-frame motion features of a two-person window, in the reactor's canonical frame.

    reactor, actor: (..., T, 22, 3) world joints (Z up, metres). Both are moved into the frame of
    the reactor at window frame 0 (pelvis xy at the origin, heading along +X). Per frame:
    reactor joints (66), reactor velocities (66, backward differences in m/frame, 0 at t=0) and,
    with ``use_actor``, the actor's joints (66) and velocities (66).
    Returns (..., T, 264) (or (..., T, 132)). Pure jnp (jit/vmap).
    """
    r = jnp.asarray(reactor, jnp.float32)
    a = jnp.asarray(actor, jnp.float32)
    tr = canonical_transform(r)
    people = [to_canonical(r, tr)]
    if use_actor:
        people.append(to_canonical(a, tr))
    parts = []
    for p in people:
        v = jnp.concatenate([jnp.zeros_like(p[..., :1, :, :]), jnp.diff(p, axis=-3)], axis=-3)
        lead = p.shape[:-2]
        parts += [p.reshape(*lead, -1), v.reshape(*lead, -1)]
    return jnp.concatenate(parts, axis=-1)


# --------------------------------------------------------------------------- networks


class MotionEncoder(nn.Module):
    """Normalised window features (N, T, F) -> unit-norm embeddings (N, embed_dim)."""

    hidden: int = 256
    embed_dim: int = 256
    layers: int = 4
    kernel: int = 5

    @nn.compact
    def __call__(self, x):
        h = nn.Dense(self.hidden, name="inp")(x)
        for i in range(self.layers):
            y = nn.gelu(nn.LayerNorm(name=f"norm{i}")(h))
            y = nn.Conv(self.hidden, (self.kernel,), strides=(2,), padding="SAME",
                        name=f"conv{i}")(y)
            h = nn.avg_pool(h, (2,), strides=(2,), padding="SAME") + y
        h = nn.LayerNorm(name="norm_out")(h)
        pooled = jnp.concatenate([jnp.mean(h, axis=-2), jnp.max(h, axis=-2)], axis=-1)
        e = nn.Dense(self.embed_dim, name="out")(
            nn.gelu(nn.Dense(self.hidden, name="head")(pooled)))
        return _unit(e)


class TextProjection(nn.Module):
    """Frozen sentence embeddings (N, text_dim) -> unit-norm embeddings (N, embed_dim)."""

    hidden: int = 256
    embed_dim: int = 256

    @nn.compact
    def __call__(self, t):
        h = nn.gelu(nn.Dense(self.hidden, name="inp")(t))
        h = h + nn.Dense(self.hidden, name="mid")(nn.gelu(nn.LayerNorm(name="norm")(h)))
        return _unit(nn.Dense(self.embed_dim, name="out")(h))


def _unit(x):
    return x / jnp.sqrt(jnp.sum(x * x, axis=-1, keepdims=True) + 1e-12)


def _modules(cfg: EvaluatorConfig):
    return (MotionEncoder(cfg.hidden, cfg.embed_dim, cfg.layers, cfg.kernel),
            TextProjection(cfg.hidden, cfg.embed_dim))


def init_params(cfg: EvaluatorConfig, key):
    """Initial parameters ``{"motion": ..., "text": ...}`` for ``cfg`` (one jit call: eager
    Flax init compiles every layer's ops one by one, seconds on the CPU)."""
    motion, text = _modules(cfg)
    f = feature_dim(cfg.use_actor)

    def init(key):
        km, kt = jax.random.split(key)
        return {"motion": motion.init(km, jnp.zeros((1, 8, f), jnp.float32))["params"],
                "text": text.init(kt, jnp.zeros((1, cfg.text_dim), jnp.float32))["params"]}

    return jax.jit(init)(key)


def param_shapes(cfg: EvaluatorConfig):
    """Zero arrays with the shapes of :func:`init_params` (no compile; a restore target)."""
    shapes = jax.eval_shape(lambda k: init_params(cfg, k), jax.random.PRNGKey(0))
    return jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes)


def contrastive_loss(motion_emb, text_emb, text_ids, temperature: float):
    """Symmetric InfoNCE. motion_emb, text_emb: (B, D) unit vectors; text_ids: (B,) ints naming
    each row's sentence (rows with the same sentence are positives of each other).
    Returns a scalar."""
    logits = motion_emb @ text_emb.T / temperature
    same = (text_ids[:, None] == text_ids[None, :]).astype(logits.dtype)
    target = same / jnp.sum(same, axis=-1, keepdims=True)
    l_m = -jnp.mean(jnp.sum(target * jax.nn.log_softmax(logits, axis=-1), axis=-1))
    l_t = -jnp.mean(jnp.sum(target * jax.nn.log_softmax(logits.T, axis=-1), axis=-1))
    return 0.5 * (l_m + l_t)


# --------------------------------------------------------------------------- data


@dataclasses.dataclass
class _Data:
    reactor: np.ndarray      # (C, Tmax, 22, 3), zero-padded
    actor: np.ndarray
    lengths: np.ndarray      # (C,)
    text_ids: np.ndarray     # (C, S) index into texts, S sentences per clip
    texts: list[str]         # unique sentences
    names: list[str]


def _pack(clips, window: int, where: str) -> _Data:
    if not clips:
        raise ValueError(f"eval.evaluator: no clips in the {where} split")
    lengths = np.array([c.num_frames for c in clips])
    short = [c.name for c in clips if c.num_frames < window]
    if short:
        raise ValueError(f"eval.evaluator: {len(short)} {where} clip(s) shorter than window="
                         f"{window} frames, e.g. {short[0]!r}")
    texts: list[str] = []
    index: dict[str, int] = {}
    s = max(len(c.text) for c in clips)
    ids = np.zeros((len(clips), s), np.int32)
    for i, c in enumerate(clips):
        if not c.text:
            raise ValueError(f"eval.evaluator: clip {c.name!r} has no text")
        for k in range(s):
            t = c.text[k % len(c.text)]
            if t not in index:
                index[t] = len(texts)
                texts.append(t)
            ids[i, k] = index[t]
    tmax = int(lengths.max())
    reactor = np.zeros((len(clips), tmax, NUM_JOINTS, 3), np.float32)
    actor = np.zeros_like(reactor)
    for i, c in enumerate(clips):
        reactor[i, :c.num_frames] = c.reactor.joints
        actor[i, :c.num_frames] = c.actor.joints
    return _Data(reactor, actor, lengths, ids, texts, [c.name for c in clips])


def _crop(data: _Data, clip_idx, starts, window: int):
    t = starts[:, None] + np.arange(window)[None, :]
    return data.reactor[clip_idx[:, None], t], data.actor[clip_idx[:, None], t]


def _sample(data: _Data, rng: np.random.Generator, batch: int, window: int):
    c = rng.integers(0, len(data.lengths), batch)
    starts = rng.integers(0, data.lengths[c] - window + 1)
    k = rng.integers(0, data.text_ids.shape[1], batch)
    r, a = _crop(data, c, starts, window)
    return r, a, data.text_ids[c, k]


def _eval_windows(data: _Data, window: int, crops: int = 1, sentence: int = 0):
    """``crops`` evenly spaced crops per clip (one centred crop when 1) with the clip's
    ``sentence``-th text, crop-major (all clips' first crop, then the second, ...).
    Returns (reactor (crops*C, window, 22, 3), actor, text_ids (crops*C,))."""
    c = np.arange(len(data.lengths))
    room = data.lengths - window
    fracs = [0.5] if crops == 1 else np.linspace(0.0, 1.0, crops)
    rs, as_, ids = [], [], []
    for f in fracs:
        r, a = _crop(data, c, np.round(room * f).astype(np.int64), window)
        rs.append(r)
        as_.append(a)
        ids.append(data.text_ids[c, sentence % data.text_ids.shape[1]])
    return np.concatenate(rs), np.concatenate(as_), np.concatenate(ids)


# --------------------------------------------------------------------------- evaluator


class Evaluator:
    """A trained evaluator: ``motion_embed`` and ``text_embed`` into one ``embed_dim`` space.

    Build with :meth:`load` (a checkpoint folder written by :func:`train_evaluator`) or from
    parts. ``text_encoder`` (a :class:`humanx_jax.text.TextEncoder`) is loaded lazily from
    ``cfg.text_model`` on the first :meth:`text_embed`.
    """

    CHUNK = 256   # windows per jit call of motion_embed

    def __init__(self, cfg: EvaluatorConfig, params, stats, text_encoder=None, meta=None):
        self.cfg = cfg
        self.params = jax.tree_util.tree_map(jnp.asarray, params)
        self.stats = {k: jnp.asarray(v, jnp.float32) for k, v in stats.items()}
        self.meta = dict(meta or {})
        self._text_encoder = text_encoder
        motion, text = _modules(cfg)
        use_actor = cfg.use_actor

        def m_fn(params, stats, reactor, actor):
            x = (window_features(reactor, actor, use_actor) - stats["mean"]) / stats["std"]
            return motion.apply({"params": params}, x)

        self._motion = jax.jit(m_fn)
        self._text = jax.jit(lambda params, e: text.apply({"params": params}, e))

    @classmethod
    def load(cls, directory, text_encoder=None, step: int | None = None) -> Evaluator:
        """Restore an evaluator from an Orbax folder written by :func:`train_evaluator`."""
        meta = ckpt.read_meta(directory, step)
        if meta.get("format") != FORMAT:
            raise ckpt.CheckpointError(f"{directory}: not an evaluator checkpoint (format "
                                       f"{meta.get('format')!r}, expected {FORMAT!r})")
        cfg = EvaluatorConfig.from_dict(meta["config"])
        f = feature_dim(cfg.use_actor)
        target = {"params": param_shapes(cfg),
                  "stats": {"mean": np.zeros(f, np.float32), "std": np.ones(f, np.float32)}}
        state, meta, _ = ckpt.restore(directory, target=target, step=step)
        return cls(cfg, state["params"], state["stats"], text_encoder, meta)

    @property
    def text_encoder(self):
        if self._text_encoder is None:
            from humanx_jax.text import TextEncoder
            self._text_encoder = TextEncoder.load(self.cfg.text_model)
        return self._text_encoder

    def motion_embed(self, reactor, actor) -> np.ndarray:
        """Embed two-person windows. reactor, actor: (N, T, 22, 3) world joints, T >= 2 (any
        length; ``cfg.window`` frames is what it was trained on). Returns (N, embed_dim)
        float32 unit vectors. Runs in jit chunks of :attr:`CHUNK` windows (smaller sets are
        padded to a power of two, at least 32), so a new T or size bucket compiles once.
        """
        r = np.asarray(reactor, np.float32)
        a = np.asarray(actor, np.float32)
        if r.ndim != 4 or r.shape[2:] != (NUM_JOINTS, 3) or r.shape != a.shape:
            raise ValueError(f"Evaluator.motion_embed: reactor and actor must both be "
                             f"(N, T, 22, 3), got {r.shape} and {a.shape}")
        if r.shape[1] < 2:
            raise ValueError(f"Evaluator.motion_embed: need T >= 2 frames, got {r.shape[1]}")
        bad = ~np.all(np.isfinite(r), axis=(1, 2, 3)) | ~np.all(np.isfinite(a), axis=(1, 2, 3))
        if np.any(bad):
            raise ValueError(f"Evaluator.motion_embed: non-finite joints in window "
                             f"{int(np.flatnonzero(bad)[0])}")
        n = len(r)
        chunk = self.CHUNK if n > self.CHUNK else max(32, 1 << max(n - 1, 0).bit_length())
        out = np.zeros((n, self.cfg.embed_dim), np.float32)
        for s in range(0, n, chunk):
            rr, aa = r[s:s + chunk], a[s:s + chunk]
            m = len(rr)
            if m < chunk:   # pad with copies of the first window; results discarded
                rr = np.concatenate([rr, np.repeat(rr[:1], chunk - m, axis=0)])
                aa = np.concatenate([aa, np.repeat(aa[:1], chunk - m, axis=0)])
            out[s:s + m] = np.asarray(self._motion(self.params["motion"], self.stats, rr, aa))[:m]
        return out

    def text_features_embed(self, sentence_emb) -> np.ndarray:
        """Project frozen sentence embeddings (N, text_dim) -> (N, embed_dim)."""
        e = np.asarray(sentence_emb, np.float32)
        if e.ndim != 2 or e.shape[1] != self.cfg.text_dim:
            raise ValueError(f"Evaluator.text_features_embed: expected (N, {self.cfg.text_dim}), "
                             f"got {e.shape}")
        return np.asarray(self._text(self.params["text"], e))

    def text_embed(self, texts: Sequence[str]) -> np.ndarray:
        """Embed sentences: N strings -> (N, embed_dim) float32 unit vectors."""
        if isinstance(texts, str):
            raise TypeError("Evaluator.text_embed takes a list of strings")
        return self.text_features_embed(self.text_encoder.encode(list(texts)))


def reaction_quality(ev: Evaluator, gen_reactor, gt_reactor, actor, texts, pairs: int = 200,
                     seed: int = 0, batch: int = 32) -> dict:
    """FID, Diversity, MMDist and R-precision of generated reactions in ``ev``'s space.

    gen_reactor, gt_reactor, actor: (N, T, 22, 3) (generated and ground-truth reactor of the
    same N windows, and their actor); texts: N sentences. Diversity needs N >= ``pairs`` and is
    skipped (None) otherwise; R-precision needs N >= ``batch``. Returns a dict of floats.
    """
    from eval import metrics as M
    g = ev.motion_embed(gen_reactor, actor)
    t = ev.motion_embed(gt_reactor, actor)
    x = ev.text_embed(texts)
    n = len(g)
    out = {"fid": float(M.fid(g, t)), "mm_dist": float(M.mm_dist(g, x)),
           "mm_dist_gt": float(M.mm_dist(t, x))}
    out["diversity"] = float(M.diversity(g, pairs, seed)) if n >= pairs else None
    out["diversity_gt"] = float(M.diversity(t, pairs, seed)) if n >= pairs else None
    if n >= batch:
        out["r_precision"] = [float(v) for v in M.r_precision(g, x, batch)]
        out["r_precision_gt"] = [float(v) for v in M.r_precision(t, x, batch)]
    return out


# --------------------------------------------------------------------------- training


def _feature_stats(data: _Data, cfg: EvaluatorConfig, rng, n: int = 256):
    r, a, _ = _sample(data, rng, n, cfg.window)
    f = np.asarray(jax.jit(window_features, static_argnums=2)(r, a, cfg.use_actor))
    f = f.reshape(-1, f.shape[-1])
    return {"mean": f.mean(0).astype(np.float32),
            "std": np.maximum(f.std(0), 1e-3).astype(np.float32)}


def _retrieval(ev: Evaluator, data: _Data, text_emb: np.ndarray, window: int) -> dict:
    """R-precision (top 1-3, batches of 32) and MMDist on evenly spaced crops of every clip with
    its first sentence: one centred crop per clip, or 3 per clip (start, middle, end) when there
    are fewer than 32 clips, so that a small set still fills an R-precision batch."""
    from eval import metrics as M
    crops = 1 if len(data.lengths) >= 32 else 3
    r, a, ids = _eval_windows(data, window, crops)
    m = ev.motion_embed(r, a)
    t = ev.text_features_embed(text_emb[ids])
    out = {"windows": int(len(m)), "crops_per_clip": crops, "mm_dist": float(M.mm_dist(m, t))}
    if len(m) >= 32:
        out["r_precision"] = [float(v) for v in M.r_precision(m, t, 32)]
    return out


def train_evaluator(cfg: EvaluatorConfig | dict | None = None, out_dir=None, *, clips=None,
                    text_encoder=None, log_every: int = 100, progress: bool = False) -> dict:
    """Train the evaluator and write an Orbax checkpoint to ``out_dir`` (when given).

    cfg: :class:`EvaluatorConfig` or a dict of its fields (missing ones take defaults).
    clips: list of :class:`humanx_jax.motion.Interaction` (default: ``synth.generate_dataset(
    cfg.n_clips, cfg.data_seed)``); the ``synth.split_of`` "train" clips are trained on and the
    "val" ones measured (clips that are not synthetic all count as training clips).
    text_encoder: a loaded ``TextEncoder`` (default ``TextEncoder.load(cfg.text_model)``).
    Returns a summary dict: ``history`` (step, loss) every ``log_every`` steps, ``train`` / ``val``
    retrieval numbers, ``seconds`` and the checkpoint path.
    """
    if cfg is None:
        cfg = EvaluatorConfig()
    elif isinstance(cfg, dict):
        cfg = EvaluatorConfig.from_dict(cfg)
    if clips is None:
        from humanx_jax.data import synth
        clips = synth.generate_dataset(cfg.n_clips, cfg.data_seed)
    train_clips, val_clips = _split(clips)
    train = _pack(train_clips, cfg.window, "train")
    val = _pack(val_clips, cfg.window, "val") if val_clips else None
    if text_encoder is None:
        from humanx_jax.text import TextEncoder
        text_encoder = TextEncoder.load(cfg.text_model)
    if text_encoder.dim != cfg.text_dim:
        raise ValueError(f"eval.evaluator: text encoder dim {text_encoder.dim} != cfg.text_dim "
                         f"{cfg.text_dim}")
    t0 = time.time()
    train_text = text_encoder.encode(train.texts)
    val_text = text_encoder.encode(val.texts) if val is not None else None

    rng = np.random.default_rng(cfg.seed)
    stats = _feature_stats(train, cfg, rng)
    params = init_params(cfg, jax.random.PRNGKey(cfg.seed))
    schedule = optax.warmup_cosine_decay_schedule(0.0, cfg.lr, min(100, max(cfg.steps // 10, 1)),
                                                  max(cfg.steps, 2), cfg.lr * 0.05)
    opt = optax.chain(optax.clip_by_global_norm(1.0),
                      optax.adamw(schedule, weight_decay=cfg.weight_decay))
    opt_state = opt.init(params)
    motion, text = _modules(cfg)
    jstats = {k: jnp.asarray(v) for k, v in stats.items()}
    temb = jnp.asarray(train_text)

    def loss_fn(params, reactor, actor, ids):
        x = (window_features(reactor, actor, cfg.use_actor) - jstats["mean"]) / jstats["std"]
        m = motion.apply({"params": params["motion"]}, x)
        t = text.apply({"params": params["text"]}, temb[ids])
        return contrastive_loss(m, t, ids, cfg.temperature)

    @jax.jit
    def step_fn(params, opt_state, reactor, actor, ids):
        loss, grads = jax.value_and_grad(loss_fn)(params, reactor, actor, ids)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss

    history = []
    running = []
    for step in range(1, cfg.steps + 1):
        r, a, ids = _sample(train, rng, cfg.batch, cfg.window)
        params, opt_state, loss = step_fn(params, opt_state, r, a, ids)
        running.append(loss)
        if step % log_every == 0 or step == cfg.steps or step == 1:
            mean_loss = float(np.mean(jax.device_get(running)))
            history.append([step, mean_loss])
            running = []
            if progress:
                print(f"evaluator step {step}/{cfg.steps} loss {mean_loss:.4f} "
                      f"({time.time() - t0:.0f} s)", flush=True)

    ev = Evaluator(cfg, params, stats, text_encoder)
    summary = {"history": history, "train": _retrieval(ev, train, train_text, cfg.window),
               "val": _retrieval(ev, val, val_text, cfg.window) if val is not None else None,
               "train_clips": len(train_clips), "val_clips": len(val_clips),
               "seconds": time.time() - t0}
    if out_dir is not None:
        meta = {"format": FORMAT, "config": dataclasses.asdict(cfg), "step": cfg.steps,
                "history": history, "train": summary["train"], "val": summary["val"],
                "train_clips": len(train_clips), "val_clips": len(val_clips)}
        path = ckpt.save(out_dir, cfg.steps, {"params": params, "stats": stats}, meta)
        summary["checkpoint"] = str(path)
    ev.meta = dict(summary)
    summary["evaluator"] = ev
    return summary


def _split(clips):
    from humanx_jax.data import synth
    train, val = [], []
    for c in clips:
        try:
            s = synth.split_of(c)
        except ValueError:
            s = "train"
        if s == "train":
            train.append(c)
        elif s == "val":
            val.append(c)
    return train, val


def cmd_train_evaluator(args) -> int:
    """CLI entry (to be wired as ``humanx train evaluator``): ``args.out`` folder, ``args.steps``,
    ``args.seed``; optional ints ``args.n_clips``, ``args.data_seed``, ``args.batch``,
    ``args.window``, ``args.hidden``, ``args.layers`` (None or absent: the config default).
    Prints a summary and returns 0."""
    fields = {"steps": int(args.steps), "seed": int(args.seed)}
    for name in ("n_clips", "data_seed", "batch", "window", "hidden", "layers"):
        v = getattr(args, name, None)
        if v is not None:
            fields[name] = int(v)
    out = Path(args.out)
    summary = train_evaluator(fields, out, progress=True)
    summary.pop("evaluator")
    print(json.dumps({k: summary[k] for k in ("train", "val", "seconds", "checkpoint")}, indent=1))
    last = summary["history"][-1][1] if summary["history"] else math.nan
    print(f"evaluator written to {out} (final loss {last:.4f})")
    return 0

"""Scheduled training of the interaction diffusion planner (paper Algorithm 2).

Each training iteration is one interaction window. Iterations come in groups of N consecutive
windows of one sampled span (h + N*k frames); the window-i history is either the ground truth or
the model's own full-sampling rollout of window i-1 (recovered, then re-canonicalised with the
next window), chosen per sample with the schedule probability:

* phase 1 (``phase_steps[0]`` iterations): ground-truth history only;
* phase 2 (``phase_steps[1]``): the rollout probability rises linearly from 0 to 1;
* phase 3 (``phase_steps[2]``): rollout history only.

The target of a window is the ground-truth continuation expressed in the ground-truth history's
canonical frame, so a drifted rollout history never puts a jump into the target (see
``make_group_step``). The total is rounded up to whole groups of N.

One jit-compiled function runs a whole group (``lax.scan`` over the N windows, an AdamW update
per window as in Algorithm 2). Checkpoints (Orbax; params, EMA, optimiser state, step, RNG,
data statistics, config) are written every ``ckpt_every`` iterations and on interruption.

Data parallelism (``planner_train.devices``, 0 = all local devices): one 1-D ``Mesh`` over the
first ``devices`` local devices with axis ``"data"``; the batch is sharded along it, the
parameters, optimiser state and EMA are replicated, and the one jit-compiled group step gets
these shardings explicitly (XLA inserts the gradient all-reduce). One device is the same code with
a one-device mesh. Checkpoints are gathered to the host before saving, so a run saved on 4
devices resumes on 1 and vice versa. Each run writes ``throughput.json`` (iterations/s after
compilation, compile time, devices, global batch) into its folder.
"""

from __future__ import annotations

import functools
import json
import math
import signal
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P
from tqdm.auto import tqdm

from humanx_jax import checkpoint as ckpt
from humanx_jax import representation as rep
from humanx_jax import skeleton as S
from humanx_jax.config import Config, load_config, to_dict
from humanx_jax.data import ik
from humanx_jax.data import windows as windows_lib
from humanx_jax.planner import diffusion
from humanx_jax.planner.checkpoint import load_planner  # noqa: F401 (beside the planner)
from humanx_jax.planner.losses import planner_loss
from humanx_jax.planner.model import HIST_CLIP, Planner, denormalise, normalise

CKPT_VERSION = 1


# ----------------------------------------------------------------------------- data


def load_clips(cfg: Config, data_dir=None):
    """(train, val) lists of Interactions from a `humanx data synth` folder, a dataset root, or
    the built-in generator."""
    from humanx_jax.motion import load_npz

    if data_dir is not None:
        root = Path(data_dir)
        index_file = root / "index.json"
        if not index_file.exists():
            raise FileNotFoundError(f"{root}: no index.json (write one with `humanx data synth`)")
        index = json.loads(index_file.read_text())
        clips = index["clips"] if isinstance(index, dict) else index
        train, val = [], []
        for item in clips:
            inter = load_npz(root / "clips" / f"{item['name']}.npz")
            (train if item["split"] == "train" else val if item["split"] == "val"
             else []).append(inter)
        return train, val
    if cfg.data.dataset != "synthetic":
        raise ValueError(f"dataset {cfg.data.dataset!r}: pass --data with the converted folder")
    from humanx_jax.data import synth

    clips = synth.generate_dataset(cfg.data.synthetic_n, cfg.data.synthetic_seed,
                                   cfg.data.synthetic_version)
    train = [c for c in clips if synth.split_of(c) == "train"]
    val = [c for c in clips if synth.split_of(c) == "val"]
    return train, val


def with_warmup_distance(cfg: Config, train_clips, progress: bool = True) -> Config:
    """``cfg`` with ``representation.warmup_distance`` (where the reactor waits before the first
    plan) set to the training clips' median first-frame pelvis distance, unless the config sets
    it. The value travels in the checkpoint's config. train_clips: Interactions."""
    import dataclasses

    if cfg.representation.warmup_distance is not None:
        return cfg
    d = round(S.first_frame_distance((c.reactor.joints, c.actor.joints) for c in train_clips), 3)
    if progress:
        print(f"warm-up distance {d:.3f} m: median first-frame pelvis distance of "
              f"{len(train_clips)} training clips", flush=True)
    return dataclasses.replace(
        cfg, representation=dataclasses.replace(cfg.representation, warmup_distance=d))


def embed_texts(clips, encoder_name: str, max_length: int, cache=None):
    """Unique texts of all clips -> ({text: row}, (U+1, E) table whose last row is "no text").

    The encoder is frozen, so embeddings are cached in ``cache`` (npz of texts, embeddings and
    the encoder name). A cache that holds every text needed is used without loading the encoder
    (this is how GPU machines without the encoder package train).
    """
    uniq = sorted({t for c in clips for t in c.text if t})
    emb = None
    if cache is not None and Path(cache).exists():
        with np.load(cache, allow_pickle=False) as f:
            if str(f["encoder"]) == encoder_name and int(f["max_length"]) == max_length:
                have = {str(t): i for i, t in enumerate(f["texts"])}
                if all(t in have for t in uniq):
                    emb = np.asarray(f["embeddings"])[[have[t] for t in uniq]].reshape(
                        len(uniq), -1)
    if emb is None:
        from humanx_jax.text import TextEncoder

        enc = TextEncoder.load(encoder_name, max_length=max_length)
        emb = enc.encode(uniq) if uniq else np.zeros((0, enc.dim), np.float32)
        if cache is not None:
            from humanx_jax.motion import atomic_write

            def _write(tmp):
                with open(tmp, "wb") as fh:
                    np.savez(fh, texts=np.array(uniq, dtype=np.str_), embeddings=emb,
                             encoder=np.array(encoder_name), max_length=np.int64(max_length))

            atomic_write(cache, _write)
    table = np.concatenate([emb, np.zeros((1, emb.shape[1]), np.float32)])
    return {t: i for i, t in enumerate(uniq)}, table.astype(np.float32)


# ----------------------------------------------------------------------------- statistics


def compute_stats(planner: Planner, sampler, batches: int = 8):
    """Statistics over ground-truth windows of h+k frames from a WindowSampler's first batches.

    Unlike ``data.windows.stats_from_sampler`` (which featurises the dataset's own rotations),
    rotations are derived from positions here, as the training step and the online planner
    derive them, so the statistics match the features the model actually sees.
    """
    win = planner.h + planner.k
    feat = jax.jit(lambda r, a: planner.featurise(r, a)[0])
    zs = []
    for i in range(batches):
        b = sampler.batch(i)
        zs.append(np.asarray(feat(b["reactor"][:, :win], b["actor"][:, :win])))
    stats = windows_lib.compute_stats(np.concatenate(zs).reshape(-1, rep.FEATURE_DIM))
    return {"mean": np.asarray(stats["mean"], np.float32),
            "std": np.asarray(stats["std"], np.float32)}


def make_sampler(clips, text_index, text_table, h, k, n_windows, batch, seed, actor_noise=None):
    """A data.windows.WindowSampler over ``clips`` whose text slot holds the clip's embeddings
    (and, with ``actor_noise`` (a ``data.noise.CameraNoise``), each batch's ``actor_obs``)."""
    ds = windows_lib.DatasetArrays.from_interactions(clips)
    none_row = len(text_table) - 1
    rows = np.array([text_index[t] for t in ds.text_table] + [none_row], np.int64)
    return windows_lib.WindowSampler(ds, h, k, n_windows, batch, seed, split=None,
                                     text_embed=lambda tidx: text_table[rows[tidx]],
                                     text_dim=text_table.shape[1], actor_noise=actor_noise)


# ----------------------------------------------------------------------------- devices

DATA_AXIS = "data"


def make_mesh(devices: int = 0) -> Mesh:
    """1-D mesh (axis ``"data"``) over the first ``devices`` local devices; 0 means all of them."""
    local = jax.local_devices()
    n = len(local) if devices == 0 else int(devices)
    if n < 0:
        raise ValueError(f"planner_train.devices must be >= 0 (0: all local devices), got {n}")
    if n > len(local):
        raise ValueError(f"planner_train.devices={n} but this host has only {len(local)} local "
                         f"{local[0].platform} device(s)")
    return Mesh(np.array(local[:n]), (DATA_AXIS,))


def mesh_shardings(mesh: Mesh):
    """(batch sharding: leading axis split over ``"data"``, replicated sharding) of ``mesh``."""
    return NamedSharding(mesh, P(DATA_AXIS)), NamedSharding(mesh, P())


def check_batch_divisible(batch: int, mesh: Mesh, what: str = "planner_train.batch"):
    n = mesh.devices.size
    if batch % n:
        raise ValueError(f"{what}={batch} is not divisible by the {n} devices of the data-parallel "
                         f"mesh: use a multiple of {n} or set planner_train.devices")


def shard_batch(arrays, mesh: Mesh):
    """Place a tuple of host arrays, each (B, ...), on ``mesh`` split along B (B % devices == 0)."""
    batch_sharding, _ = mesh_shardings(mesh)
    return tuple(jax.device_put(x, batch_sharding) for x in arrays)


def sharding_report(tree) -> dict:
    """{"spec", "devices", "shard_shape"} of the first leaf of ``tree`` (for logs and tests)."""
    leaf = jax.tree_util.tree_leaves(tree)[0]
    sh = leaf.sharding
    return {"spec": str(getattr(sh, "spec", None)), "devices": len(sh.device_set),
            "shape": list(leaf.shape), "shard_shape": list(sh.shard_shape(leaf.shape))}


class ThroughputMeter:
    """Training iterations/s after compilation, excluding validation and checkpoint writes
    (None when every iteration of the run was in a compiling call).

    ``first(variant)``/``compiled(...)`` time the first call of each jit variant (compile + one
    group); ``pause``/``resume`` bracket work that is not training. Time is only read after
    blocking on the train state, so asynchronous dispatch does not hide device work.
    """

    def __init__(self):
        self.compile_s = {}
        self.steady_s = 0.0
        self.steady_it = 0
        self._t0 = None
        self._it0 = 0

    def resume(self, it):
        self._t0, self._it0 = time.perf_counter(), it

    def pause(self, state, it):
        if self._t0 is not None:
            jax.block_until_ready(state)
            self.steady_s += time.perf_counter() - self._t0
            self.steady_it += it - self._it0
            self._t0 = None

    def summary(self, **extra) -> dict:
        rate = self.steady_it / self.steady_s if self.steady_it and self.steady_s > 0 else None
        out = {"iterations_per_s": rate, "steady_iterations": self.steady_it,
               "steady_seconds": self.steady_s, "compile_s": dict(self.compile_s)}
        out.update(extra)
        if "global_batch" in out:
            out["samples_per_s"] = None if rate is None else rate * out["global_batch"]
        return out


# ----------------------------------------------------------------------------- training step


def gt_probability(it, phases):
    """Probability of using the ground-truth history at iteration ``it`` (Algorithm 2)."""
    p1, p2, _ = phases
    it = jnp.asarray(it, jnp.float32)
    mixed = 1.0 - (it - p1) / max(p2, 1)
    return jnp.clip(jnp.where(it < p1, 1.0, mixed), 0.0, 1.0)


def make_optimizer(cfg: Config):
    tc = cfg.planner_train
    total = max(sum(tc.phase_steps), tc.warmup + 1)
    lr = optax.warmup_cosine_decay_schedule(0.0, tc.lr, tc.warmup, total, end_value=tc.lr * 0.1)
    return optax.chain(optax.clip_by_global_norm(tc.grad_clip),
                       optax.adamw(lr, weight_decay=tc.weight_decay))


def make_group_step(planner: Planner, tx, cfg: Config, mesh: Mesh | None = None):
    """Step over one span of N windows, jit-compiled with explicit shardings on ``mesh``.

    ``step(train_state, stats, reactor, actor, text, has_text, rng, rollout, actor_obs=None)``:
    train_state and stats replicated, the batch arrays (B, ...) split along B over the mesh's
    ``"data"`` axis, rng (2,) replicated; ``rollout`` (bool) picks one of two compiled variants
    (phase 1 skips the rollout). ``actor_obs`` (B, h+N*k, 22, 3): the actor as observed (the
    depth-camera augmentation, ``planner_train.actor_noise``), used for the history features
    only; targets keep the clean ``actor``; None: ``actor``. Returns (new train_state, mean
    metrics), both replicated. ``mesh`` defaults to a one-device mesh.
    """
    h, k = planner.h, planner.k
    n_win = cfg.planner_train.windows
    steps = cfg.diffusion.steps
    rcfg, lcfg = cfg.representation, cfg.loss
    sched = planner.schedule
    ema_decay = cfg.planner_train.ema
    phases = cfg.planner_train.phase_steps

    def window_loss(params, hist_n, target_n, text, mask, t, noise, stats):
        z_t = diffusion.q_sample(sched, target_n, t, noise)
        pred = planner.apply(params, z_t, hist_n, t, text, mask)
        return planner_loss(pred, target_n, hist_n, stats, lcfg, rcfg)

    def group(train_state, stats, reactor, actor, text, has_text, rng, actor_obs, rollout: bool):
        """reactor, actor, actor_obs: (B, h+N*k, 22, 3); text: (B, E); has_text: (B,)."""
        rot = ik.rotations_from_positions(reactor)
        b = reactor.shape[0]

        def body(carry, i):
            params, ema, opt_state, it, hist_r, hist_q, rng = carry
            start = i * k
            a_win = jax.lax.dynamic_slice_in_dim(actor, start, h + k, axis=1)
            a_obs = jax.lax.dynamic_slice_in_dim(actor_obs, start, h + k, axis=1)
            r_fut = jax.lax.dynamic_slice_in_dim(reactor, start + h, k, axis=1)
            q_fut = jax.lax.dynamic_slice_in_dim(rot, start + h, k, axis=1)
            r_win = jnp.concatenate([hist_r, r_fut], axis=1)
            q_win = jnp.concatenate([hist_q, q_fut], axis=1)
            # History features: the history actually used (ground truth or the model's rollout)
            # with the real actor. Target: the ground-truth future in the ground-truth history's
            # canonical frame, i.e. the data's continuation re-anchored to wherever the reactor
            # is (as DART-style scheduled training does). Re-canonicalising the raw ground-truth
            # future against a drifted rollout would put a jump into the target instead, and
            # that feedback made training diverge.
            z, tr = rep.canonicalise(r_win, a_obs, q_win, rcfg)
            r_gt = jax.lax.dynamic_slice_in_dim(reactor, start, h + k, axis=1)
            q_gt = jax.lax.dynamic_slice_in_dim(rot, start, h + k, axis=1)
            z_gt, _ = rep.canonicalise(r_gt, a_win, q_gt, rcfg)
            hist_n = jnp.clip(normalise(z[:, :h], stats), -HIST_CLIP, HIST_CLIP)
            target_n = normalise(z_gt[:, h:], stats)
            rng, kt, kn, km, ks, ku = jax.random.split(rng, 6)
            t = jax.random.randint(kt, (b,), 0, steps)
            noise = jax.random.normal(kn, target_n.shape)
            mask = has_text * (jax.random.uniform(km, (b,)) >= cfg.diffusion.text_drop)
            (loss, terms), grads = jax.value_and_grad(window_loss, has_aux=True)(
                params, hist_n, target_n, text, mask, t, noise, stats)
            updates, opt_state = tx.update(grads, opt_state, params)
            params = optax.apply_updates(params, updates)
            ema = jax.tree_util.tree_map(lambda e, p: ema_decay * e + (1 - ema_decay) * p, ema,
                                         params)
            it = it + 1
            next_r, next_q = r_win[:, -h:], q_win[:, -h:]
            if rollout:
                def roll(_):
                    fut_n = planner.sample_normalised(jax.lax.stop_gradient(params), hist_n,
                                                      text, has_text, ks)
                    z_full = jnp.concatenate([z[:, :h], denormalise(fut_n, stats)], axis=1)
                    r_pred, _, q_pred = rep.recover(z_full, tr, cfg=rcfg)
                    use = jax.random.uniform(ku, (b,)) >= gt_probability(it, phases)
                    sel = lambda x, y: jnp.where(use[:, None, None, None], x, y)  # noqa: E731
                    return sel(r_pred[:, -h:], next_r), sel(q_pred[:, -h:], next_q), use.mean()

                def keep(_):
                    return next_r, next_q, jnp.float32(0.0)

                next_r, next_q, frac = jax.lax.cond(i < n_win - 1, roll, keep, None)
            else:
                frac = jnp.float32(0.0)
            out = dict(terms, loss=loss, rollout_frac=frac)
            return (params, ema, opt_state, it, next_r, next_q, rng), out

        params, ema, opt_state, it = (train_state["params"], train_state["ema"],
                                      train_state["opt_state"], train_state["step"])
        carry = (params, ema, opt_state, it, reactor[:, :h], rot[:, :h], rng)
        carry, outs = jax.lax.scan(body, carry, jnp.arange(n_win))
        params, ema, opt_state, it, _, _, _ = carry
        new_state = {"params": params, "ema": ema, "opt_state": opt_state, "step": it}
        return new_state, jax.tree_util.tree_map(jnp.mean, outs)

    mesh = make_mesh(1) if mesh is None else mesh
    batch_s, rep_s = mesh_shardings(mesh)
    in_shardings = (rep_s, rep_s, batch_s, batch_s, batch_s, batch_s, rep_s, batch_s)
    variants = {r: jax.jit(functools.partial(group, rollout=r), in_shardings=in_shardings,
                           out_shardings=(rep_s, rep_s)) for r in (False, True)}

    def step(train_state, stats, reactor, actor, text, has_text, rng, rollout: bool,
             actor_obs=None):
        obs = actor if actor_obs is None else actor_obs
        return variants[bool(rollout)](train_state, stats, reactor, actor, text, has_text, rng,
                                       obs)

    step.variants = variants
    return step


def make_eval_fn(planner: Planner, cfg: Config, mesh: Mesh | None = None, batch: int | None = None):
    """Validation: losses with ground-truth history and the sampled window's joint error.

    ``evaluate(params, stats, reactor, actor, text, has_text, rng)`` with reactor/actor
    (B, >=h+k, 22, 3), text (B, E), has_text (B,). On ``mesh`` the batch is split over the
    devices when ``batch`` is divisible by their number, else replicated.
    """
    h, k = planner.h, planner.k
    rcfg = cfg.representation

    def evaluate(params, stats, reactor, actor, text, has_text, rng):
        z, tr = rep.canonicalise(reactor[:, :h + k], actor[:, :h + k], None, rcfg)
        zn = normalise(z, stats)
        hist_n, target_n = zn[:, :h], zn[:, h:]
        b = reactor.shape[0]
        kt, kn, ks = jax.random.split(rng, 3)
        t = jax.random.randint(kt, (b,), 0, cfg.diffusion.steps)
        z_t = diffusion.q_sample(planner.schedule, target_n, t,
                                 jax.random.normal(kn, target_n.shape))
        pred = planner.apply(params, z_t, hist_n, t, text, has_text)
        loss, terms = planner_loss(pred, target_n, hist_n, stats, cfg.loss, rcfg)
        fut_n = planner.sample_normalised(params, hist_n, text, has_text, ks)
        z_full = jnp.concatenate([z[:, :h], denormalise(fut_n, stats)], axis=1)
        r_pred, a_pred = rep.recover_joints(z_full, tr, cfg=rcfg)
        mpjpe = jnp.mean(jnp.linalg.norm(r_pred[:, h:] - reactor[:, h:h + k], axis=-1))
        actor_err = jnp.mean(jnp.linalg.norm(a_pred[:, h:] - actor[:, h:h + k], axis=-1))
        return dict(terms, loss=loss, sample_mpjpe_mm=mpjpe * 1000, actor_pred_mm=actor_err * 1000)

    if mesh is None:
        return jax.jit(evaluate)
    batch_s, rep_s = mesh_shardings(mesh)
    data_s = batch_s if batch is not None and batch % mesh.devices.size == 0 else rep_s
    return jax.jit(evaluate, in_shardings=(rep_s, rep_s, data_s, data_s, data_s, data_s, rep_s),
                   out_shardings=rep_s)


# ----------------------------------------------------------------------------- checkpoints


def pack_train_state(train_state, rng, stats):
    """The checkpointed pytree of a training run (planner and baselines): params, EMA,
    optimiser state, step, RNG key data and the normalisation statistics."""
    return {"params": train_state["params"], "ema": train_state["ema"],
            "opt_state": serialization.to_state_dict(train_state["opt_state"]),
            "step": np.int64(train_state["step"]), "rng": np.asarray(jax.random.key_data(rng))
            if jnp.issubdtype(rng.dtype, jax.dtypes.prng_key) else np.asarray(rng),
            "stats": {"mean": np.asarray(stats["mean"]), "std": np.asarray(stats["std"])}}


def restore_train_state(ckpt_dir, train_state, rng):
    """Newest checkpoint of ``ckpt_dir`` in the structure of ``train_state`` (a fresh one).
    -> (train_state, rng, stats, meta)."""
    stats0 = {"mean": np.zeros(rep.FEATURE_DIM, np.float32),
              "std": np.ones(rep.FEATURE_DIM, np.float32)}
    state, meta, _ = ckpt.restore(ckpt_dir, target=pack_train_state(train_state, rng, stats0))
    restored = {"params": state["params"], "ema": state["ema"],
                "opt_state": serialization.from_state_dict(train_state["opt_state"],
                                                           state["opt_state"]),
                "step": jnp.int32(state["step"])}
    stats = {k_: jnp.asarray(v) for k_, v in state["stats"].items()}
    print(f"resumed from {ckpt_dir} at iteration {int(state['step'])}")
    return restored, jnp.asarray(state["rng"], jnp.uint32), stats, meta


def _meta(cfg: Config, encoder_name: str, text_dim: int, extra=None):
    meta = {"version": CKPT_VERSION, "kind": "planner", "config": to_dict(cfg),
            "feature_dim": rep.FEATURE_DIM, "text_encoder": encoder_name, "text_dim": text_dim}
    meta.update(extra or {})
    return meta


def export_planner(src_dir, dst_dir, dtype=jnp.bfloat16):
    """Write an inference-only copy (EMA params cast to ``dtype``, stats, config) for shipping."""
    state, meta, step = ckpt.restore(src_dir)
    small = {"ema": jax.tree_util.tree_map(lambda x: np.asarray(x).astype(dtype), state["ema"]),
             "stats": state["stats"]}
    meta = dict(meta, exported_from_step=int(step), dtype=str(np.dtype(dtype)))
    return ckpt.save(dst_dir, int(step), small, meta, max_to_keep=1)


# ----------------------------------------------------------------------------- the loop


def check_denoiser(src_dir, meta: dict, cfg: Config) -> None:
    """A clear error when the checkpoint in ``src_dir`` (its ``meta``) was trained with another
    denoiser config than ``cfg``'s (its weights would not fit)."""
    if meta.get("config", {}).get("denoiser") != to_dict(cfg)["denoiser"]:
        raise ckpt.CheckpointError(f"{src_dir}: checkpoint was trained with another denoiser "
                                   f"config: {meta.get('config', {}).get('denoiser')}")


def init_weights(src_dir, cfg: Config, params):
    """(params, stats) of the planner checkpoint or export ``src_dir`` (its EMA weights, cast to
    the dtypes of ``params``, the fresh parameters of ``cfg``'s planner), for fine-tuning; a
    clear error when it was trained with another denoiser config."""
    state, meta, _ = ckpt.restore(src_dir)
    if meta.get("kind") != "planner":
        raise ckpt.CheckpointError(f"{src_dir}: not a planner checkpoint (kind={meta.get('kind')})")
    check_denoiser(src_dir, meta, cfg)
    ema = jax.tree_util.tree_map(lambda x, like: jnp.asarray(x, like.dtype), state["ema"], params)
    stats = {k_: jnp.asarray(v) for k_, v in state["stats"].items()}
    return ema, stats


def train_planner(cfg: Config, out_dir=None, data_dir=None, resume: bool = False,
                  max_seconds: float | None = None, progress: bool = True,
                  init_from=None) -> dict:
    """Run (or continue) scheduled training. Returns a summary dict (last metrics, step, paths).
    init_from: a planner checkpoint or export to start from (fine-tuning; fresh optimizer and
    step count; its normalisation stats are kept); ignored when resuming."""
    tc = cfg.planner_train
    out = Path(out_dir or tc.out_dir)
    ckpt_dir = out / "checkpoints"
    planner = Planner(cfg)
    h, k, n_win = planner.h, planner.k, tc.windows
    total = -(-sum(tc.phase_steps) // tc.windows) * tc.windows  # whole groups of N windows

    if not resume and ckpt.latest_step(ckpt_dir) is not None:
        raise FileExistsError(f"{ckpt_dir} already holds checkpoints: pass --resume to continue "
                              f"or choose another --out")
    mesh = make_mesh(tc.devices)
    check_batch_divisible(tc.batch, mesh)
    n_dev = mesh.devices.size
    batch_sharding, replicated = mesh_shardings(mesh)
    dev0 = mesh.devices.flat[0]
    print(f"planner: data-parallel over {n_dev} {dev0.platform} device(s) "
          f"({dev0.device_kind}), global batch {tc.batch} = {tc.batch // n_dev} per device",
          flush=True)
    train_clips, val_clips = load_clips(cfg, data_dir)
    cfg = with_warmup_distance(cfg, train_clips or val_clips, progress)
    cache = Path(cfg.data.cache_dir) / f"text_{Path(cfg.text.encoder).name}.npz"
    text_index, text_table = embed_texts(train_clips + val_clips, cfg.text.encoder,
                                         cfg.text.max_length, cache)
    if text_table.shape[1] != cfg.denoiser.text_dim:
        raise ValueError(f"text encoder gives {text_table.shape[1]}-dim embeddings but "
                         f"denoiser.text_dim is {cfg.denoiser.text_dim}")
    span = h + n_win * k
    from humanx_jax.data.noise import camera_noise

    actor_noise = camera_noise(tc.actor_noise)
    data = make_sampler(train_clips, text_index, text_table, h, k, n_win, tc.batch, tc.seed,
                        actor_noise=actor_noise)
    val_batch = min(64, max(tc.batch, 8))
    val_data = make_sampler(val_clips or train_clips, text_index, text_table, h, k, n_win,
                            val_batch, tc.seed + 1)

    tx = make_optimizer(cfg)
    rng = jax.random.PRNGKey(tc.seed)
    params = planner.init(rng)
    train_state = {"params": params, "ema": params, "opt_state": tx.init(params),
                   "step": jnp.int32(0)}
    if resume and ckpt.latest_step(ckpt_dir) is not None:
        train_state, rng, stats, meta = restore_train_state(ckpt_dir, train_state, rng)
        check_denoiser(ckpt_dir, meta, cfg)
    elif init_from is not None:
        params, stats = init_weights(init_from, cfg, params)
        train_state = dict(train_state, params=params, ema=params)
        print(f"fine-tuning from {init_from} (fresh optimizer)", flush=True)
    else:
        stats = {k_: jnp.asarray(v) for k_, v in compute_stats(planner, data).items()}

    # Replicate the state on the mesh (a checkpoint restores to host arrays, whatever the
    # number of devices it was written from).
    train_state = jax.device_put(train_state, replicated)
    stats = jax.device_put(stats, replicated)
    group_step = make_group_step(planner, tx, cfg, mesh)
    evaluate = make_eval_fn(planner, cfg, mesh, val_batch)
    metrics_path = out / "metrics.jsonl"
    out.mkdir(parents=True, exist_ok=True)
    meta = _meta(cfg, cfg.text.encoder, text_table.shape[1], {"span": span})

    def unpack(b):
        return (b["reactor"], b["actor"], b["text"],
                (b["text_index"] >= 0).astype(np.float32))

    def train_arrays(b):  # + the observed actor when the camera-noise augmentation is on
        return unpack(b) + ((b["actor_obs"],) if "actor_obs" in b else ())

    def obs(arrays):
        return arrays[4] if len(arrays) > 4 else None

    def save(step_):
        ckpt.save(ckpt_dir, step_, pack_train_state(train_state, rng, stats), meta)

    stop = {"flag": False}

    def on_term(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    old = signal.signal(signal.SIGTERM, on_term)
    start_step = int(train_state["step"])
    t_start = time.time()
    last = {}
    bar = tqdm(total=total, initial=start_step, disable=not progress, desc="planner",
               unit="it", dynamic_ncols=True, mininterval=2.0)
    meter = ThroughputMeter()
    batch_arrays = in_flight = None
    # host batches made ahead by a thread pool (the camera-noise augmentation costs ~0.2 s a
    # batch of 256 spans on one core: without it the host, not the GPU, set the pace)
    batches = data.prefetch(start_step // n_win)
    try:
        it = start_step
        while it < total and not stop["flag"]:
            # the next prefetched batch is data.batch(it // n_win): it advances by n_win a group
            batch_arrays = shard_batch(train_arrays(next(batches)), mesh)
            rollout = (it + n_win) > tc.phase_steps[0]
            rng, sk = jax.random.split(rng)
            variant = "rollout" if rollout else "supervised"
            if variant not in meter.compile_s:  # first call: compile + one group, timed apart
                meter.pause(train_state, it)
                t0 = time.perf_counter()
                train_state, m = group_step(train_state, stats, *batch_arrays[:4], sk,
                                            rollout=rollout, actor_obs=obs(batch_arrays))
                jax.block_until_ready(train_state)
                meter.compile_s[variant] = time.perf_counter() - t0
                prev, it = it, it + n_win
                meter.resume(it)
            else:
                train_state, m = group_step(train_state, stats, *batch_arrays[:4], sk,
                                            rollout=rollout, actor_obs=obs(batch_arrays))
                prev, it = it, it + n_win  # the step adds n_win; no device sync per group
                # At most two groups in flight: the host builds the next batch while the
                # devices run this one, and queued inputs cannot pile up on the devices.
                if in_flight is not None:
                    jax.block_until_ready(in_flight)
            in_flight = m
            bar.update(it - prev)
            if it // tc.log_every != prev // tc.log_every or it >= total:
                m = {k_: float(v) for k_, v in m.items()}
                last = m
                bar.set_postfix(loss=f"{m['loss']:.3f}", simple=f"{m['simple']:.3f}",
                                foot=f"{m['foot']:.3f}", inter=f"{m['inter']:.4f}",
                                prefix=f"{m['prefix']:.3f}",
                                p_gt=f"{float(gt_probability(it, tc.phase_steps)):.2f}")
                with open(metrics_path, "a") as f:
                    f.write(json.dumps({"step": it, "split": "train", "time": time.time() - t_start,
                                        **m}) + "\n")
            do_val = it // tc.val_every != prev // tc.val_every or it >= total
            do_ckpt = it // tc.ckpt_every != prev // tc.ckpt_every or it >= total
            if do_val or do_ckpt:
                meter.pause(train_state, it)
            if do_val:
                vr, va, vtext, vhas = unpack(val_data.batch(0))
                vm = {k_: float(v) for k_, v in evaluate(train_state["ema"], stats, vr, va, vtext,
                                                          vhas, jax.random.PRNGKey(1)).items()}
                last.update({f"val_{k_}": v for k_, v in vm.items()})
                with open(metrics_path, "a") as f:
                    f.write(json.dumps({"step": it, "split": "val", **vm}) + "\n")
            if do_ckpt:
                save(it)
            if do_val or do_ckpt:
                meter.resume(it)
            if max_seconds is not None and time.time() - t_start > max_seconds:
                print(f"\nstopping after {time.time() - t_start:.0f} s (--max-seconds)")
                break
    except KeyboardInterrupt:
        print("\ninterrupted: writing a checkpoint")
        stop["flag"] = True
    finally:
        batches.close()
        bar.close()
        signal.signal(signal.SIGTERM, old)
        meter.pause(train_state, int(train_state["step"]))
        if int(train_state["step"]) != (ckpt.latest_step(ckpt_dir) or 0):
            save(int(train_state["step"]))
    plot_curves(metrics_path, out / "training_curves.png")
    throughput = meter.summary(
        devices=n_dev, platform=dev0.platform, device_kind=dev0.device_kind,
        global_batch=tc.batch, per_device_batch=tc.batch // n_dev,
        iterations=int(train_state["step"]) - start_step, start_step=start_step,
        seconds=time.time() - t_start,
        sharding={"batch": sharding_report(batch_arrays) if batch_arrays else None,
                  "params": sharding_report(train_state["params"]),
                  "opt_state": sharding_report(train_state["opt_state"])})
    (out / "throughput.json").write_text(json.dumps(throughput, indent=1) + "\n")
    return {"step": int(train_state["step"]), "total": total, "metrics": last,
            "checkpoints": str(ckpt_dir), "seconds": time.time() - t_start,
            "finished": int(train_state["step"]) >= total, "throughput": throughput}


def plot_curves(metrics_path, png_path):
    """Training/validation curves from metrics.jsonl (last record per step wins)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not Path(metrics_path).exists():
        return None
    rows = [json.loads(x) for x in Path(metrics_path).read_text().splitlines() if x.strip()]
    series = {}
    for r in rows:
        series.setdefault(r["split"], {})[r["step"]] = r
    keys = ["loss", "simple", "foot", "inter", "prefix", "sample_mpjpe_mm"]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6))
    for ax, key in zip(axes.ravel(), keys):
        for split, by_step in series.items():
            steps = sorted(s for s in by_step if key in by_step[s])
            if steps:
                ax.plot(steps, [by_step[s][key] for s in steps], label=split)
        ax.set_title(key)
        ax.set_xlabel("iteration")
        if key != "sample_mpjpe_mm":
            ax.set_yscale("log")
        if ax.lines:
            ax.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=80)
    plt.close(fig)
    return png_path


def cmd_train_planner(args):
    cfg = load_config(args.config, args.set)
    summary = train_planner(cfg, out_dir=args.out, data_dir=args.data, resume=args.resume,
                            max_seconds=args.max_seconds, init_from=args.init_from)
    m = summary["metrics"]
    print(f"iteration {summary['step']}/{summary['total']} in {summary['seconds']:.0f} s; "
          + ", ".join(f"{k}={v:.4g}" for k, v in sorted(m.items()) if not math.isnan(v)))
    t = summary["throughput"]
    rate = ("no steady iterations" if t["iterations_per_s"] is None else
            f"{t['iterations_per_s']:.2f} it/s ({t['samples_per_s']:.0f} samples/s)")
    print(f"throughput: {rate} after compilation on {t['devices']} device(s), global batch "
          f"{t['global_batch']}; compile "
          + ", ".join(f"{k} {v:.1f} s" for k, v in t["compile_s"].items()))
    print(f"checkpoints: {summary['checkpoints']}")
    return 0

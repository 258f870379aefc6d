"""Training of the results table's baselines (``humanx_jax/baselines.py``) on the planner's data.

Same clips, same text embeddings (and embedding cache), same window sampler and feature
statistics as ``train/planner.py`` (imported from there, not copied); one window (h + k frames) of
ground-truth history per sample, ``sum(planner_train.phase_steps)`` iterations, AdamW with the
planner's schedule (:func:`train.planner.make_optimizer`), EMA weights for evaluation.

* ``camdm``: a diffusion step ``t ~ U[0, T)`` per sample, the reactor's clean future noised with
  the planner's schedule, the denoiser predicts it back (x0), loss
  :func:`humanx_jax.baselines.camdm_loss`. Text is dropped at ``diffusion.text_drop`` for
  classifier-free guidance.
* ``interformer``: one deterministic pass, MSE (:func:`humanx_jax.baselines.regression_loss`);
  text dropped at the same rate so it also runs unconstrained.

Run folders look like the planner's: ``checkpoints/`` (Orbax: params, EMA, optimiser state, step,
RNG, stats; metadata ``kind`` = the baseline's kind), ``metrics.jsonl`` (``split`` train / val)
and ``training_curves.png``. A run can be resumed; SIGTERM and Ctrl-C write a checkpoint first.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from humanx_jax import baselines as B
from humanx_jax.baselines import load_baseline  # noqa: F401 (beside the models)
from humanx_jax import checkpoint as ckpt
from humanx_jax import representation as rep
from humanx_jax.config import Config, to_dict
from humanx_jax.planner import diffusion
from humanx_jax.planner.model import normalise

CKPT_VERSION = 1


def make_train_step(model, tx, cfg: Config):
    """jit-compiled update on one batch of windows.

    ``step(state, stats, reactor, actor, text, has_text, rng) -> (state, metrics)`` with
    reactor, actor: (B, h+k, 22, 3) world joints; text: (B, E); has_text: (B,); state: dict
    {"params", "ema", "opt_state", "step"}; metrics: dict of scalars.
    """
    h = model.h
    rcfg = cfg.representation
    ema_decay = cfg.planner_train.ema
    diffusive = model.kind == "camdm"

    def loss_fn(params, stats, hist_n, target_n, text, mask, rng):
        tokens = model.history_tokens(hist_n)
        if diffusive:
            b = target_n.shape[0]
            kt, kn = jax.random.split(rng)
            t = jax.random.randint(kt, (b,), 0, cfg.diffusion.steps)
            x0 = B.reactor_slots(jnp.pad(target_n, ((0, 0), (0, 0), (0, B.COND_DIM - B.X_DIM))))
            z_t = diffusion.q_sample(model.schedule, x0, t, jax.random.normal(kn, x0.shape))
            pred = model.apply(params, z_t, tokens, t, text, mask)[..., :B.X_DIM]
            return B.camdm_loss(pred, target_n, hist_n, stats, cfg)
        pred = model.apply(params, tokens, text, mask)
        return B.regression_loss(pred, target_n)

    def step(state, stats, reactor, actor, text, has_text, rng):
        z, _ = rep.canonicalise(reactor, actor, None, rcfg)     # (B, h+k, 443), IK rotations
        zn = normalise(z, stats)
        hist_n, target_n = zn[:, :h], zn[:, h:, :B.X_DIM]
        km, kl = jax.random.split(rng)
        mask = has_text * (jax.random.uniform(km, has_text.shape) >= cfg.diffusion.text_drop)
        (loss, terms), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            state["params"], stats, hist_n, target_n, text, mask, kl)
        updates, opt_state = tx.update(grads, state["opt_state"], state["params"])
        params = optax.apply_updates(state["params"], updates)
        ema = jax.tree_util.tree_map(lambda e, p: ema_decay * e + (1 - ema_decay) * p,
                                     state["ema"], params)
        new = {"params": params, "ema": ema, "opt_state": opt_state, "step": state["step"] + 1}
        return new, dict(terms, loss=loss)

    return jax.jit(step)


def make_eval_fn(model, cfg: Config):
    """Validation on ground-truth history: the loss terms and the predicted window's reactor
    joint error (mm). Arguments as :func:`make_train_step`'s step (params instead of state)."""
    h, k = model.h, model.k
    rcfg = cfg.representation

    def evaluate(params, stats, reactor, actor, text, has_text, rng):
        z, _ = rep.canonicalise(reactor, actor, None, rcfg)
        zn = normalise(z, stats)
        hist_n, target_n = zn[:, :h], zn[:, h:, :B.X_DIM]
        kt, kn, ks = jax.random.split(rng, 3)
        tokens = model.history_tokens(hist_n)
        if model.kind == "camdm":
            b = target_n.shape[0]
            t = jax.random.randint(kt, (b,), 0, cfg.diffusion.steps)
            x0 = B.reactor_slots(jnp.pad(target_n, ((0, 0), (0, 0), (0, B.COND_DIM - B.X_DIM))))
            z_t = diffusion.q_sample(model.schedule, x0, t, jax.random.normal(kn, x0.shape))
            pred = model.apply(params, z_t, tokens, t, text, has_text)[..., :B.X_DIM]
            loss, terms = B.camdm_loss(pred, target_n, hist_n, stats, cfg)
        else:
            loss, terms = B.regression_loss(model.apply(params, tokens, text, has_text), target_n)
        out = model.sample_window(params, stats, reactor[:, :h], actor[:, :h], text, has_text, ks)
        mpjpe = jnp.mean(jnp.linalg.norm(out["reactor"] - reactor[:, h:h + k], axis=-1))
        return dict(terms, loss=loss, sample_mpjpe_mm=mpjpe * 1000)

    return jax.jit(evaluate)


def _meta(cfg: Config, text_dim: int) -> dict:
    return {"version": CKPT_VERSION, "kind": cfg.baseline.kind, "config": to_dict(cfg),
            "feature_dim": rep.FEATURE_DIM, "cond_dim": B.COND_DIM,
            "text_encoder": cfg.text.encoder, "text_dim": text_dim}


def train_baseline(cfg: Config, out_dir=None, data_dir=None, resume: bool = False,
                   max_seconds: float | None = None, progress: bool = True) -> dict:
    """Train (or continue) the baseline of ``cfg.baseline.kind``. Arguments and the returned
    summary as :func:`train.planner.train_planner` (step, total, metrics, checkpoints, seconds,
    finished)."""
    from train.planner import compute_stats, embed_texts, load_clips, make_optimizer, make_sampler
    from train.planner import pack_train_state, plot_curves, restore_train_state
    from train.planner import with_warmup_distance

    model = B.make_model(cfg)
    tc = cfg.planner_train
    out = Path(out_dir or tc.out_dir)
    ckpt_dir = out / "checkpoints"
    total = int(sum(tc.phase_steps))
    if total < 1:
        raise ValueError(f"planner_train.phase_steps {tc.phase_steps}: no iterations to train")
    if not resume and ckpt.latest_step(ckpt_dir) is not None:
        raise FileExistsError(f"{ckpt_dir} already holds checkpoints: pass --resume to continue "
                              f"or choose another --out")
    if resume and ckpt.latest_step(ckpt_dir) is not None:
        old = ckpt.read_meta(ckpt_dir)
        if old.get("kind") != cfg.baseline.kind or \
                old.get("config", {}).get("denoiser") != to_dict(cfg)["denoiser"]:
            raise ckpt.CheckpointError(f"{ckpt_dir}: checkpoint is a {old.get('kind')} with "
                                       f"denoiser {old.get('config', {}).get('denoiser')}, not "
                                       f"this config's {cfg.baseline.kind}")
    train_clips, val_clips = load_clips(cfg, data_dir)
    cfg = with_warmup_distance(cfg, train_clips or val_clips, progress)
    cache = Path(cfg.data.cache_dir) / f"text_{Path(cfg.text.encoder).name}.npz"
    text_index, text_table = embed_texts(train_clips + val_clips, cfg.text.encoder,
                                         cfg.text.max_length, cache)
    if text_table.shape[1] != cfg.denoiser.text_dim:
        raise ValueError(f"text encoder gives {text_table.shape[1]}-dim embeddings but "
                         f"denoiser.text_dim is {cfg.denoiser.text_dim}")
    h, k = model.h, model.k
    data = make_sampler(train_clips, text_index, text_table, h, k, 1, tc.batch, tc.seed)
    val_data = make_sampler(val_clips or train_clips, text_index, text_table, h, k, 1,
                            min(64, max(tc.batch, 8)), tc.seed + 1)

    tx = make_optimizer(cfg)
    rng = jax.random.PRNGKey(tc.seed)
    params = model.init(rng)
    state = {"params": params, "ema": params, "opt_state": tx.init(params), "step": jnp.int32(0)}
    if resume and ckpt.latest_step(ckpt_dir) is not None:
        state, rng, stats, _ = restore_train_state(ckpt_dir, state, rng)
    else:
        stats = {key: jnp.asarray(v) for key, v in compute_stats(model, data).items()}

    step_fn = make_train_step(model, tx, cfg)
    evaluate = make_eval_fn(model, cfg)
    out.mkdir(parents=True, exist_ok=True)
    metrics_path = out / "metrics.jsonl"
    meta = _meta(cfg, text_table.shape[1])

    def unpack(b):
        return (b["reactor"], b["actor"], b["text"], (b["text_index"] >= 0).astype(np.float32))

    def save(it):
        ckpt.save(ckpt_dir, it, pack_train_state(state, rng, stats), meta)

    stop = {"flag": False}
    old_handler = signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    start = int(state["step"])
    t_start = time.time()
    last = {}
    bar = tqdm(total=total, initial=start, disable=not progress, desc=cfg.baseline.kind,
               unit="it", dynamic_ncols=True, mininterval=2.0)
    try:
        it = start
        while it < total and not stop["flag"]:
            rng, sk = jax.random.split(rng)
            state, m = step_fn(state, stats, *unpack(data.batch(it)), sk)
            prev, it = it, it + 1
            bar.update(1)
            if it // tc.log_every != prev // tc.log_every or it >= total:
                last = {key: float(v) for key, v in m.items()}
                bar.set_postfix(loss=f"{last['loss']:.3f}")
                with open(metrics_path, "a") as f:
                    f.write(json.dumps({"step": it, "split": "train",
                                        "time": time.time() - t_start, **last}) + "\n")
            if it // tc.val_every != prev // tc.val_every or it >= total:
                vm = {key: float(v) for key, v in evaluate(state["ema"], stats,
                                                           *unpack(val_data.batch(0)),
                                                           jax.random.PRNGKey(1)).items()}
                last.update({f"val_{key}": v for key, v in vm.items()})
                with open(metrics_path, "a") as f:
                    f.write(json.dumps({"step": it, "split": "val", **vm}) + "\n")
            if it // tc.ckpt_every != prev // tc.ckpt_every or it >= total:
                save(it)
            if max_seconds is not None and time.time() - t_start > max_seconds:
                print(f"\nstopping after {time.time() - t_start:.0f} s (max_seconds)")
                break
    except KeyboardInterrupt:
        print("\ninterrupted: writing a checkpoint")
        stop["flag"] = True
    finally:
        bar.close()
        signal.signal(signal.SIGTERM, old_handler)
        if int(state["step"]) != (ckpt.latest_step(ckpt_dir) or 0):
            save(int(state["step"]))
    plot_curves(metrics_path, out / "training_curves.png")
    return {"step": int(state["step"]), "total": total, "metrics": last,
            "checkpoints": str(ckpt_dir), "seconds": time.time() - t_start,
            "finished": int(state["step"]) >= total}

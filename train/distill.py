"""``humanx train distill``: progressive distillation of a trained planner into a few-step one.

The method and its reasons are in ``humanx_jax/planner/distill.py``. The loop here: load the
teacher checkpoint (its EMA weights, statistics and config), then run the halving stages
(``distill_stages``: 4, 2, 1 student steps for T = 8 and ``diffusion.student_steps = 1``), each
``ceil(distill.steps / stages)`` iterations. Stage 1's teacher is the guided planner (both CFG
branches); every later stage's teacher is the previous stage's student (EMA), frozen. Each stage
starts the student from its teacher and a fresh AdamW (warm-up, cosine decay to 0.1 x lr).
One iteration: a batch of ground-truth windows (h history + k future frames) from the teacher's
training data, prompts dropped at ``diffusion.text_drop`` so the student learns the unguided case
too, the loss of ``planner.distill.distill_loss``.

Checkpoints (Orbax, ``OUT/checkpoints``, every ``distill.ckpt_every`` iterations, at the end of
every stage, on interruption) are planner checkpoints: ``kind: planner`` with the student config
(``diffusion.sampler: distilled``, ``student_steps`` of the stage the weights belong to), EMA
student as ``ema``, the statistics, plus what resuming needs (raw student, the stage's teacher,
optimiser state, step, stage, RNG). ``load_planner``, ``humanx react/serve/eval --checkpoint``
and the interaction step therefore sample with the student of any checkpoint of the run.
``OUT/metrics.jsonl`` has the training loss per log step and, at the start and end of every
stage and every ``distill.val_every``, on one fixed validation batch: the stage's distillation
loss and ``gap``, the RMS (normalised features) between the student's window and the original
teacher's guided T-step deterministic (DDIM) window from the same noise.
"""

from __future__ import annotations

import dataclasses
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
from tqdm.auto import tqdm

from humanx_jax import checkpoint as ckpt
from humanx_jax.config import Config, from_dict, load_config
from humanx_jax.planner import distill
from humanx_jax.planner.diffusion import guided_x0
from humanx_jax.planner.model import HIST_CLIP, Planner, normalise


def student_config(teacher_cfg: Config, cfg: Config, student_steps: int | None = None) -> Config:
    """The student's config: the teacher's (sizes, data, representation, text) with the
    distilled sampler, ``cfg``'s ``diffusion.student_steps`` / ``guidance`` / ``text_drop``
    and ``distill`` section. Refuses a ``cfg`` whose denoiser is not the teacher's."""
    if cfg.denoiser != teacher_cfg.denoiser:
        raise ValueError(f"the teacher's denoiser is {teacher_cfg.denoiser} but the config "
                         f"{cfg.name!r} says {cfg.denoiser}: pick the preset of the teacher's "
                         f"size (e.g. default-onestep for the default planner)")
    n = cfg.diffusion.student_steps if student_steps is None else int(student_steps)
    diff = dataclasses.replace(teacher_cfg.diffusion, sampler="distilled", student_steps=n,
                               guidance=cfg.diffusion.guidance, text_drop=cfg.diffusion.text_drop)
    return dataclasses.replace(teacher_cfg, name=cfg.name, diffusion=diff, distill=cfg.distill)


def with_student_steps(cfg: Config, n: int) -> Config:
    return dataclasses.replace(cfg, diffusion=dataclasses.replace(cfg.diffusion, student_steps=n))


def make_optimizer(cfg: Config, stage_steps: int):
    dc = cfg.distill
    total = max(stage_steps, dc.warmup + 1)
    lr = optax.warmup_cosine_decay_schedule(0.0, dc.lr, dc.warmup, total, end_value=dc.lr * 0.1)
    return optax.chain(optax.clip_by_global_norm(dc.grad_clip),
                       optax.adamw(lr, weight_decay=0.0))


def make_features(planner: Planner):
    """Jit-compiled ``features(stats, reactor, actor)`` -> (history (B, h, D), future (B, k, D)):
    normalised canonical features of ground-truth windows, reactor/actor (B, h+k, 22, 3). Kept
    out of the step and validation programs so the rotation fit compiles once per batch size."""
    h = planner.h

    def features(stats, reactor, actor):
        zn = normalise(planner.featurise(reactor, actor)[0], stats)
        return jnp.clip(zn[:, :h], -HIST_CLIP, HIST_CLIP), zn[:, h:]

    return jax.jit(features)


def make_distill_step(planner: Planner, tx, cfg: Config):
    """``step(state, teacher, hist, x0, text, has_text, rng, student_steps, guidance)``: one
    AdamW update of the student. state: {"params", "ema", "opt_state", "step"}; teacher:
    denoiser params; hist: (B, h, D), x0: (B, k, D) from :func:`make_features`; text: (B, E);
    has_text: (B,); ``student_steps`` (int, traced: no recompile between stages) and
    ``guidance`` (float, or None for an unguided teacher; static): two compiled variants in a
    run, the guided first stage and the rest. Returns (state, {"loss"})."""
    sched = planner.schedule
    decay = cfg.distill.ema
    drop = cfg.diffusion.text_drop

    def step(state, teacher, hist, x0, text, has_text, rng, student_steps, *, guidance):
        km, kl = jax.random.split(rng)
        mask = has_text * (jax.random.uniform(km, has_text.shape) >= drop)
        loss, grads = jax.value_and_grad(distill.distill_loss, argnums=1)(
            planner.apply, state["params"], teacher, sched, x0, hist, text, mask, kl,
            student_steps, guidance)
        updates, opt_state = tx.update(grads, state["opt_state"], state["params"])
        params = optax.apply_updates(state["params"], updates)
        ema = jax.tree_util.tree_map(lambda e, p: decay * e + (1.0 - decay) * p, state["ema"],
                                     params)
        return ({"params": params, "ema": ema, "opt_state": opt_state,
                 "step": state["step"] + 1}, {"loss": loss})

    variants = {}

    def run(state, teacher, hist, x0, text, has_text, rng, student_steps, guidance):
        key = None if guidance is None else float(guidance)
        if key not in variants:
            variants[key] = jax.jit(functools.partial(step, guidance=key))
        return variants[key](state, teacher, hist, x0, text, has_text, rng,
                             jnp.int32(student_steps))

    run.variants = variants
    return run


def make_val_fns(planner: Planner, cfg: Config):
    """Validation on a fixed batch (hist (B, h, D), x0 (B, k, D) from :func:`make_features`;
    text (B, E); has_text (B,)), as three jit-compiled functions:

    * ``reference(teacher0, hist, text, has_text, rng)`` -> (B, k, D): the original guided
      teacher's T-step deterministic (DDIM) window (computed once per run);
    * ``loss(student, teacher, hist, x0, text, has_text, rng, student_steps, guidance)``: the
      stage's distillation loss without prompt dropout (student_steps traced, guidance static);
    * ``gap(student, hist, text, has_text, rng, ref, student_steps)``: RMS between the student's
      ``student_steps``-step window (static) and ``ref`` from the same noise, normalised units.
    """
    k = planner.k
    sched = planner.schedule
    w = cfg.diffusion.guidance

    def guided(p, z, hist, t, text, mask):
        return guided_x0(planner.apply, p, z, hist, t, text, mask, w)

    def reference(teacher0, hist, text, has_text, rng):
        return distill.sample_ddim(guided, teacher0, sched, hist, text, has_text, rng, k,
                                   cfg.diffusion.steps)

    def loss(student, teacher, hist, x0, text, has_text, rng, student_steps, *, guidance):
        return distill.distill_loss(planner.apply, student, teacher, sched, x0, hist, text,
                                    has_text, rng, student_steps, guidance)

    def gap(student, hist, text, has_text, rng, ref, *, student_steps):
        got = distill.sample_ddim(planner.apply, student, sched, hist, text, has_text, rng, k,
                                  student_steps)
        return jnp.sqrt(jnp.mean(jnp.square(got - ref)))

    return (jax.jit(reference), jax.jit(loss, static_argnames="guidance"),
            jax.jit(gap, static_argnames="student_steps"))


def _pack(state, teacher, stage: int, rng, stats):
    return {"params": state["params"], "ema": state["ema"], "teacher": teacher,
            "opt_state": serialization.to_state_dict(state["opt_state"]),
            "step": np.int64(state["step"]), "stage": np.int64(stage),
            "rng": np.asarray(rng), "stats": {k: np.asarray(v) for k, v in stats.items()}}


def distill_planner(cfg: Config, teacher_dir, out_dir, data_dir=None, resume: bool = False,
                    steps: int | None = None, max_seconds: float | None = None,
                    progress: bool = True) -> dict:
    """Run (or continue) progressive distillation of the planner checkpoint ``teacher_dir``.

    ``cfg`` supplies ``diffusion.student_steps`` / ``guidance`` / ``text_drop`` and the
    ``distill`` section (``steps`` overrides ``distill.steps``); everything else is the
    teacher's. Returns a summary dict (step, total, stage, last metrics, checkpoint folder)."""
    from train.planner import _meta, embed_texts, load_clips, load_planner, make_sampler

    out = Path(out_dir)
    ckpt_dir = out / "checkpoints"
    if not resume and ckpt.latest_step(ckpt_dir) is not None:
        raise FileExistsError(f"{ckpt_dir} already holds checkpoints: pass --resume to continue "
                              f"or choose another --out")
    _, teacher0, stats, tmeta = load_planner(teacher_dir)
    teacher_cfg = from_dict(tmeta["config"])
    if teacher_cfg.diffusion.sampler != "ddpm":
        raise ValueError(f"{teacher_dir}: the teacher must be a DDPM planner, not a "
                         f"{teacher_cfg.diffusion.sampler} one")
    if steps is not None:
        cfg = dataclasses.replace(cfg, distill=dataclasses.replace(cfg.distill, steps=int(steps)))
    scfg = student_config(teacher_cfg, cfg)
    dc = scfg.distill
    stages = distill.distill_stages(scfg.diffusion.steps, scfg.diffusion.student_steps)
    stage_steps = max(1, -(-dc.steps // len(stages)))
    planner = Planner(scfg)
    h, k = planner.h, planner.k

    train_clips, val_clips = load_clips(scfg, data_dir)
    cache = Path(scfg.data.cache_dir) / f"text_{Path(scfg.text.encoder).name}.npz"
    text_index, text_table = embed_texts(train_clips + val_clips, scfg.text.encoder,
                                         scfg.text.max_length, cache)
    data = make_sampler(train_clips, text_index, text_table, h, k, 1, dc.batch, dc.seed)
    val_data = make_sampler(val_clips or train_clips, text_index, text_table, h, k, 1,
                            min(64, max(dc.batch, 8)), dc.seed + 1)

    rng = jax.random.PRNGKey(dc.seed)
    stage, teacher = 0, teacher0
    tx = make_optimizer(scfg, stage_steps)
    state = {"params": teacher0, "ema": teacher0, "opt_state": tx.init(teacher0),
             "step": jnp.int32(0)}
    if resume and ckpt.latest_step(ckpt_dir) is not None:
        old = ckpt.read_meta(ckpt_dir).get("distill", {})
        if old.get("stage_steps") != stage_steps or tuple(old.get("stages", ())) != stages:
            raise ValueError(f"{ckpt_dir}: the run has stages {old.get('stages')} of "
                             f"{old.get('stage_steps')} iterations; this call asks for "
                             f"{list(stages)} of {stage_steps} (keep --steps and the config)")
        saved, _, _ = ckpt.restore(ckpt_dir, target=_pack(state, teacher, stage, rng, stats))
        state = {"params": saved["params"], "ema": saved["ema"],
                 "opt_state": serialization.from_state_dict(state["opt_state"],
                                                            saved["opt_state"]),
                 "step": jnp.int32(saved["step"])}
        teacher, stage = saved["teacher"], int(saved["stage"])
        rng = jnp.asarray(saved["rng"], jnp.uint32)
        print(f"resumed from {ckpt_dir} at iteration {int(saved['step'])} (stage {stage + 1}/"
              f"{len(stages)}, {stages[stage]} steps)", flush=True)
    total = stage_steps * len(stages)
    features = make_features(planner)
    step_fn = make_distill_step(planner, tx, scfg)
    ref_fn, val_loss_fn, gap_fn = make_val_fns(planner, scfg)
    val_key = jax.random.PRNGKey(1)
    val_batch = None   # the fixed validation batch and its reference window, made on first use
    out.mkdir(parents=True, exist_ok=True)
    metrics_path = out / "metrics.jsonl"
    w = scfg.diffusion.guidance

    def guidance_of(st):
        return w if st == 0 else None   # stage 1's teacher is the guided planner

    def save(st):
        meta = _meta(with_student_steps(scfg, stages[st]), scfg.text.encoder, text_table.shape[1],
                     {"distill": {"teacher": str(teacher_dir), "stage": st, "stages": list(stages),
                                  "stage_steps": stage_steps, "guidance": w}})
        ckpt.save(ckpt_dir, int(state["step"]), _pack(state, teacher, st, rng, stats), meta)

    def unpack(b):
        """(hist (B, h, D), x0 (B, k, D), text (B, E), has_text (B,)) of a sampler batch."""
        hist, x0 = features(stats, jnp.asarray(b["reactor"]), jnp.asarray(b["actor"]))
        return (hist, x0, jnp.asarray(b["text"]),
                jnp.asarray((b["text_index"] >= 0).astype(np.float32)))

    def validate(it, st, when):
        nonlocal val_batch
        if val_batch is None:
            hist, x0, text, has = unpack(val_data.batch(0))
            val_batch = (hist, x0, text, has, ref_fn(teacher0, hist, text, has, val_key))
        hist, x0, text, has, ref = val_batch
        params = state["ema"]
        vm = {"loss": float(val_loss_fn(params, teacher, hist, x0, text, has, val_key,
                                        jnp.int32(stages[st]), guidance=guidance_of(st))),
              "gap": float(gap_fn(params, hist, text, has, val_key, ref,
                                  student_steps=stages[st]))}
        with open(metrics_path, "a") as f:
            f.write(json.dumps({"step": it, "split": "val", "stage": st, "when": when,
                                "student_steps": stages[st], **vm}) + "\n")
        return vm

    stop = {"flag": False}

    def on_term(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    old_handler = signal.signal(signal.SIGTERM, on_term)
    t_start = time.time()
    last = {}
    bar = tqdm(total=total, initial=int(state["step"]), disable=not progress, desc="distill",
               unit="it", dynamic_ncols=True, mininterval=2.0)
    try:
        it = int(state["step"])
        while it < total and not stop["flag"]:
            if it // stage_steps != stage:   # next stage: the student becomes the teacher
                stage = it // stage_steps
                teacher = state["ema"]
                state = {"params": teacher, "ema": teacher, "opt_state": tx.init(teacher),
                         "step": state["step"]}
            if it % stage_steps == 0:        # where the stage starts from
                validate(it, stage, "start")
            rng, sk = jax.random.split(rng)
            state, m = step_fn(state, teacher, *unpack(data.batch(it)), sk, stages[stage],
                               guidance_of(stage))
            it += 1
            bar.update(1)
            end_of_stage = it % stage_steps == 0
            if it % dc.log_every == 0 or end_of_stage:
                last = {"loss": float(m["loss"])}
                bar.set_postfix(stage=f"{stage + 1}/{len(stages)}", steps=stages[stage],
                                loss=f"{last['loss']:.4f}")
                with open(metrics_path, "a") as f:
                    f.write(json.dumps({"step": it, "split": "train", "stage": stage,
                                        "student_steps": stages[stage],
                                        "time": time.time() - t_start, **last}) + "\n")
            if it % dc.val_every == 0 or end_of_stage:
                vm = validate(it, stage, "end" if end_of_stage else "during")
                last.update({f"val_{k_}": v for k_, v in vm.items()})
            if it % dc.ckpt_every == 0 or end_of_stage:
                save(stage)
            if max_seconds is not None and time.time() - t_start > max_seconds:
                print(f"\nstopping after {time.time() - t_start:.0f} s (--max-seconds)")
                break
    except KeyboardInterrupt:
        print("\ninterrupted: writing a checkpoint")
        stop["flag"] = True
    finally:
        bar.close()
        signal.signal(signal.SIGTERM, old_handler)
        if int(state["step"]) != (ckpt.latest_step(ckpt_dir) or 0):
            save(stage)
    return {"step": int(state["step"]), "total": total, "stage": stage, "stages": list(stages),
            "stage_steps": stage_steps, "metrics": last, "checkpoints": str(ckpt_dir),
            "seconds": time.time() - t_start, "finished": int(state["step"]) >= total}


def cmd_train_distill(args):
    cfg = load_config(args.config, args.set)
    s = distill_planner(cfg, args.teacher, args.out, data_dir=args.data, resume=args.resume,
                        steps=args.steps, max_seconds=args.max_seconds)
    m = s["metrics"]
    print(f"iteration {s['step']}/{s['total']} (stages {s['stages']} of {s['stage_steps']} "
          f"iterations) in {s['seconds']:.0f} s; "
          + ", ".join(f"{k}={v:.4g}" for k, v in sorted(m.items()) if not math.isnan(v)))
    print(f"checkpoints: {s['checkpoints']} (a planner checkpoint: pass it as --checkpoint)")
    return 0

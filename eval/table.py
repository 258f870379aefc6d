"""``humanx eval table``: the paper's comparison and ablation tables on the built-in data, from
one config, resumable.

A table config (``configs/eval/*.yaml``, see ``configs/eval/table.yaml``) names a base planner
preset, a training budget (``iterations`` per row) and a list of rows. Each row is a model
(``planner``, ``camdm``, ``interformer``) plus config overrides (``set``: the CLI's
``section.key=value`` strings), sampled with or without text, optionally through the physics
tracker. For every row ``humanx eval table``:

1. resolves the row's :class:`humanx_jax.config.Config` (base preset + the table's ``set`` + the
   budget + the row's ``set``); rows whose resolved training config is identical share one model
   (e.g. "ours", "unconstrained" and the physics rows are one training);
2. trains the model unless ``OUT/models/<kind>-<hash>/done.json`` says it is finished (an
   interrupted training continues from its last checkpoint);
3. evaluates it with the same sweep as ``humanx eval`` (``eval.sweep.sweep_model``: the built-in
   test split, every planner window batched, ``seeds`` seeds, mean and 95% interval) unless
   ``OUT/rows/<row>.json`` holds a result with the same signature (model, checkpoint step, text,
   physics and sweep settings);
4. writes ``OUT/table.md`` (the paper's layout: Reaction | Physics | Interaction | Latency),
   ``OUT/table.json`` (every number, per seed too), ``OUT/plots/metrics.png`` (bars with 95%
   intervals), ``OUT/plots/training_curves.png`` and appends what it did to ``OUT/log.jsonl``.

Resuming: ``--resume`` reuses every finished training and evaluation; an interrupted training
continues from its last checkpoint; ``--max-seconds`` stops starting new work after that long (a
running training stops with a checkpoint) and leaves the remaining rows ``pending`` in the
outputs, so a table can be spread over several time-limited GPU sessions.

Physics rows (``physics: true``) run the planner's windows through
``humanx_jax.interaction.InteractionSystem.rollout`` with a tracker checkpoint; when the module
or the checkpoint is missing, the row is reported as skipped with the reason (no numbers).

Text embeddings come from the frozen encoder through the project's cache
(``data.cache_dir/text_<encoder>.npz``): this command adds the test split's prompts to it, so a
machine without the encoder package can run the table once the cache has been made elsewhere.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shlex
import time
from pathlib import Path

import numpy as np
import yaml

from eval.results import ARROW, COLUMNS, best_rows, fmt, markdown_table, slug  # noqa: F401
from eval.sweep import CachedTexts, cached_texts
from humanx_jax.config import (BASELINE_KINDS, DEFAULT_REPLAN_EVERY, Config, load_config,
                               to_dict, with_retired)

TABLE_VERSION = 1


# ----------------------------------------------------------------------------- the spec


@dataclasses.dataclass(frozen=True)
class RowSpec:
    """One row of the table (see the module docstring)."""

    name: str
    group: str = ""                    # the paper's "Class" column (Baselines, Losses, ...)
    model: str = "planner"             # planner | camdm | interformer
    set: tuple[str, ...] = ()          # config overrides, "section.key=value"
    text: bool = True                  # sample with the clip's prompt (False: unconstrained)
    physics: bool = False              # through the tracker and MJX (interaction.rollout)
    tracker: str = ""                  # tracker checkpoint ("" : the shipped one)
    replan_every: int = DEFAULT_REPLAN_EVERY   # physics rows: frames between plans
    optional: bool = False             # run only with the table's ``optional: true``
    iterations: int = 0                # training budget of this row (0: the table's)


@dataclasses.dataclass(frozen=True)
class EvalSpec:
    """The sweep every row goes through (``humanx eval``'s settings)."""

    n_clips: int = 2400                # size of the built-in set whose test split is used
    data_seed: int = 0
    frames: int = 120                  # crop length (30 fps)
    seeds: int = 20
    iv_every: int = 10                 # interpenetration volume on every N-th frame
    max_clips: int = 0                 # 0: the whole test split
    evaluator: str = ""                # evaluator checkpoint ("": the shipped one)
    latency_repeats: int = 20          # timed windows of the batch-1 latency (their median)


@dataclasses.dataclass(frozen=True)
class TableSpec:
    name: str
    base: str = "default"              # planner preset every row starts from
    iterations: int = 1000             # training iterations per row (the budget knob)
    phases: tuple[float, ...] = ()     # planner phase fractions (default: the base's proportions)
    set: tuple[str, ...] = ()          # overrides for every row
    eval: EvalSpec = EvalSpec()
    rows: tuple[RowSpec, ...] = ()
    optional: bool = False             # also run rows marked optional
    videos: int = 2                    # example interactions kept per row (for the report)
    ours: str = "ours"                 # the row the report compares with the baselines
    out_dir: str = "runs/table"


def _fields(cls, raw: dict, where: str) -> dict:
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: expected a mapping, got {raw!r}")
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(names))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown} (known: {sorted(names)})")
    out = {}
    for key, val in raw.items():
        default = names[key].default
        if isinstance(default, tuple):
            val = tuple(val) if isinstance(val, (list, tuple)) else (val,)
        elif isinstance(default, bool):
            val = bool(val)
        elif isinstance(default, int) and val is not None:
            val = int(val)
        elif val is None:
            val = default
        out[key] = val
    return out


def load_table(path, iterations: int | None = None) -> TableSpec:
    """Read a table config (YAML). ``iterations`` overrides its budget. Errors name the file."""
    p = Path(path)
    if not p.exists():
        known = sorted(str(x) for x in (Path(__file__).resolve().parents[1] / "configs" / "eval")
                       .glob("*.yaml"))
        raise FileNotFoundError(f"table config {path} not found (known: {known})")
    raw = yaml.safe_load(p.read_text()) or {}
    raw.setdefault("name", p.stem)
    rows_raw = raw.pop("rows", None)
    if not rows_raw:
        raise ValueError(f"{p}: a table needs a non-empty 'rows' list")
    ev = EvalSpec(**_fields(EvalSpec, raw.pop("eval", {}) or {}, f"{p}: eval"))
    rows = []
    for i, r in enumerate(rows_raw):
        row = RowSpec(**_fields(RowSpec, r, f"{p}: rows[{i}]"))
        if row.model not in BASELINE_KINDS:
            raise ValueError(f"{p}: row {row.name!r}: model {row.model!r} is not one of "
                             f"{list(BASELINE_KINDS)}")
        if row.physics and row.model != "planner":
            raise ValueError(f"{p}: row {row.name!r}: physics rows need model: planner")
        rows.append(row)
    names = [r.name for r in rows]
    dup = sorted({n for n in names if names.count(n) > 1} | ({"ground truth"} & set(names)))
    if dup:
        raise ValueError(f"{p}: row names must be unique and not 'ground truth': {dup}")
    spec = TableSpec(**_fields(TableSpec, raw, str(p)), eval=ev, rows=tuple(rows))
    if iterations is not None:
        spec = dataclasses.replace(spec, iterations=int(iterations))
    if spec.iterations < 1 or any(r.iterations < 0 for r in rows):
        raise ValueError(f"{p}: iterations must be >= 1")
    return spec


def split_iterations(total: int, fractions) -> list[int]:
    """``total`` iterations over the planner's phases in proportion to ``fractions``
    (rounded, summing to ``total``). split_iterations(1000, (4, 3, 3)) == [400, 300, 300]."""
    f = np.asarray(fractions, np.float64)
    if f.ndim != 1 or len(f) != 3 or (f < 0).any() or f.sum() <= 0:
        raise ValueError(f"phases must be 3 non-negative fractions, got {list(fractions)}")
    cum = np.round(np.cumsum(f) / f.sum() * total).astype(int)
    return [int(x) for x in np.diff(np.concatenate([[0], cum]))]


def row_config(spec: TableSpec, row: RowSpec) -> Config:
    """The row's full config: base preset + table ``set`` + the budget + the row's ``set``."""
    base = load_config(spec.base)
    iters = row.iterations or spec.iterations
    phases = split_iterations(iters, spec.phases or base.planner_train.phase_steps)
    overrides = [*spec.set, f"baseline.kind={row.model}",
                 f"planner_train.phase_steps=[{phases[0]},{phases[1]},{phases[2]}]", *row.set]
    return load_config(spec.base, overrides)


def _hash(obj) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:10]


def model_key(cfg: Config) -> str:
    """Hash of everything that changes a trained model (not the name, run folder, caches or the
    tracker section)."""
    d = with_retired(to_dict(cfg))
    d.pop("name", None)
    d.pop("tracker", None)
    d["planner_train"].pop("out_dir", None)
    d["data"].pop("cache_dir", None)
    return _hash(d)


def arch_key(cfg: Config) -> str:
    """Hash of what sampling depends on: rows with equal keys share one compiled window."""
    d = with_retired(to_dict(cfg))
    return _hash({k: d[k] for k in ("representation", "denoiser", "diffusion", "baseline")})


# ----------------------------------------------------------------------------- physics


def physics_unavailable(row: RowSpec) -> str | None:
    """Why a physics row cannot run here (None: it can); see
    :func:`eval.sweep.physics_unavailable`."""
    from eval import sweep

    return sweep.physics_unavailable(row.tracker or None, hint="or give the row a 'tracker' path")


def physics_react_fn(row: RowSpec, model, params, stats, actor, text, has_text):
    """:func:`eval.sweep.physics_react_fn` with the row's tracker and replanning interval."""
    from eval import sweep

    return sweep.physics_react_fn(model, params, stats, actor, text, has_text,
                                  tracker=row.tracker or None, replan_every=row.replan_every)


# ----------------------------------------------------------------------------- running


class TableExistsError(FileExistsError, ValueError):
    """The output folder already holds a table run (and --resume was not given). A ValueError
    too, so the CLI prints it as one line."""


class _Log:
    def __init__(self, path: Path, echo):
        self.path, self.echo = path, echo

    def __call__(self, event: str, **kw):
        rec = {"time": time.time(), "event": event, **kw}
        with open(self.path, "a") as f:
            f.write(json.dumps(rec, default=str) + "\n")
        if self.echo:
            extra = " ".join(f"{k}={v}" for k, v in kw.items() if k not in ("signature",))
            print(f"[table] {event} {extra}", flush=True)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _write_json(path: Path, obj):
    from humanx_jax.motion import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: Path(tmp).write_text(json.dumps(obj, indent=1, default=str)))


class _OutOfTime(Exception):
    """The table's --max-seconds ran out (training was checkpointed)."""


def _train(cfg: Config, mdir: Path, key: str, row: RowSpec, log, progress: bool,
           deadline: float | None = None) -> dict:
    """Train the row's model into ``mdir`` unless done; returns done.json's contents. With a
    ``deadline`` (time.time()), training stops with a checkpoint when it passes (_OutOfTime)."""
    from humanx_jax import checkpoint as ckpt

    done = _read_json(mdir / "done.json")
    if done and done.get("key") == key and done.get("finished"):
        log("skip-train", row=row.name, model_dir=str(mdir), step=done["step"])
        return done
    resume = ckpt.latest_step(mdir / "checkpoints") is not None
    (mdir).mkdir(parents=True, exist_ok=True)
    _write_json(mdir / "config.json", {"key": key, "config": to_dict(cfg)})
    spent = (_read_json(mdir / "time.json") or {}).get("seconds", 0.0)
    log("train", row=row.name, model=cfg.baseline.kind, model_dir=str(mdir), resume=resume,
        iterations=int(sum(cfg.planner_train.phase_steps)))
    if cfg.baseline.kind == "planner":
        from train.planner import train_planner as fit
    else:
        from train.baselines import train_baseline as fit
    budget = None if deadline is None else max(1.0, deadline - time.time())
    summary = fit(cfg, mdir, None, resume=resume, max_seconds=budget, progress=progress)
    spent += summary["seconds"]
    _write_json(mdir / "time.json", {"seconds": spent})
    if not summary["finished"] and deadline is not None and time.time() >= deadline:
        log("paused", row=row.name, step=summary["step"], total=summary["total"])
        raise _OutOfTime(row.name)
    if not summary["finished"]:
        raise KeyboardInterrupt(f"training of {row.name!r} stopped at {summary['step']}/"
                                f"{summary['total']}; rerun with --resume to continue")
    done = {"key": key, "step": summary["step"], "finished": True, "train_seconds": spent,
            "kind": cfg.baseline.kind, "metrics": summary["metrics"]}
    _write_json(mdir / "done.json", done)
    log("trained", row=row.name, model_dir=str(mdir), seconds=round(summary["seconds"], 1))
    return done


class _Inputs:
    """What evaluation and training need, built on first use (a resumed run whose rows are all
    finished builds none of it): the test split, the prompts' embeddings, the evaluator, the
    ground-truth cross-distance statistics."""

    def __init__(self, spec: TableSpec, cfgs: dict[str, Config]):
        self.spec, self.cfgs = spec, cfgs
        encs = {(c.text.encoder, c.text.max_length) for c in cfgs.values()}
        if len(encs) != 1:
            raise ValueError(f"all rows must use one text encoder, got {sorted(encs)}")
        (self.encoder, self.max_length), = encs
        first = next(iter(cfgs.values()))
        self.cache = Path(first.data.cache_dir) / f"text_{Path(self.encoder).name}.npz"
        self._test = self._texts = self._ev = self._gt_cd = None
        self.training_prompts = False

    @property
    def test(self) -> dict:
        if self._test is None:
            from eval import sweep

            e = self.spec.eval
            self._test = sweep.load_test_split(e.n_clips, e.data_seed, e.frames,
                                               e.max_clips or None)
        return self._test

    def texts(self, training: bool = False) -> CachedTexts:
        """Embeddings of the test prompts (and, with ``training``, of every training clip's,
        so that training finds them all in the shared cache and never rewrites it)."""
        if self._texts is None or (training and not self.training_prompts):
            prompts = set(self.test["texts"])
            if training:
                from train.planner import load_clips

                seen = set()
                for c in self.cfgs.values():
                    key = json.dumps(to_dict(c)["data"], sort_keys=True)
                    if key not in seen:
                        seen.add(key)
                        tr, va = load_clips(c)
                        prompts |= {t for clip in tr + va for t in clip.text if t}
                self.training_prompts = True
            self._texts = cached_texts(sorted(prompts), self.encoder, self.max_length,
                                       self.cache)
        return self._texts

    @property
    def text(self) -> np.ndarray:
        """(N, E) embeddings of the test prompts (zeros where a clip has none)."""
        t = self.texts()
        return np.stack([t.embed(x) for x in self.test["texts"]])

    @property
    def has_text(self) -> np.ndarray:
        return np.array([1.0 if t else 0.0 for t in self.test["texts"]], np.float32)

    @property
    def evaluator_dir(self) -> Path:
        from humanx_jax.checkpoint import DEFAULT_EVALUATOR

        e = self.spec.eval.evaluator
        return Path(e) if e else DEFAULT_EVALUATOR

    @property
    def evaluator_name(self) -> str:
        """The evaluator folder as written in reports (relative to the repository if inside)."""
        p = self.evaluator_dir.resolve()
        root = Path(__file__).resolve().parents[1]
        return str(p.relative_to(root)) if p.is_relative_to(root) else str(p)

    @property
    def ev(self):
        if self._ev is None:
            from eval.sweep import load_evaluator

            self._ev = load_evaluator(self.evaluator_dir, self.encoder, self.max_length,
                                      self.texts())
        return self._ev

    @property
    def gt_cd(self) -> dict:
        if self._gt_cd is None:
            from eval import sweep

            self._gt_cd = sweep.cross_distance_reference(self.test["reactor"], self.test["actor"])
        return self._gt_cd


def _row_signature(row: RowSpec, key: str, step: int, eval_sig: dict) -> str:
    return _hash({"model": key, "step": step, "text": row.text, "physics": row.physics,
                  "tracker": row.tracker, "replan_every": row.replan_every if row.physics else None,
                  "eval": eval_sig, "v": TABLE_VERSION})


def _finished(rows_dir: Path, row: RowSpec, cfg: Config, key: str, mdir: Path,
              eval_sig: dict) -> bool:
    """Whether a row needs no work: trained and evaluated with the current signature."""
    done = _read_json(mdir / "done.json")
    if not (done and done.get("key") == key and done.get("finished")):
        return False
    res = _read_json(rows_dir / f"{slug(row.name)}.json")
    return bool(res) and res.get("signature") == _row_signature(row, key, done["step"], eval_sig)


def run_table(spec: TableSpec, out_dir=None, resume: bool = False, progress: bool = True,
              echo: bool = True, command: str | None = None,
              max_seconds: float | None = None) -> dict:
    """Train and evaluate every row of ``spec`` (see the module docstring). ``command``: the
    command line to record. ``max_seconds``: stop starting new work after this long (a running
    training stops with a checkpoint); unfinished rows are marked ``pending`` and a later
    ``resume=True`` run continues them. Returns the result dict that is also written to
    ``OUT/table.json`` (``complete`` says whether every row ran)."""
    import jax

    t_start = time.time()
    deadline = None if max_seconds is None else t_start + float(max_seconds)
    out = Path(out_dir or spec.out_dir)
    if not resume and ((out / "rows").exists() or (out / "models").exists()):
        raise TableExistsError(f"{out} already holds a table run: pass --resume to continue it "
                              f"or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    log = _Log(out / "log.jsonl", echo)
    rows = [r for r in spec.rows if spec.optional or not r.optional]
    cfgs = {r.name: row_config(spec, r) for r in rows}
    inputs = _Inputs(spec, cfgs)
    ev_spec = spec.eval
    eval_sig = dataclasses.asdict(ev_spec)
    device = jax.devices()[0].device_kind
    log("start", table=spec.name, rows=len(rows), iterations=spec.iterations, resume=resume,
        device=device)
    rows_dir = out / "rows"
    rows_dir.mkdir(exist_ok=True)
    _write_json(out / "spec.json", dataclasses.asdict(spec))

    gt = _ground_truth_row(spec, inputs, rows_dir, eval_sig, log)

    # --- the rows
    info, metrics = {}, {"ground truth": gt["metrics"]}
    shared_models = {}
    out_of_time = False
    for row in rows:
        cfg = cfgs[row.name]
        key = model_key(cfg)
        mdir = out / "models" / f"{cfg.baseline.kind}-{key}"
        item = {"group": row.group, "model": row.model, "text": row.text, "physics": row.physics,
                "set": list(row.set), "model_dir": str(mdir.relative_to(out)), "status": "done",
                "note": ""}
        info[row.name] = item
        if row.physics:
            reason = physics_unavailable(row)
            if reason:
                item.update(status="skipped", note=reason)
                metrics[row.name] = None
                log("skip", row=row.name, reason=reason)
                continue
        out_of_time = out_of_time or (deadline is not None and time.time() >= deadline)
        if out_of_time and not _finished(rows_dir, row, cfg, key, mdir, eval_sig):
            item.update(status="pending", note="not run yet (--max-seconds); rerun with --resume")
            metrics[row.name] = None
            continue
        done = _read_json(mdir / "done.json")
        if not (done and done.get("key") == key and done.get("finished")):
            inputs.texts(training=True)   # every prompt in the shared cache before training
        try:
            done = _train(cfg, mdir, key, row, log, progress, deadline)
        except _OutOfTime:
            out_of_time = True
            item.update(status="pending", note="training paused (--max-seconds); rerun with "
                        "--resume")
            metrics[row.name] = None
            continue
        item["train_seconds"] = done["train_seconds"]
        item["step"] = done["step"]
        sig = _row_signature(row, key, done["step"], eval_sig)
        rpath = rows_dir / f"{slug(row.name)}.json"
        res = _read_json(rpath)
        if res and res.get("signature") == sig:
            log("skip-eval", row=row.name)
        elif deadline is not None and time.time() >= deadline:
            out_of_time = True
            item.update(status="pending", note="trained, not evaluated yet (--max-seconds); "
                        "rerun with --resume")
            metrics[row.name] = None
            continue
        else:
            res = _evaluate_row(spec, row, cfg, mdir, sig, inputs, shared_models, device,
                                progress, rows_dir, log)
        item["eval_seconds"] = res["seconds"]
        item["device"] = res.get("device", device)
        item["per_seed"] = res["per_seed"]
        item["samples"] = f"rows/{slug(row.name)}_samples.npz"
        metrics[row.name] = res["metrics"]

    result = _table_result(spec, command, metrics, info, gt, inputs, device, out, resume,
                           t_start)
    log("finished", seconds=round(result["seconds"], 1),
        train_seconds=round(result["train_seconds"], 1))
    return result


def _ground_truth_row(spec: TableSpec, inputs, rows_dir: Path, eval_sig: dict, log) -> dict:
    """The ground-truth row (evaluated once per evaluation setting; reused on --resume)."""
    from eval import sweep

    ev_spec = spec.eval
    gt_path = rows_dir / "ground_truth.json"
    gt_sig = _hash({"eval": eval_sig, "v": TABLE_VERSION})
    gt = _read_json(gt_path)
    if gt and gt.get("signature") == gt_sig:
        log("skip-eval", row="ground truth")
        return gt
    t0 = time.time()
    test = inputs.test
    metrics = sweep.sweep_ground_truth(test, inputs.ev, ev_spec.seeds, ev_spec.iv_every,
                                       inputs.gt_cd)
    gt = {"signature": gt_sig, "metrics": metrics, "clips": int(len(test["actor"])),
          "seconds": time.time() - t0}
    np.savez(rows_dir / "ground_truth_samples.npz", actor=test["actor"][:spec.videos],
             reactor=test["reactor"][:spec.videos],
             texts=np.array(test["texts"][:spec.videos], dtype=np.str_))
    _write_json(gt_path, gt)
    log("evaluated", row="ground truth", seconds=round(gt["seconds"], 1))
    return gt


def _evaluate_row(spec: TableSpec, row: RowSpec, cfg: Config, mdir: Path, sig: str, inputs,
                  shared_models: dict, device: str, progress: bool, rows_dir: Path, log) -> dict:
    """Evaluate one trained row (kinematic, or through the tracker for a physics row); write
    ``rows/<slug>.json`` and its samples. -> the row's result dict."""
    from eval import sweep

    ev_spec = spec.eval
    t0 = time.time()
    model, params, stats, _ = sweep.load_model(mdir / "checkpoints")
    model = shared_models.setdefault(arch_key(cfg), model)
    test, text = inputs.test, inputs.text
    has_row = inputs.has_text if row.text else np.zeros(len(text), np.float32)
    react_fn = (physics_react_fn(row, model, params, stats, test["actor"], text, has_row)
                if row.physics else None)
    r = sweep.sweep_model(model, params, stats, test, text, has_row, inputs.ev,
                          ev_spec.seeds, ev_spec.iv_every, inputs.gt_cd,
                          react_fn=react_fn, progress=progress, desc=row.name,
                          keep=spec.videos, latency_repeats=ev_spec.latency_repeats)
    res = {"signature": sig, "metrics": r["metrics"], "per_seed": r["per_seed"],
           "seconds": time.time() - t0, "device": device}
    np.savez(rows_dir / f"{slug(row.name)}_samples.npz", reactor=r["samples"])
    _write_json(rows_dir / f"{slug(row.name)}.json", res)
    log("evaluated", row=row.name, seconds=round(res["seconds"], 1))
    return res


def _table_result(spec: TableSpec, command, metrics: dict, info: dict, gt: dict, inputs,
                  device: str, out: Path, resume: bool, t_start: float) -> dict:
    """The result dict of a table run; writes table.json, table.md and the plots."""
    import jax

    # Rows that share a model were trained once: count its time once.
    seen, train_s = set(), 0.0
    for i in info.values():
        if i["status"] == "done" and i["model_dir"] not in seen:
            seen.add(i["model_dir"])
            train_s += i.get("train_seconds", 0.0)
    eval_s = gt.get("seconds", 0.0) + sum(i.get("eval_seconds", 0.0) for i in info.values())
    result = {"name": spec.name, "command": command, "rows": metrics, "info": info,
              "config": {"table": dataclasses.asdict(spec), "clips": gt.get("clips"),
                         "frames": spec.eval.frames, "seeds": spec.eval.seeds,
                         "device": ", ".join(sorted({device} | {i["device"] for i in info.values()
                                                              if "device" in i})),
                         "jax": jax.__version__, "evaluator": inputs.evaluator_name},
              "train_seconds": train_s, "eval_seconds": eval_s}
    # every invocation of this table (a --resume or --report run adds one): command and wall time
    prev = (_read_json(out / "table.json") or {}).get("runs", []) if resume else []
    result["runs"] = prev + [{"command": command, "seconds": time.time() - t_start}]
    result["seconds"] = sum(r["seconds"] for r in result["runs"])   # all invocations together
    result["complete"] = all(i["status"] != "pending" for i in info.values())
    _write_json(out / "table.json", result)
    (out / "table.md").write_text(markdown_table(result) + "\n")
    plot_metrics(result, out / "plots" / "metrics.png")
    plot_training(result, out, out / "plots" / "training_curves.png")
    return result


# ----------------------------------------------------------------------------- outputs

def plot_metrics(result: dict, png_path) -> Path:
    """Bars of every metric per row with 95% interval whiskers; the ground truth dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n, m in result["rows"].items() if n != "ground truth" and m]
    gt = result["rows"]["ground truth"]
    cols = [c for c in COLUMNS if any(c[1] in result["rows"][n] for n in names)]
    ncol = 4
    nrow = max(1, -(-len(cols) // ncol))
    fig, axes = plt.subplots(nrow, ncol,
                             figsize=(4.2 * ncol, 0.35 * len(names) * nrow + 2.2 * nrow),
                             squeeze=False)
    y = np.arange(len(names))
    for ax, (group, key, label, d) in zip(axes.ravel(), cols):
        m = [result["rows"][n].get(key, {}).get("mean", np.nan) for n in names]
        e = [result["rows"][n].get(key, {}).get("ci95", 0.0) for n in names]
        ax.barh(y, m, xerr=e, color="#4c72b0", ecolor="black", capsize=2)
        if key in gt:
            ax.axvline(gt[key]["mean"], color="#c44e52", ls="--", lw=1, label="ground truth")
            ax.legend(fontsize=7, loc="lower right")
        ax.set_yticks(y)
        ax.set_yticklabels(names, fontsize=7)
        ax.invert_yaxis()
        ax.set_title(f"{group}: {label} {ARROW[d]}", fontsize=9)
        ax.tick_params(axis="x", labelsize=7)
    for ax in axes.ravel()[len(cols):]:
        ax.axis("off")
    fig.tight_layout()
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=90)
    plt.close(fig)
    return png_path


def plot_training(result: dict, out: Path, png_path) -> Path:
    """Training loss and validation sample error of every trained model (one line per model,
    labelled with the rows that use it), from the run folders' metrics.jsonl."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    users: dict[str, list[str]] = {}
    for name, i in result["info"].items():
        if i["status"] == "done":
            users.setdefault(i["model_dir"], []).append(name)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    panels = [("train", "simple", "training L_simple (normalised MSE)"),
              ("train", "loss", "training loss (total)"),
              ("val", "sample_mpjpe_mm", "validation: sampled window MPJPE (mm)")]
    for mdir, names in users.items():
        path = out / mdir / "metrics.jsonl"
        if not path.exists():
            continue
        recs = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
        for ax, (split, key, _) in zip(axes, panels):
            pts = {r["step"]: r[key] for r in recs if r.get("split") == split and key in r}
            if pts:
                steps = sorted(pts)
                ax.plot(steps, [pts[s] for s in steps], marker="." if len(steps) < 30 else None,
                        label=", ".join(names)[:40])
    for ax, (_, key, title) in zip(axes, panels):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("iteration")
        if key != "sample_mpjpe_mm":
            ax.set_yscale("log")
        if ax.lines:
            ax.legend(fontsize=6)
    fig.tight_layout()
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=90)
    plt.close(fig)
    return png_path


def cmd_eval_table(args) -> int:
    spec = load_table(args.config, iterations=args.iterations)
    if args.optional:
        spec = dataclasses.replace(spec, optional=True)
    if args.set:
        spec = dataclasses.replace(spec, set=(*spec.set, *args.set))
    out = Path(args.out or spec.out_dir)
    command = " ".join(["humanx eval table --config", shlex.quote(str(args.config)),
                        "--out", shlex.quote(str(out))]
                       + (["--resume"] if args.resume else [])
                       + ([f"--iterations {args.iterations}"] if args.iterations else [])
                       + [f"--set {shlex.quote(x)}" for x in args.set]
                       + (["--optional"] if args.optional else []))
    result = run_table(spec, out, resume=args.resume, progress=not args.quiet, command=command,
                       max_seconds=args.max_seconds)
    print(markdown_table(result))
    print(f"table {spec.name}: {len(result['info'])} rows in {result['seconds']:.0f} s on "
          f"{result['config']['device']} (this run; training so far {result['train_seconds']:.0f}"
          f" s, evaluation {result['eval_seconds']:.0f} s); wrote {out}/table.md, table.json, "
          "plots/")
    if not result["complete"]:
        pending = [n for n, i in result["info"].items() if i["status"] == "pending"]
        print(f"incomplete (--max-seconds): {len(pending)} row(s) pending ({', '.join(pending)});"
              " rerun with --resume to continue")
    if args.report:
        from eval.report import write_report

        path = write_report(out, args.report)
        print(f"report: {path}")
    return 0

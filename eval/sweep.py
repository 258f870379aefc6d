"""``humanx eval``: a whole test split through the planner, many interactions at once, with the
paper's metrics (kinematic planner output; the physics rows come with the tracker).

All test interactions are cropped to one length and planned together: each planner window is one
jit-compiled batched call (``Planner.sample_window``), so the sweep is a handful of large calls
per seed on any device. Every metric is computed for ``seeds`` planner seeds and reported as the
mean with a 95% interval, next to a ground-truth row.

The pieces (:func:`load_test_split`, :func:`sweep_model`, :func:`sweep_ground_truth`) are shared
with ``humanx eval table`` (``eval/table.py``), which runs the baselines of
``humanx_jax/baselines.py`` and the ablations through the same code.
"""

from __future__ import annotations

import json
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax import skeleton as S
from humanx_jax.config import DEFAULT_REPLAN_EVERY


def window_fn(model):
    """The model's jit-compiled ``sample_window`` (cached on the model, so every call with the
    same batch size reuses one compile). Works for the planner and the baselines."""
    fn = getattr(model, "sample_window_jit", None)
    return fn if fn is not None else jax.jit(model.sample_window)


def warmup_poses(actors, distance: float = S.WARMUP_DISTANCE) -> np.ndarray:
    """The waiting reactor pose of each interaction (``skeleton.warmup_pose`` of its first
    actor frame, ``distance`` m in front of it). actors: (B, T, 22, 3) -> (B, 22, 3)."""
    return np.stack([np.asarray(S.warmup_pose(a[0], distance=distance))
                     for a in actors]).astype(np.float32)


def batched_react(planner, params, stats, actors, text, has_text, seed: int, warmup=None):
    """Algorithm 1 for a batch of equally long actor sequences.

    planner: any window model with ``h``, ``k`` and ``sample_window`` (the planner or a baseline
    of ``humanx_jax.baselines``); actors: (B, T, 22, 3) world joints; text: (B, E); has_text: (B,);
    warmup: optional (B, 22, 3) :func:`warmup_poses` of ``actors`` (computed when None, at the
    model's ``skeleton.warmup_distance``).
    Returns (reactor (B, T, 22, 3), seconds per planner window call).
    """
    h, k = planner.h, planner.k
    B, T = actors.shape[:2]
    fn = window_fn(planner)
    reactor = np.zeros_like(actors)
    if warmup is None:
        warmup = warmup_poses(actors, S.warmup_distance(planner.cfg))
    reactor[:, :h] = warmup[:, None]
    times = []
    for i, n in enumerate(range(h, T, k)):
        rng = jax.random.fold_in(jax.random.PRNGKey(seed), i)
        t0 = time.perf_counter()
        out = fn(params, stats, jnp.asarray(reactor[:, n - h:n]), jnp.asarray(actors[:, n - h:n]),
                 jnp.asarray(text), jnp.asarray(has_text), rng)
        r = np.asarray(out["reactor"])
        times.append(time.perf_counter() - t0)
        take = min(k, T - n)
        reactor[:, n:n + take] = r[:, :take]
    return reactor, float(np.median(times[1:] if len(times) > 1 else times))


@partial(jax.jit, static_argnames="iv_every")
def body_metrics(reactor, actor, gt_feats, gt_mean, gt_std, iv_every: int):
    """The physics and interaction metrics of a batch, in one jit-compiled call.

    reactor, actor: (N, T, 22, 3); gt_feats: (M, 100) ground-truth cross-distance features and
    their statistics gt_mean, gt_std (100,) (:func:`cross_distance_reference`); iv_every: the
    interpenetration volume is computed on every ``iv_every``-th frame (static). Returns a dict of
    scalars: penetration_mm, floating_mm, skating_mm (means over interactions), iv_cm3 (the
    maximum over frames, averaged over interactions), fid_cd, div_cd.
    """
    from eval import metrics as M

    iv = M.interpenetration_volume(reactor[:, ::iv_every], actor[:, ::iv_every])
    cd = M.cross_distance_features(reactor, actor)
    return {"penetration_mm": M.penetration(reactor).mean(),
            "floating_mm": M.floating(reactor).mean(), "skating_mm": M.skating(reactor).mean(),
            "iv_cm3": jnp.max(iv, axis=-1).mean(),
            "fid_cd": M.fid_cd(cd, gt_feats), "div_cd": M.div_cd(cd, (gt_mean, gt_std))}


def _metrics(ev, reactor, gt_reactor, actor, texts, gt_cd_stats, iv_every: int, seed: int):
    from eval.evaluator import reaction_quality

    q = reaction_quality(ev, reactor, gt_reactor, actor, texts, seed=seed)
    out = {"fid": q["fid"], "mm_dist": q["mm_dist"]}
    if q.get("diversity") is not None:
        out["diversity"] = q["diversity"]
    if "r_precision" in q:
        out.update({f"r_precision_top{i + 1}": v for i, v in enumerate(q["r_precision"])})
    mean, std = gt_cd_stats["stats"]
    body = body_metrics(jnp.asarray(reactor), jnp.asarray(actor), gt_cd_stats["feats"], mean, std,
                        iv_every)
    out.update({k: float(v) for k, v in body.items()})
    return out


def load_model(directory, contact_guidance: float | dict | None = None):
    """(model, params, stats, meta) from a planner or baseline checkpoint folder (by its
    metadata's ``kind``); ``contact_guidance``: see ``planner.checkpoint.load_planner`` (planners
    only)."""
    from humanx_jax import checkpoint as ckpt

    kind = ckpt.read_meta(directory).get("kind")
    if kind == "planner":
        from humanx_jax.planner.checkpoint import load_planner

        return load_planner(directory, contact_guidance=contact_guidance)
    if contact_guidance:
        raise ValueError(f"{directory}: contact guidance is for planner checkpoints, not {kind}")
    from humanx_jax.baselines import KINDS

    if kind in KINDS:
        from humanx_jax.baselines import load_baseline

        return load_baseline(directory)
    raise ckpt.CheckpointError(f"{directory}: not a planner or baseline checkpoint (kind={kind})")


def load_test_split(n_clips: int = 2400, data_seed: int = 0, frames: int = 120,
                    max_clips=None) -> dict:
    """The built-in set's test split cropped to ``frames``: dict(actor (N, T, 22, 3), reactor
    (N, T, 22, 3) the ground truth, texts (N strings, "" for none), names)."""
    from humanx_jax.data import synth

    clips = [c for c in synth.generate_dataset(n_clips, data_seed, splits=("test",))
             if c.num_frames >= frames]
    if max_clips:
        clips = clips[:max_clips]
    if not clips:
        raise ValueError(f"no test clip of at least {frames} frames in {n_clips} built-in clips")
    actor = np.stack([c.actor.joints[:frames] for c in clips])
    return {"actor": actor, "reactor": np.stack([c.reactor.joints[:frames] for c in clips]),
            "texts": [c.text[0] if c.text else "" for c in clips],
            "names": [c.name for c in clips]}


def cross_distance_reference(gt, actor) -> dict:
    """Ground-truth cross-distance features and their statistics (for FID_cd / Div_cd).
    gt, actor: (N, T, 22, 3)."""
    from eval import metrics as M

    feats = M.cross_distance_features(gt, actor)
    return {"feats": feats, "stats": M.feature_stats(feats)}


def summarise(rows: list[dict]) -> dict:
    """Per-seed metric dicts -> {metric: {"mean", "ci95"}} (Student-t 95% half-width)."""
    from eval import metrics as M

    out = {}
    for key in rows[0]:
        mean, half = M.mean_and_interval(jnp.asarray([r[key] for r in rows]))
        out[key] = {"mean": float(mean), "ci95": float(half)}
    return out


def sweep_model(model, params, stats, test: dict, text, has_text, ev, seeds: int,
                iv_every: int, gt_cd: dict, react_fn=None, progress: bool = True,
                desc: str = "eval seeds", keep: int = 0, latency_repeats: int = 20,
                keep_reactors: bool = False) -> dict:
    """Every metric of one model over ``seeds`` planner seeds.

    test: :func:`load_test_split`'s dict; text: (N, E) embeddings; has_text: (N,) 1/0 (all 0: the
    unconstrained setting); ev: the Evaluator; gt_cd: :func:`cross_distance_reference`.
    react_fn: optional ``seed -> (reactor (N, T, 22, 3), seconds per window[, extra metrics
    dict])`` replacing the kinematic ``batched_react`` (physics rows). ``keep``: how many
    interactions of seed 0 to return (for videos); latency_repeats: timed batch-1 windows
    (the median is reported); keep_reactors: also return every seed's reactor (for the robot
    rows, ``eval/robot.py``). Returns dict(metrics {key: {"mean", "ci95"}}
    including the window latency at batch 1 and at batch N (ms), per_seed list, samples (keep,
    T, 22, 3), reactors (one (N, T, 22, 3) per seed, or None)).
    """
    from tqdm.auto import tqdm

    actor, gt, texts = test["actor"], test["reactor"], test["texts"]
    if react_fn is None:
        warm = warmup_poses(actor, S.warmup_distance(model.cfg))

        def react_fn(s):
            return batched_react(model, params, stats, actor, text, has_text, seed=s, warmup=warm)

    per_seed, lat, samples, kept = [], [], None, []
    for s in tqdm(range(seeds), desc=desc, disable=not progress):
        reactor, sec, *extra = react_fn(s)
        if not np.isfinite(reactor).all():
            raise ValueError(f"{desc}: seed {s} produced non-finite reactor joints")
        if s == 0:
            samples = reactor[:keep].copy()
        if keep_reactors:
            kept.append(reactor)
        lat.append(sec)
        per_seed.append({**_metrics(ev, reactor, gt, actor, texts, gt_cd, iv_every, s),
                         **(extra[0] if extra else {})})
    metrics = summarise(per_seed)
    single = _latency_batch1(model, params, stats, actor, text, has_text, latency_repeats)
    metrics["window_latency_ms_batch1"] = {"mean": single * 1000, "ci95": 0.0}
    metrics[f"window_latency_ms_batch{len(actor)}"] = {"mean": float(np.median(lat)) * 1000,
                                                        "ci95": 0.0}
    return {"metrics": metrics, "per_seed": per_seed, "samples": samples,
            "reactors": kept if keep_reactors else None}


def sweep_ground_truth(test: dict, ev, seeds: int, iv_every: int, gt_cd: dict) -> dict:
    """The ground-truth row (the test reactors scored against themselves), per seed like a
    model (only Diversity's random pairs change with the seed)."""
    gt, actor, texts = test["reactor"], test["actor"], test["texts"]
    return summarise([_metrics(ev, gt, gt, actor, texts, gt_cd, iv_every, s) for s in range(seeds)])


# ----------------------------------------------------------------------------- text


class CachedTexts:
    """Frozen-encoder embeddings of a fixed set of prompts, read from the project's text cache.

    ``encode(texts)`` (N strings -> (N, E)) is what ``eval.evaluator.Evaluator`` asks of a text
    encoder; ``embed(prompt)`` is the zero vector for "" (no prompt), as ``TextEncoder.embed``.
    """

    def __init__(self, table: dict[str, np.ndarray], dim: int):
        self.table, self.dim = table, int(dim)

    def encode(self, texts) -> np.ndarray:
        missing = [t for t in texts if t not in self.table]
        if missing:
            raise ValueError(f"no cached embedding for prompt {missing[0]!r}")
        return np.stack([self.table[t] for t in texts]).astype(np.float32)

    def embed(self, prompt) -> np.ndarray:
        if not prompt or not prompt.strip():
            return np.zeros(self.dim, np.float32)
        return self.encode([prompt])[0]


def cached_texts(texts, encoder: str, max_length: int, cache) -> CachedTexts:
    """Embeddings of ``texts`` via the cache file ``cache`` (the npz ``train.planner.embed_texts``
    reads and writes). Prompts missing from it are encoded (this needs the encoder) and the file
    is rewritten with the union, so nothing another command cached is lost."""
    want = sorted(set(texts))
    have: dict[str, np.ndarray] = {}
    cache = Path(cache)
    if cache.exists():
        with np.load(cache, allow_pickle=False) as f:
            if str(f["encoder"]) == encoder and int(f["max_length"]) == max_length:
                have = {str(t): e for t, e in zip(f["texts"], np.asarray(f["embeddings"]))}
    missing = [t for t in want if t not in have]
    if missing:
        from humanx_jax.text import TextEncoder

        enc = TextEncoder.load(encoder, max_length=max_length)
        for t, e in zip(missing, enc.encode(missing)):
            have[t] = np.asarray(e, np.float32)
        from humanx_jax.motion import atomic_write

        names = sorted(have)

        def _write(tmp):
            with open(tmp, "wb") as fh:
                np.savez(fh, texts=np.array(names, dtype=np.str_),
                         embeddings=np.stack([have[t] for t in names]).astype(np.float32),
                         encoder=np.array(encoder), max_length=np.int64(max_length))

        cache.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(cache, _write)
    dim = len(next(iter(have.values()))) if have else 0
    return CachedTexts({t: have[t] for t in want}, dim)


def prompt_texts(planner, texts) -> CachedTexts:
    """The frozen encoder's embeddings of the prompts in ``texts`` (N strings; "" = none) through
    the text cache of the planner's config (``data.cache_dir/text_<encoder>.npz``): the encoder is
    loaded only for prompts missing there, so a machine without the encoder package (a GPU
    image) runs the sweep from a cache made elsewhere."""
    c = planner.cfg
    cache = Path(c.data.cache_dir) / f"text_{Path(c.text.encoder).name}.npz"
    prompts = [t for t in texts if t and t.strip()]
    return cached_texts(prompts, c.text.encoder, c.text.max_length, cache)


def prompt_embeddings(planner, texts, cached: CachedTexts | None = None) -> np.ndarray:
    """(N, E) embeddings of the test prompts (zeros where a clip has none), via
    :func:`prompt_texts` (or ``cached``, its result when the caller already has it).
    texts: N strings."""
    if not any(t and t.strip() for t in texts):
        return np.zeros((len(texts), planner.cfg.denoiser.text_dim), np.float32)
    enc = cached if cached is not None else prompt_texts(planner, texts)
    return np.stack([enc.embed(t) for t in texts]).astype(np.float32)


def load_evaluator(directory, encoder: str, max_length: int, texts: CachedTexts | None = None):
    """``Evaluator.load(directory)``; when its text side is the frozen encoder ``encoder`` at
    TextEncoder's default 64 tokens (``max_length``), it gets the cached embeddings ``texts``
    (:func:`prompt_texts`, covering every sentence it will be asked for) as its text encoder
    instead of loading the encoder again."""
    from eval.evaluator import Evaluator
    from humanx_jax import checkpoint as ckpt

    same = ckpt.read_meta(directory).get("config", {}).get("text_model") == encoder and \
        max_length == 64
    return Evaluator.load(directory, text_encoder=texts if same and texts is not None else None)


def run_sweep(checkpoint=None, evaluator=None, n_clips: int = 2400, data_seed: int = 0,
              frames: int = 120, seeds: int = 20, iv_every: int = 10, max_clips=None,
              progress: bool = True, physics=None, tracker=None,
              replan_every: int = DEFAULT_REPLAN_EVERY, robot: str | None = None,
              robot_tracker=None, robot_compiler_options=None,
              contact_guidance: float | dict | None = None, on_row=None) -> dict:
    """Evaluate a planner (or baseline) checkpoint on the built-in test split, kinematically and,
    with ``physics`` (None: when a tracker checkpoint is available), also through the tracker and
    MJX (:func:`physics_react_fn`). With ``robot="h1"`` the kinematic row's reactions are also
    put on the Unitree H1 (``eval/robot.py``: the rows ``robot.GT_ROW``, ``robot.ROW`` and, with
    an H1 tracking policy ``robot_tracker``, ``robot.PHYSICS_ROW``; its rollout compiled with
    ``robot_compiler_options``); ``contact_guidance``: None keeps the checkpoint's
    (``planner.contact``), a number sets its step, a dict its fields (as in
    ``planner.checkpoint.load_planner``). Returns {"rows", "config", "seconds", "complete":
    True}; "config" holds the seconds of each row too. ``on_row(partial)``, when given, is called
    with the same dict (``"complete": False``, the rows so far) after each row, so that a sweep
    stopped by a time limit keeps the rows it finished (``humanx eval --json`` writes it)."""
    from humanx_jax.checkpoint import DEFAULT_EVALUATOR, default_planner_path, use_physics

    if seeds < 2:
        raise ValueError(f"--seeds {seeds}: the 95% interval needs at least 2 seeds")
    t_start = time.time()
    physics, tracker = use_physics(physics, tracker)   # a missing tracker fails before any work
    robot_trk = _robot_setup(robot, robot_tracker)     # so do a missing model or H1 policy
    planner, params, stats, meta = load_model(checkpoint or default_planner_path(),
                                              contact_guidance)
    test = load_test_split(n_clips, data_seed, frames, max_clips)
    # the text cache is read once: for the planner's condition and, when every clip has a
    # sentence, as the evaluator's text encoder too (it scores the same sentences)
    enc = prompt_texts(planner, test["texts"]) if any(t.strip() for t in test["texts"]) else None
    text = prompt_embeddings(planner, test["texts"], enc)
    cached = enc if all(t.strip() for t in test["texts"]) else None
    ev = load_evaluator(evaluator or DEFAULT_EVALUATOR, planner.cfg.text.encoder,
                        planner.cfg.text.max_length, cached)
    has = np.array([1.0 if t else 0.0 for t in test["texts"]], np.float32)
    gt_cd = cross_distance_reference(test["reactor"], test["actor"])
    name = "ours" if meta.get("kind") == "planner" else str(meta.get("kind"))
    rows = {"ground truth": sweep_ground_truth(test, ev, seeds, iv_every, gt_cd)}
    seconds = {}

    def result(complete: bool) -> dict:
        return {"rows": rows,
                "config": {"clips": len(test["actor"]), "frames": frames, "seeds": seeds,
                           "n_clips": n_clips, "data_seed": data_seed, "iv_every": iv_every,
                           "device": jax.devices()[0].device_kind,
                           "planner": str(checkpoint or default_planner_path()),
                           "contact_guidance": planner.cfg.diffusion.contact_guidance,
                           "contact_root": planner.cfg.diffusion.contact_root,
                           "physics": bool(physics), "replan_every": replan_every,
                           "tracker": str(tracker) if physics else None,
                           "robot": robot, "robot_tracker": str(robot_tracker) if robot_trk
                           else None, "row_seconds": dict(seconds)},
                "seconds": time.time() - t_start, "complete": complete}

    def row_done():
        if on_row is not None:
            on_row(result(False))

    row_done()
    t0 = time.time()
    kin = sweep_model(planner, params, stats, test, text, has, ev, seeds, iv_every, gt_cd,
                      progress=progress, desc="kinematic seeds", keep_reactors=bool(robot))
    rows[f"{name} (kinematic)"] = kin["metrics"]
    seconds["kinematic"] = time.time() - t0
    row_done()
    if physics:
        t0 = time.time()
        react = physics_react_fn(planner, params, stats, test["actor"], text, has, tracker,
                                 replan_every)
        rows[f"{name} (physics)"] = sweep_model(planner, params, stats, test, text, has, ev, seeds,
                                                iv_every, gt_cd, react_fn=react, progress=progress,
                                                desc="physics seeds")["metrics"]
        seconds["physics"] = time.time() - t0
        row_done()
    if robot:
        t0 = time.time()
        rows.update(robot_rows(kin["reactors"], test, iv_every, robot_trk,
                               kin["metrics"]["window_latency_ms_batch1"], progress,
                               robot_compiler_options))
        seconds["robot"] = time.time() - t0
    return result(True)


def _robot_setup(robot: str | None, robot_tracker=None):
    """Check the robot rows can run before any work: a known robot, its model, the H1 policy
    (``--robot-tracker``) loaded (None without one). ValueError for a policy without a robot."""
    if not robot:
        if robot_tracker:
            raise ValueError("--robot-tracker is the H1's tracking policy: use it with --robot h1")
        return None
    from humanx_jax import robot as RB

    RB.check_robot(robot)
    RB.check_model()
    path = RB.robot_tracker_path(robot_tracker)      # a folder, "shipped" or None
    return RB.load_robot_tracker(path) if path else None


def robot_rows(reactors: list, test: dict, iv_every: int, tracker=None, window_latency=None,
               progress: bool = True, compiler_options=None) -> dict:
    """The robot rows (``eval/robot.py``) of a planner's reactions, {row: {metric: {"mean",
    "ci95"}}}: the ground truth retargeted (``robot.GT_ROW``), the reactions retargeted
    (``robot.ROW``) and, with an H1 ``tracker``, simulated (``robot.PHYSICS_ROW``).
    reactors: one (N, T, 22, 3) per seed; window_latency: the planner's window latency row entry
    (the same plans), copied into the reaction rows."""
    from eval import robot as ER

    ref = ER.robot_reference(test, iv_every)
    per_seed = ER.sweep_robot(reactors, test, ref, iv_every, tracker,
                              compiler_options=compiler_options, progress=progress)
    rows = {ER.GT_ROW: ref.row, **{n: summarise(v) for n, v in per_seed.items()}}
    rows[ER.ROW]["robot_ms_per_frame_batch1"] = {
        "mean": 1000 * ER.retarget_latency(reactors[0][0], test["actor"][0]), "ci95": 0.0}
    if window_latency is not None:
        for n in per_seed:
            rows[n]["window_latency_ms_batch1"] = dict(window_latency)
    return rows


def physics_unavailable(tracker=None, hint: str = "or pass --tracker") -> str | None:
    """Why the physics sweep cannot run here (None: it can): the tracker checkpoint ``tracker``
    (default: the shipped one) is missing, or the physics stack does not import."""
    from humanx_jax.checkpoint import default_tracker_path

    path = Path(tracker) if tracker else default_tracker_path()
    if not path.exists():
        return (f"needs a tracker checkpoint at {path} (train one with `humanx train tracker`, "
                f"{hint})")
    try:
        from humanx_jax import interaction  # noqa: F401
    except Exception as e:  # noqa: BLE001 - reported as the reason
        return f"humanx_jax.interaction does not import here ({type(e).__name__}: {e})"
    return None


def physics_react_fn(model, params, stats, actor, text, has_text, tracker=None,
                     replan_every: int = DEFAULT_REPLAN_EVERY):
    """``seed -> (reactor (N, T, 22, 3), seconds per planner window, {"resets": mean physics
    resets (falls, NaN states) per interaction})`` through the physics tracker:
    ``InteractionSystem.rollout`` (planner every ``replan_every`` frames, tracker policy,
    MJX) over all N test interactions at once, compiled once. actor: (N, T, 22, 3); text: (N, E);
    has_text: (N,); tracker: a tracker checkpoint folder (default: the shipped one). The seconds
    are the whole rollout's (planner + tracker + physics for every frame) divided by the number
    of plans."""
    from humanx_jax.interaction import InteractionSystem, tracker_physics
    from humanx_jax.checkpoint import default_tracker_path
    from humanx_jax.policy import load_tracker

    trk = load_tracker(Path(tracker) if tracker else default_tracker_path())
    system = InteractionSystem(model, tracker_physics(trk), replan_every=replan_every,
                               use_physics=True)
    p = system.params(params, stats, trk.params)
    frames = actor.shape[1]
    windows = max(1, len([n for n in range(frames) if system.is_replan_frame(n)]))
    args = (p, jnp.asarray(actor, jnp.float32), jnp.asarray(text, jnp.float32),
            jnp.asarray(has_text, jnp.float32))
    # compiled ahead of time, so the seconds per window below exclude the compile
    rollout = system.rollout_jit.lower(*args, jax.random.PRNGKey(0)).compile()

    def react(seed):
        t0 = time.perf_counter()
        out = rollout(*args, jax.random.PRNGKey(seed))
        reactor = np.asarray(jax.block_until_ready(out["reactor"]))
        resets = float(np.mean(np.asarray(out["total_events"])))
        return reactor, (time.perf_counter() - t0) / windows, {"resets": resets}

    return react


def _latency_batch1(planner, params, stats, actor, text, has, repeats: int = 20):
    fn = window_fn(planner)
    h = planner.h
    args = (params, stats, jnp.asarray(actor[:1, :h]) + jnp.array([1.0, 0.0, 0.0]),
            jnp.asarray(actor[:1, :h]), jnp.asarray(text[:1]), jnp.asarray(has[:1]))
    jax.block_until_ready(fn(*args, jax.random.PRNGKey(0)))
    ts = []
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args, jax.random.PRNGKey(i)))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def markdown_table(result: dict) -> str:
    """``humanx eval``'s table: one row per method, the results table's columns
    (``eval.results.COLUMNS``), mean ± 95% half-width."""
    from eval.results import ARROW, COLUMNS, ROBOT_COLUMNS

    robot = [c for c in ROBOT_COLUMNS if any(c[1] in r for r in result["rows"].values())]
    cols = COLUMNS + robot
    head = "| method | " + " | ".join(f"{g}: {lab} {ARROW[d]}" for g, _, lab, d in cols) + " |"
    lines = [head, "|" + " --- |" * (len(cols) + 1)]
    for name, row in result["rows"].items():
        cells = []
        for _, k, _, _ in cols:
            v = row.get(k)
            cells.append("-" if v is None else f"{v['mean']:.3g} ± {v['ci95']:.2g}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if robot:
        from eval.robot import NOTES

        lines += ["", NOTES]
    return "\n".join(lines)


def cmd_eval(args):
    from humanx_jax.motion import atomic_write
    from humanx_jax.config import contact_setting

    def write_json(res):
        atomic_write(args.json, lambda tmp: Path(tmp).write_text(json.dumps(res, indent=1)))

    result = run_sweep(args.checkpoint, args.evaluator, args.n_clips, args.data_seed,
                       args.frames, args.seeds, args.iv_every, args.max_clips,
                       physics=args.physics, tracker=args.tracker,
                       replan_every=args.replan_every,
                       robot=None if getattr(args, "robot", "human") == "human" else args.robot,
                       robot_tracker=getattr(args, "robot_tracker", None),
                       contact_guidance=contact_setting(args),
                       on_row=write_json if args.json else None)
    table = markdown_table(result)
    print(table)
    print(json.dumps(result["config"]), f"({result['seconds']:.0f} s)")
    if args.json:
        write_json(result)
    if args.report:
        out = Path(args.report)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.md").write_text(
            f"# Evaluation on the built-in test split\n\n{table}\n\n```\n"
            f"{json.dumps(result['config'], indent=1)}\n```\n")
    return 0

"""``humanx train tracker``: Brax PPO training of the physics tracker, in resumable chunks.

The policy is trained with ``brax.training.agents.ppo.train`` (after ``brax_compat.apply()``) on
:class:`envs.tracking.TrackingEnv` over a motion library of the built-in set's reactor clips (with
their actors) and the real CMU captures not held out (``tracker.cmu_holdout``). Brax's evaluator
runs, at every epoch, on a held-out library (the held-out CMU trials and the built-in set's val
clips, ``eval_mode``: the 0.5 m mean-joint rule) and gives the success curve.

Run folder ``OUT`` (default ``tracker.out_dir``):

- ``checkpoints/<env_steps>/``: Orbax, one per epoch (newest 3 kept): the tracker parameters
  (Brax's ``(normalizer, policy, value)``) in :func:`humanx_jax.policy.save_tracker`'s layout, so
  a checkpoint is directly a tracker (``humanx react --tracker OUT/checkpoints``), and ``meta``
  with the config, the env settings, ``env_steps``, wall time and the measured steps/s.
- ``metrics.jsonl``: one line per epoch (env steps, wall time, sps, reward, success, MPJPE, ...).
- ``curves.png``: reward and held-out success against env steps.

Chunks: ``--max-seconds S`` stops after the epoch that would overrun S (a checkpoint is written
after every epoch, so a kill loses at most one epoch); ``--resume`` continues from the newest
checkpoint until ``tracker.total_steps`` and first drops the ``metrics.jsonl`` rows logged past
that checkpoint (by a chunk killed mid-epoch), so no step appears twice except the resumed
chunk's step-0 evaluation of the restored policy. Each command compiles once.

Resume restores the policy and value parameters, the observation normaliser, the step count
and Adam's state (moments and step count): ``optimizer/<env_steps>/`` holds the newest epoch's
PPO optimiser state (one step kept; Orbax; about twice the size of the networks), written before
that epoch's tracker checkpoint. Brax's ``ppo.train`` neither takes nor returns it;
:func:`train.brax_compat.ppo_optimizer_state` carries it in and out. When the newest checkpoint
has no matching optimiser state (a run from before it was saved, a kill between the two writes,
or another optimiser/network) the run says so and Adam starts from zero moments -- one small kink
in the curves, as before.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from humanx_jax import checkpoint as ckpt
from humanx_jax import policy as P
from humanx_jax.config import Config, TrackerConfig, load_config, to_dict


class _StopChunk(Exception):
    """Raised from the progress callback to end a time-limited chunk after a checkpoint."""


# ----------------------------------------------------------------------------- data
def build_libraries(cfg: Config, scale: float = 1.0):
    """(train_lib, heldout_lib, info) motion libraries for the tracker (see module docstring;
    ``tracker.robot=h1``: retargeted RobotMotionLibs from ``train.h1_tracker``)."""
    if cfg.tracker.robot == "h1":
        from train import h1_tracker

        return h1_tracker.build_libraries(cfg)
    from envs import motion_lib as ML
    from humanx_jax.data import synth

    tc = cfg.tracker
    clips = synth.generate_dataset(tc.synthetic_clips, cfg.data.synthetic_seed,
                                   cfg.data.synthetic_version, splits=("train", "val"))
    syn_train = [c for c in clips if synth.split_of(c) == "train"]
    syn_val = [c for c in clips if synth.split_of(c) == "val"]
    train = [ML.from_interactions(syn_train, scale)]
    held = [ML.from_interactions(syn_val, scale)] if syn_val else []
    cmu = cmu_libraries(tc.cmu_dir, tuple(tc.cmu_holdout), scale, Path(cfg.data.cache_dir))
    train += [cmu[0]] if cmu[0] is not None else []
    held += [cmu[1]] if cmu[1] is not None else []
    if not held:
        raise ValueError("no held-out clips for the tracker's evaluation "
                         "(raise tracker.synthetic_clips)")
    names = lambda lb: list(lb.names) if lb is not None else []  # noqa: E731
    info = dict(synthetic_train=len(syn_train), synthetic_val=len(syn_val),
                cmu_train=names(cmu[0]), cmu_heldout=names(cmu[1]))
    return ML.concatenate(train), ML.concatenate(held), info


def cmu_libraries(cmu_dir: str, holdout: tuple[str, ...], scale: float, cache_dir: Path | None):
    """(train_lib | None, heldout_lib | None) of the CMU captures.

    ``cmu_dir`` is a folder of BVH files or a prebuilt library folder (``train.npz``,
    ``heldout.npz``, ``key.json``: what this function caches). Building from BVH runs inverse
    kinematics (minutes for ~7k frames on a small CPU), so the result is cached in
    ``cache_dir/tracker_cmu_<key>/``; the key covers the file names and sizes, the held-out names
    and the scale. A prebuilt folder travels without the captures (e.g. to a GPU machine).
    """
    from envs import motion_lib as ML

    root = Path(cmu_dir) if cmu_dir else None
    if root is None or not root.is_dir():
        return None, None
    want = {"holdout": sorted(holdout), "scale": float(scale), "version": ML.LIB_VERSION}
    if (root / "key.json").exists():
        got = json.loads((root / "key.json").read_text())
        if {k: got.get(k) for k in want} != want:
            raise ValueError(f"{root}: library built for {got}, config wants {want}")
        return _load_pair(root)
    files = sorted(root.glob("*.bvh"))
    if not files:
        return None, None
    cached = cache_dir / f"tracker_cmu_{_cache_key(files, want)}" if cache_dir else None
    if cached is not None and (cached / "key.json").exists():
        return _load_pair(cached)
    from humanx_jax.data.loaders import load_bvh_split

    cmu_train, cmu_held = load_bvh_split(cmu_dir, holdout)
    libs = tuple(ML.from_motions(ms, scale) if ms else None for ms in (cmu_train, cmu_held))
    if cached is not None and all(lb is not None for lb in libs):
        for lb, part in zip(libs, ("train", "heldout")):
            ML.save_lib(lb, cached / f"{part}.npz")
        (cached / "key.json").write_text(json.dumps(dict(want, source=str(root), files=len(files))))
    return libs


def _cache_key(files, want: dict) -> str:
    import hashlib

    key = "|".join(f"{f.name}:{f.stat().st_size}" for f in files)
    return hashlib.sha1(f"{key}|{want}|v1".encode()).hexdigest()[:12]


def _load_pair(folder: Path):
    from envs import motion_lib as ML

    return tuple(ML.load_lib(folder / f"{part}.npz") for part in ("train", "heldout"))


def env_config(cfg: Config, **over):
    """envs.tracking.EnvConfig from ``tracker.env`` (plus keyword overrides)."""
    from envs.tracking import EnvConfig

    known = {f.name for f in dataclasses.fields(EnvConfig)}
    bad = sorted(set(cfg.tracker.env) - known)
    if bad:
        raise ValueError(f"tracker.env: unknown keys {bad} (known: {sorted(known)})")
    return EnvConfig(**{**cfg.tracker.env, **over})


def env_kind(tc: TrackerConfig):
    """(env class, observation size, action size) of ``tracker.robot``."""
    if tc.robot == "h1":
        from train import h1_tracker

        return h1_tracker.env_kind()
    if tc.robot != "smpl":
        raise ValueError(f"tracker.robot {tc.robot!r} is not one of ['smpl', 'h1']")
    from envs import humanoid as H
    from envs.tracking import OBS_SIZE, TrackingEnv

    return TrackingEnv, OBS_SIZE, H.NUM_ACTUATORS


# ----------------------------------------------------------------------------- PPO settings
def ppo_kwargs(tc: TrackerConfig, episode_length: int) -> dict:
    """The keyword arguments of ``brax.training.agents.ppo.train`` fixed by the config."""
    if (tc.batch_size * tc.num_minibatches) % tc.num_envs:
        raise ValueError(f"tracker: batch_size*num_minibatches "
                         f"({tc.batch_size}*{tc.num_minibatches})"
                         f" must be a multiple of num_envs ({tc.num_envs})")
    schedules = {"constant": None, "adaptive_kl": "ADAPTIVE_KL"}
    if tc.lr_schedule not in schedules:
        raise ValueError(f"tracker.lr_schedule {tc.lr_schedule!r} is not one of "
                         f"{list(schedules)}")
    lo, hi = tc.lr_bounds
    if tc.lr_schedule != "constant" and not 0 < lo <= tc.learning_rate <= hi:
        raise ValueError(f"tracker.lr_bounds {tc.lr_bounds} must hold learning_rate "
                         f"{tc.learning_rate} (0 < low <= learning_rate <= high)")
    adaptive = {} if schedules[tc.lr_schedule] is None else dict(
        learning_rate_schedule=schedules[tc.lr_schedule], desired_kl=tc.desired_kl,
        learning_rate_schedule_min_lr=lo, learning_rate_schedule_max_lr=hi)
    return dict(**adaptive, num_envs=tc.num_envs, episode_length=episode_length,
                unroll_length=tc.unroll_length,
                batch_size=tc.batch_size, num_minibatches=tc.num_minibatches,
                num_updates_per_batch=tc.num_updates_per_batch, learning_rate=tc.learning_rate,
                entropy_cost=tc.entropy_cost, discounting=tc.discounting, gae_lambda=tc.gae_lambda,
                clipping_epsilon=tc.clipping_epsilon, reward_scaling=tc.reward_scaling,
                max_grad_norm=tc.max_grad_norm, normalize_observations=tc.normalize_observations,
                max_devices_per_host=tc.devices or None, deterministic_eval=tc.deterministic_eval,
                num_eval_envs=max(tc.eval_envs, 1), run_evals=tc.eval_envs > 0,
                log_training_metrics=bool(tc.log_training_metrics),
                num_resets_per_eval=int(tc.resets_per_epoch),
                network_factory=P.network_factory(tc.policy_hidden, tc.value_hidden,
                                                  tc.distribution, tc.init_noise_std))


def steps_per_epoch(tc: TrackerConfig) -> int:
    """Env steps per PPO training step (Brax's unit): batch * unroll * minibatches."""
    return tc.batch_size * tc.unroll_length * tc.num_minibatches


def _scalar_metrics(step: int, metrics: dict) -> dict:
    out = {"env_steps": int(step)}
    for k, v in metrics.items():
        if np.ndim(v) == 0:
            out[k] = float(v)
    for part in ("eval", "episode"):
        if f"{part}/fail" in out or f"{part}/episode_fail" in out:
            out[f"{part}/success"] = 1.0 - out.get(f"{part}/episode_fail", out.get(f"{part}/fail"))
    return out


def truncate_metrics(metrics_file: Path, env_steps: int) -> int:
    """Drops the rows of ``metrics_file`` logged past ``env_steps`` (a resumed run's checkpoint:
    a chunk killed mid-epoch logged rows for steps whose training is lost and will be redone, so
    keeping them would repeat those steps in the curves). Returns how many rows were dropped."""
    metrics_file = Path(metrics_file)
    if not metrics_file.exists():
        return 0
    keep, dropped = [], 0
    for line in metrics_file.read_text().splitlines():
        if not line.strip():
            continue
        try:
            past = int(json.loads(line).get("env_steps", 0)) > env_steps
        except (ValueError, AttributeError):
            past = True                      # a line cut short by the kill
        if past:
            dropped += 1
        else:
            keep.append(line)
    if dropped:
        from humanx_jax.motion import atomic_write

        atomic_write(metrics_file, lambda tmp: Path(tmp).write_text(
            "".join(x + "\n" for x in keep)))
    return dropped


def _is_training_episodes(metrics: dict) -> bool:
    """Brax's ``log_training_metrics`` rows (keys ``episode/...``: the training episodes that
    ended since the last row) as opposed to its per-epoch rows (``training/...``, ``eval/...``)."""
    return any(k.startswith("episode/") for k in metrics)


# ----------------------------------------------------------------------------- curves
def plot_curves(metrics_file: Path, out_png: Path) -> None:
    """Reward and held-out success against env steps from ``metrics.jsonl``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(x) for x in metrics_file.read_text().splitlines() if x.strip()]
    held = [r for r in rows if "eval/episode_reward" in r]
    train = [r for r in rows if "episode/length" in r]
    if not held and not train:
        return
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))

    def curve(a, rs, fn, label):
        if rs:
            a.plot(np.array([r["env_steps"] for r in rs]) / 1e6, [fn(r) for r in rs], "o-",
                   ms=3, label=label)

    curve(ax[0], held, lambda r: r["eval/episode_reward"] / max(r.get("eval/avg_episode_length",
                                                                      1.0), 1.0), "held out")
    curve(ax[0], train, lambda r: r.get("episode/sum_reward", np.nan)
          / max(r.get("episode/length", 1.0), 1.0), "training episodes")
    ax[0].set_title("reward per step")
    curve(ax[1], held, lambda r: r.get("eval/success", np.nan), "held out: success (0.5 m rule)")
    curve(ax[1], train, lambda r: r.get("episode/length", np.nan)
          / max(r.get("episode_length_cap", 300.0), 1.0), "training: episode length / cap")
    ax[1].set_ylim(0, 1.02)
    ax[1].set_title("success / episode length")
    curve(ax[2], held, lambda r: r.get("eval/episode_mpjpe_mm_per_step", np.nan), "held out")
    curve(ax[2], train, lambda r: r.get("episode/mpjpe_mm_per_step", np.nan), "training episodes")
    ax[2].set_title("MPJPE (mm)")
    for a in ax:
        a.legend(fontsize=7)
        a.set_xlabel("env steps (millions)")
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- the loop
def train_tracker(cfg: Config, out_dir=None, resume: bool = False, max_seconds: float | None = None,
                  init_from=None, progress: bool = True, libraries=None) -> dict:
    """Run (or continue) PPO training. Returns a summary (env steps, last metrics, paths).

    libraries: optional ``(train_lib, heldout_lib, info)`` (default: :func:`build_libraries`).
    """
    import jax
    from tqdm import tqdm

    from train import brax_compat

    brax_compat.apply()
    from brax.training.agents.ppo import train as ppo

    t_start = time.time()
    tc = cfg.tracker
    TrackingEnv, OBS_SIZE, n_actions = env_kind(tc)
    out = Path(out_dir or tc.out_dir)
    ck = out / "checkpoints"
    done_steps = 0
    restore = opt_start = None
    if ckpt.latest_step(ck) is not None:
        if not resume:
            raise FileExistsError(f"{ck} already holds checkpoints: pass --resume to continue or "
                                  "choose another --out")
        prev = P.load_tracker(ck)
        if prev.meta.get("config", {}).get("tracker", {}).get("policy_hidden") not in (
                None, list(tc.policy_hidden)):
            raise ckpt.CheckpointError(f"{ck}: trained with policy_hidden "
                                       f"{prev.meta['config']['tracker']['policy_hidden']}, config "
                                       f"says {list(tc.policy_hidden)}")
        restore, done_steps = prev.params, int(prev.meta["env_steps"])
        opt_start = _optimizer_state(out / "optimizer", done_steps, progress)
    elif init_from is not None:
        restore = P.load_tracker(init_from).params
    remaining = int(tc.total_steps) - done_steps
    if remaining <= 0:
        print(f"tracker: {done_steps} env steps done, total_steps {tc.total_steps} reached")
        return {"env_steps": done_steps, "out": str(out), "finished": True}

    ecfg = env_config(cfg)
    train_lib, held_lib, info = libraries or build_libraries(cfg, ecfg.scale)
    if progress:
        print(f"tracker: {train_lib.num_clips} training clips ({train_lib.num_frames} frames), "
              f"{held_lib.num_clips} held out; {jax.local_device_count()} device(s); "
              f"libraries ready after {time.time() - t_start:.0f} s", flush=True)
    weights = None
    if tc.clip_weights:
        weights = np.load(tc.clip_weights)
        if weights.shape != (train_lib.num_clips,):
            raise ValueError(f"tracker.clip_weights {tc.clip_weights}: {weights.shape[0]} "
                             f"weights for {train_lib.num_clips} training clips")
    env = TrackingEnv(train_lib, ecfg, clip_weights=weights)
    eval_env = TrackingEnv(held_lib, dataclasses.replace(ecfg, eval_mode=True, mismatch_prob=0.0))
    per_step = steps_per_epoch(tc)
    epoch = max(per_step, int(round(tc.epoch_steps / per_step)) * per_step)
    n_epochs = max(1, math.ceil(remaining / epoch))
    out.mkdir(parents=True, exist_ok=True)
    (out / "libraries.json").write_text(json.dumps(info, indent=1))
    metrics_file = out / "metrics.jsonl"
    if (restore is not None and done_steps and truncate_metrics(metrics_file, done_steps)
            and progress):
        print(f"tracker: resuming at {done_steps} env steps; dropped the metrics rows logged "
              "past that checkpoint", flush=True)
    meta_base = dict(obs_size=OBS_SIZE, action_size=n_actions,
                     policy_hidden=list(tc.policy_hidden), value_hidden=list(tc.value_hidden),
                     normalize=bool(tc.normalize_observations), distribution=tc.distribution,
                     init_noise_std=tc.init_noise_std,
                     env=dataclasses.asdict(ecfg),
                     config=to_dict(cfg), libraries=info)

    bar = tqdm(total=int(tc.total_steps), initial=done_steps, unit="step", unit_scale=True,
               desc="tracker PPO", disable=not progress, dynamic_ncols=True)
    state = dict(params=None, last_t=None, epoch_s=None, first_t=None, summary={})

    def on_params(step, make_policy, params):
        state["params"] = params

    def on_progress(step, metrics):
        now = time.time()
        row = _scalar_metrics(done_steps + step, metrics)
        row["wall_s"] = now - t_start
        if _is_training_episodes(metrics):
            # from inside the jitted training step (a host callback): log only -- no checkpoint,
            # no stop (an exception raised here would surface as an XLA error)
            row["episode_length_cap"] = ecfg.episode_length
            with open(metrics_file, "a") as f:
                f.write(json.dumps(row) + "\n")
            return
        if step == 0:
            state["first_t"] = now
            row["compile_s"] = now - t_start
        else:
            state["epoch_s"] = now - (state["last_t"] or now)
            save_params = state["params"]
            meta = dict(meta_base, env_steps=int(done_steps + step),
                        sps=float(metrics.get("training/sps", 0.0)), chunk_wall_s=now - t_start)
            leaves = opt.latest()
            if leaves is not None:      # first: a tracker checkpoint then always has its own
                ckpt.save(out / "optimizer", done_steps + step, {"leaves": leaves},
                          dict(kind="ppo_optimizer", env_steps=int(done_steps + step)),
                          max_to_keep=1)
            P.save_tracker(ck, done_steps + step, save_params, meta, max_to_keep=3)
            bar.update(done_steps + step - bar.n)
        state["last_t"] = now
        state["summary"] = row
        with open(metrics_file, "a") as f:
            f.write(json.dumps(row) + "\n")
        bar.set_postfix(reward=f"{row.get('eval/episode_reward', float('nan')):.1f}",
                        success=f"{row.get('eval/success', float('nan')):.2f}",
                        mpjpe=f"{row.get('eval/episode_mpjpe_mm_per_step', float('nan')):.0f}",
                        sps=f"{row.get('training/sps', 0):.0f}")
        if (step and max_seconds is not None
                and now - t_start + (state["epoch_s"] or 0) > max_seconds):
            raise _StopChunk

    stopped = False
    try:
        # Adam's state in (on resume) and out (each epoch, read by on_progress as `opt`)
        with brax_compat.ppo_optimizer_state(opt_start) as opt:
            ppo.train(environment=env, num_timesteps=n_epochs * epoch, num_evals=n_epochs + 1,
                      eval_env=eval_env, seed=int(tc.seed) + done_steps // max(epoch, 1),
                      restore_params=restore, progress_fn=on_progress, policy_params_fn=on_params,
                      training_metrics_steps=max(epoch // 4, per_step),
                      **ppo_kwargs(tc, ecfg.episode_length))
    except _StopChunk:
        stopped = True
    finally:
        bar.close()
    plot_curves(metrics_file, out / "curves.png")
    last = ckpt.latest_step(ck)
    summary = dict(state["summary"], out=str(out), checkpoint=str(ck), env_steps=int(last or 0),
                   stopped_by_time=stopped, finished=(last or 0) >= tc.total_steps,
                   optimizer_restored=opt.restored,
                   wall_s=time.time() - t_start, devices=jax.local_device_count())
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _optimizer_state(folder: Path, step: int, progress: bool):
    """The saved PPO optimiser state (list of arrays) of ``step`` in ``folder``, or None (said
    when ``progress``) when there is none for that step."""
    have = ckpt.latest_step(folder)
    if have != step:
        if progress:
            print(f"tracker: no optimiser state for step {step} in {folder} (found {have}); Adam "
                  "starts from zero moments", flush=True)
        return None
    return ckpt.restore(folder, step=step)[0]["leaves"]


def cmd_train_tracker(args):
    cfg = load_config(args.config, args.set)
    s = train_tracker(cfg, out_dir=args.out, resume=args.resume, max_seconds=args.max_seconds,
                      init_from=args.init_from)
    print(json.dumps({k: v for k, v in s.items() if not isinstance(v, dict)}, indent=1))
    return 0

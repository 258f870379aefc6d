"""The project's one config system: nested frozen dataclasses, filled from YAML presets.

``load_config("default")`` reads ``configs/default.yaml``; a path to any YAML file works too.
A preset may name ``base: other`` to start from another preset. ``overrides`` are
``"section.key=value"`` strings (values parsed as YAML), as the CLI's ``--set`` passes them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
# Frames between plan starts in the interaction step (react --physics, eval's physics rows,
# serve): 0.33 s at 30 fps (the paper's is 2 s); --replan-every overrides it everywhere.
DEFAULT_REPLAN_EVERY = 10


@dataclasses.dataclass(frozen=True)
class RepresentationConfig:
    history: int = 20          # h
    future: int = 40           # k
    contact_threshold: float = 0.2   # m, interaction field I
    foot_height: tuple[float, float] = (0.12, 0.06)  # ankle, foot joint height for contact (m)
    foot_speed: float = 0.5    # m/s below which a low foot is in contact
    canonical: bool = True     # False: ablation without reactor-centric canonicalisation
    # m, pelvis to pelvis: how far in front of the actor the reactor waits before the first plan.
    # None: planner training sets it to the median first-frame distance of its training clips
    # (written into the checkpoint); checkpoints without it use skeleton.WARMUP_DISTANCE.
    warmup_distance: float | None = None


@dataclasses.dataclass(frozen=True)
class DataConfig:
    dataset: str = "synthetic"   # synthetic | interhuman | interx | npz
    path: str = ""               # dataset root (not used for synthetic)
    synthetic_n: int = 600       # clips generated for the built-in set
    synthetic_seed: int = 0
    # 1: the first built-in set (what the shipped checkpoints were trained and evaluated on);
    # 2: lively people and locomotion-rich kinds (issue 25, data/synth_locomotion.py);
    # 3: version 1's kinds with reactors that more often walk up from farther off
    synthetic_version: int = 1
    cache_dir: str = "runs/data"


@dataclasses.dataclass(frozen=True)
class DenoiserConfig:
    layers: int = 4
    hidden: int = 256
    heads: int = 4
    mlp_ratio: float = 4.0
    text_dim: int = 384
    dtype: str = "float32"       # compute dtype: float32 | bfloat16


SAMPLERS = ("ddpm", "distilled")


@dataclasses.dataclass(frozen=True)
class DiffusionConfig:
    steps: int = 8               # T
    guidance: float = 5.0        # w
    text_drop: float = 0.15      # classifier-free guidance mask rate in training
    beta_schedule: str = "cosine"
    unroll: bool = False         # unroll the sampling loop (see planner.diffusion.sample)
    # ddpm: the T-step guided chain (2B batch per step) | distilled: a student distilled from it
    # (planner/distill.py), guidance w folded in, ``student_steps`` network calls of batch B
    sampler: str = "ddpm"
    student_steps: int = 1       # network evaluations per window of the distilled sampler
    # interaction-field contact guidance (planner/contact.py): gradient step size (0: off),
    # gradient steps per guided prediction, the predicted-field value from which a wrist pair is
    # pulled together, how many of the chain's last noise levels are guided, and the root
    # velocity's share of the step (1: the reactor steps closer; 0: root held, the arms reach)
    contact_guidance: float = 0.0
    contact_iters: int = 10
    contact_gate: float = 0.3
    contact_steps: int = 3
    contact_root: float = 1.0

    def __post_init__(self):
        if self.sampler not in SAMPLERS:
            raise ValueError(f"diffusion.sampler {self.sampler!r} is not one of {list(SAMPLERS)}")
        if self.student_steps < 1 or self.steps % self.student_steps:
            raise ValueError(f"diffusion.student_steps={self.student_steps} must divide "
                             f"diffusion.steps={self.steps}")
        if self.contact_guidance < 0 or self.contact_iters < 0 or self.contact_root < 0:
            raise ValueError("diffusion.contact_guidance, contact_iters and contact_root must "
                             "be >= 0")


@dataclasses.dataclass(frozen=True)
class LossConfig:
    foot: float = 0.2
    inter: float = 0.5
    prefix: float = 0.1


@dataclasses.dataclass(frozen=True)
class PlannerTrainConfig:
    batch: int = 64
    lr: float = 2e-4
    weight_decay: float = 0.01
    warmup: int = 500
    grad_clip: float = 1.0
    ema: float = 0.999
    windows: int = 3             # N consecutive windows (Algorithm 2)
    phase_steps: tuple[int, int, int] = (4000, 3000, 3000)  # supervised, mixed, rollout
    log_every: int = 50
    val_every: int = 1000
    ckpt_every: int = 1000
    seed: int = 0
    out_dir: str = "runs/planner"
    devices: int = 0             # data-parallel over this many local devices (0: all of them)
    # depth-camera noise on the actor's history features (data/noise.py): None/false: off;
    # true: data.noise.CameraNoise's defaults; a mapping: CameraNoise fields over them
    actor_noise: Any = None


@dataclasses.dataclass(frozen=True)
class DistillConfig:
    """``humanx train distill`` (train/distill.py): progressive distillation of a planner into a
    ``diffusion.student_steps``-step student; ``steps`` iterations in all, split evenly over the
    halving stages (T -> T/2 -> ... -> student_steps), a fresh AdamW per stage."""

    steps: int = 6000
    batch: int = 64
    lr: float = 1e-4
    warmup: int = 50
    grad_clip: float = 1.0
    ema: float = 0.995           # EMA of the student within a stage (0: the raw parameters)
    log_every: int = 50
    val_every: int = 500
    ckpt_every: int = 500
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class TextConfig:
    encoder: str = "minilm"      # minilm (offline default) | a local HF folder | a hub name
    max_length: int = 64


CMU_HOLDOUT = ("002_02", "002_08", "005_04", "006_03", "006_07", "006_09", "006_11", "006_15")


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    """The physics tracker: its networks, its reference data and Brax PPO's settings."""

    policy_hidden: tuple[int, ...] = (512, 256, 128)
    value_hidden: tuple[int, ...] = (512, 256, 128)
    # policy: normal (zero-initialised mean = PD on the reference at step 0, learned
    # state-independent std) | tanh_normal (Brax's default; its random initial mean fell at once)
    distribution: str = "normal"
    init_noise_std: float = 0.3       # initial std of the "normal" policy (PHC: ~0.05 fixed)
    env: dict = dataclasses.field(default_factory=dict)  # envs.tracking.EnvConfig overrides
    # reference motions: the built-in set's reactors (+ actors) and real CMU captures
    synthetic_clips: int = 600
    cmu_dir: str = "../shared/data/cmu/iclone"   # "" or missing folder: synthetic only
    cmu_holdout: tuple[str, ...] = CMU_HOLDOUT   # one trial of each kind, held out for eval
    # hard-negative mining: a .npy of one sampling weight per training clip (train.campaign
    # writes RUN/clip_weights.npy from each chunk's per-clip failures); "": none
    clip_weights: str = ""
    # Brax PPO
    num_envs: int = 2048
    unroll_length: int = 20
    batch_size: int = 512
    num_minibatches: int = 8
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    # "constant" | "adaptive_kl": Brax's schedule, per minibatch: lr / 1.5 while the policy KL
    # (summed over action dimensions, batch mean) is above 2 * desired_kl, lr * 1.5 while it is
    # below desired_kl / 2, inside lr_bounds; it starts at learning_rate and the current lr is
    # kept in the optimiser state, so a resumed chunk goes on from it
    lr_schedule: str = "constant"
    desired_kl: float = 0.01
    lr_bounds: tuple[float, float] = (1e-5, 1e-3)
    entropy_cost: float = 1e-3
    discounting: float = 0.97
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    reward_scaling: float = 1.0
    max_grad_norm: float = 1.0
    normalize_observations: bool = True
    total_steps: int = 50_000_000     # env steps over the whole run (all chunks)
    epoch_steps: int = 2_000_000      # env steps between checkpoints / log lines (rounded)
    eval_envs: int = 256             # held-out evaluation envs per epoch (0: no evaluation)
    log_training_metrics: bool = True  # training episodes' length/fail/MPJPE, 4 rows per epoch
    resets_per_epoch: int = 1         # Brax num_resets_per_eval: new clips/starts every epoch
    deterministic_eval: bool = True   # held-out evaluation with the policy's mean action
    devices: int = 0                  # local devices for PPO (0: all of them)
    seed: int = 0
    out_dir: str = "runs/tracker"
    # the reactor body: "smpl" (the SMPL humanoid, envs/tracking.py) or "h1" (the Unitree H1 on
    # retargeted clips, envs/h1_tracking.py)
    robot: str = "smpl"


BASELINE_KINDS = ("planner", "camdm", "interformer")


@dataclasses.dataclass(frozen=True)
class BaselineConfig:
    """Which model a config trains: the planner or one of the results table's baselines.

    ``kind``: ``planner`` (the interaction diffusion planner, ``train/planner.py``), ``camdm``
    (CAMDM-style auto-regressive diffusion of the reactor alone, both people's history as the
    condition, no interaction loss) or ``interformer`` (InterFormer-style deterministic
    transformer regressor, MSE). Baselines (``humanx_jax/baselines.py``, ``train/baselines.py``)
    reuse the other sections: ``denoiser`` (sizes), ``diffusion`` (camdm), ``loss.foot`` /
    ``loss.prefix`` (camdm, reactor terms only), ``representation`` and ``planner_train``
    (batch, lr, warmup, EMA, logging; they train ``sum(phase_steps)`` iterations on
    ground-truth history). Ablations are plain overrides of those sections.
    """

    kind: str = "planner"

    def __post_init__(self):
        if self.kind not in BASELINE_KINDS:
            raise ValueError(f"baseline.kind {self.kind!r} is not one of {list(BASELINE_KINDS)}")


@dataclasses.dataclass(frozen=True)
class Config:
    name: str = "default"
    representation: RepresentationConfig = RepresentationConfig()
    data: DataConfig = DataConfig()
    denoiser: DenoiserConfig = DenoiserConfig()
    diffusion: DiffusionConfig = DiffusionConfig()
    loss: LossConfig = LossConfig()
    planner_train: PlannerTrainConfig = PlannerTrainConfig()
    text: TextConfig = TextConfig()
    tracker: TrackerConfig = TrackerConfig()
    baseline: BaselineConfig = BaselineConfig()
    distill: DistillConfig = DistillConfig()


# Fields that were accepted but never read, removed since: (section, key) -> the value every
# config and checkpoint held. A saved config with that value still loads (the key is dropped);
# another value is an error (it never did anything). ``with_retired`` puts them back for the
# hashes of eval/table.py, so earlier result tables stay resumable.
RETIRED = {("denoiser", "dropout"): 0.0}
_RETIRED_BY_CLASS = {(type(getattr(Config(), sec)).__name__, key): val
                     for (sec, key), val in RETIRED.items()}


def with_retired(d: dict) -> dict:
    """A :func:`to_dict` dict with the retired fields at their old value (for stable hashes)."""
    for (section, key), val in RETIRED.items():
        if section in d:
            d[section].setdefault(key, val)
    return d


def _build(cls, values: dict[str, Any], where: str):
    if not isinstance(values, dict):
        raise ValueError(f"config {where}: expected a mapping, got {values!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, val in values.items():
        retired = _RETIRED_BY_CLASS.get((cls.__name__, key), ...)
        if key not in fields and retired is not ...:
            if val != retired:
                raise ValueError(f"config {where}: {key!r} was never implemented and is gone "
                                 f"(only {retired!r} is accepted, for old checkpoints)")
            continue
        if key not in fields:
            raise ValueError(f"config {where}: unknown key {key!r} (known: {sorted(fields)})")
        default = getattr(cls(), key)
        if dataclasses.is_dataclass(default):
            kwargs[key] = _build(type(default), val, f"{where}.{key}")
        elif isinstance(default, tuple):
            kwargs[key] = tuple(val)
        elif isinstance(default, bool):
            kwargs[key] = bool(val)
        elif isinstance(default, float):
            kwargs[key] = float(val)
        elif isinstance(default, int):
            kwargs[key] = int(val)
        else:
            kwargs[key] = val
    return cls(**kwargs)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read_preset(name_or_path: str, seen=()) -> dict:
    p = Path(name_or_path)
    if not p.suffix:
        p = CONFIG_DIR / f"{name_or_path}.yaml"
    if not p.exists():
        known = sorted(x.stem for x in CONFIG_DIR.glob("*.yaml"))
        raise FileNotFoundError(f"config {name_or_path!r} not found ({p}); presets: {known}")
    raw = yaml.safe_load(p.read_text()) or {}
    raw.setdefault("name", p.stem)
    base = raw.pop("base", None)
    if base:
        if base in seen:
            raise ValueError(f"config {p}: circular base {base!r}")
        raw = _merge(_read_preset(base, (*seen, base)), raw)
    return raw


def load_config(name_or_path: str = "default", overrides: list[str] | None = None) -> Config:
    """Config from a preset name (``configs/NAME.yaml``) or a YAML path, plus ``a.b=value``
    overrides."""
    raw = _read_preset(name_or_path)
    for item in overrides or []:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like section.key=value")
        key, val = item.split("=", 1)
        node = raw
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = yaml.safe_load(val)
    return _build(Config, raw, name_or_path)


# Fields added after checkpoints and result tables were hashed: ``to_dict`` leaves them out while
# they hold their default, so the dict (and eval/table.py's model keys) of every config that
# does not use them is what it was before they existed. ``from_dict`` fills the defaults back.
_OMIT_AT_DEFAULT = (("diffusion", "sampler"), ("diffusion", "student_steps"), ("distill",),
                    ("diffusion", "contact_guidance"), ("diffusion", "contact_iters"),
                    ("diffusion", "contact_gate"), ("diffusion", "contact_steps"),
                    ("diffusion", "contact_root"),
                    ("tracker", "clip_weights"), ("tracker", "robot"),
                    ("tracker", "lr_schedule"), ("tracker", "desired_kl"), ("tracker", "lr_bounds"),
                    ("data", "synthetic_version"),
                    ("planner_train", "actor_noise"))


def to_dict(cfg) -> dict:
    """Plain nested dict (for checkpoints and reports)."""
    d = dataclasses.asdict(cfg)
    if not isinstance(cfg, Config):
        return d
    ref = dataclasses.asdict(Config())
    for path in _OMIT_AT_DEFAULT:
        node, ref_node = d, ref
        for key in path[:-1]:
            node, ref_node = node[key], ref_node[key]
        if node[path[-1]] == ref_node[path[-1]]:
            del node[path[-1]]
    return d


def from_dict(values: dict) -> Config:
    return _build(Config, values, "dict")


# ----------------------------------------------------------- command-line flags of the config

def add_contact_guidance_args(p) -> None:
    """``--contact-guidance STEP``, ``--contact-root SCALE`` and ``--contact-iters N`` (eval,
    react, serve, eval.engagement): the planner's opt-in contact guidance
    (:func:`contact_setting` turns them into the planner loaders' argument). ``p``: an
    ``argparse`` parser."""
    p.add_argument("--contact-guidance", dest="contact_guidance", type=float, default=None,
                   metavar="STEP", help="the planner's interaction-field contact guidance step "
                   "(humanx_jax/planner/contact.py; 0: off; default: the checkpoint's, off in "
                   "the shipped planner; 0.08 brings hands together more often at some cost "
                   "in foot skating, see README.md, 'The planner')")
    p.add_argument("--contact-root", dest="contact_root", type=float, default=None,
                   metavar="SCALE", help="the root velocity's share of the guidance step (default: "
                   "the checkpoint's, 1: the reactor steps closer; 0: the root is held and only "
                   "the arms reach, which keeps the feet planted)")
    p.add_argument("--contact-iters", dest="contact_iters", type=int, default=None,
                   metavar="N", help="gradient steps per guided prediction (default: the "
                   "checkpoint's, 10; more reach further and cost planner time)")


def contact_setting(args) -> float | dict | None:
    """The ``--contact-guidance STEP``, ``--contact-root SCALE`` and ``--contact-iters N`` flags
    (:func:`add_contact_guidance_args`) as the ``contact_guidance`` argument of
    ``planner.checkpoint.load_planner``: None (none given: the checkpoint's), the step alone,
    or a dict of what was given ({"guidance": STEP, "root": SCALE, "iters": N})."""
    given = {k: getattr(args, f"contact_{k}", None) for k in ("guidance", "root", "iters")}
    given = {k: v for k, v in given.items() if v is not None}
    return given.get("guidance") if set(given) <= {"guidance"} else given

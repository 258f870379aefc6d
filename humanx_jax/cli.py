"""The ``humanx`` command line: one entry point, argparse sub-commands.

Each sub-command's work lives in its own module, imported only when that command runs, so
``humanx --help`` is instant and a command never pays for another's imports.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from humanx_jax.config import DEFAULT_REPLAN_EVERY, add_contact_guidance_args

# The reactor bodies of --robot: the simulated person and humanx_jax.robot.ROBOTS (kept literal
# here so that `humanx --help` imports nothing heavy).
ROBOT_CHOICES = ("human", "h1")


def _lazy(target: str):
    """``module:function`` resolved at call time."""

    def run(args):
        mod, fn = target.split(":")
        return getattr(importlib.import_module(mod), fn)(args)

    return run


def _config_args(p: argparse.ArgumentParser):
    p.add_argument("--config", default="default", help="preset name in configs/ or a YAML path")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set planner_train.batch=32 (repeatable)")


def _add_data(sub):
    """``humanx data``: datasets: synth, convert, check."""
    data = sub.add_parser("data", help="datasets: synthesise, convert, check")
    dsub = data.add_subparsers(dest="data_command", required=True)
    p = dsub.add_parser("synth", help="write the built-in procedural two-person dataset")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--n", type=int, default=600, help="number of clips")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_lazy("humanx_jax.data.commands:cmd_synth"))
    p = dsub.add_parser("convert",
                        help="convert a motion file (BVH, InterHuman, Inter-X, npz) to npz")
    p.add_argument("src")
    p.add_argument("--out", required=True)
    p.add_argument("--format", default=None,
                   help="bvh | interhuman | interx-h5 | interx-skeleton | interx-smplx | npz "
                        "(default: guess)")
    p.add_argument("--fps", type=float, default=None,
                   help="source frame rate (overrides the header)")
    p.add_argument("--smplx-model", default=None, help="SMPL-X model folder (raw Inter-X only)")
    p.add_argument("--clip", default=None, help="clip id inside a dataset root or an Inter-X h5")
    p.set_defaults(func=_lazy("humanx_jax.data.commands:cmd_convert"))
    p = dsub.add_parser("check",
                        help="report frames, fps, height, floor, skating, round-trip error")
    p.add_argument("path", help="a motion file or a folder of them")
    p.add_argument("--format", default=None)
    p.add_argument("--fps", type=float, default=None)
    p.add_argument("--clip", default=None, help="clip id inside a dataset root or an Inter-X h5")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_lazy("humanx_jax.data.commands:cmd_check"))


def _add_bench(sub):
    """``humanx bench``: benchmarks."""
    bench = sub.add_parser("bench", help="benchmarks (results go to benchmarks/NOTES.md by hand)")
    bsub = bench.add_subparsers(dest="bench_command", required=True)
    p = bsub.add_parser("data", help="featurise a synthetic set of InterHuman's size")
    p.add_argument("--frames", type=int, default=1_700_000)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_lazy("humanx_jax.bench.data:bench_data"))
    p = bsub.add_parser("planner", help="planner window latency and throughput")
    _config_args(p)
    p.add_argument("--batch", type=int, nargs="*", default=[1, 1024])
    p.add_argument("--dtype", default=None, help="float32 | bfloat16 (default: the config's)")
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--variant", action="append", default=None, metavar="KEY=VALUE[,KEY=VALUE]",
                   help="one more set of rows per config with these overrides on top of --set, "
                   "timed in the same run (repeatable; e.g. --variant "
                   "diffusion.contact_guidance=0.08,diffusion.contact_root=0)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_lazy("humanx_jax.planner.bench:bench_planner"))

    p = bsub.add_parser("serve", help="live server fed at 30 Hz from a capture: rate, frame time, "
                        "latency, RSS")
    p.add_argument("--seconds", type=float, default=300.0)
    p.add_argument("--actor", default=None, help="capture FILE (default: built-in example)")
    p.add_argument("--fps", type=float, default=None)
    p.add_argument("--text", default=None)
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--replan-every", type=int, default=DEFAULT_REPLAN_EVERY)
    p.add_argument("--physics", action="store_true",
                   help="the simulated reactor (the tracker + MJX; default: the kinematic plan)")
    p.add_argument("--tracker", default=None, help="with --physics: tracker checkpoint "
                   "(default: the shipped one)")
    _robot_args(p, "the reactor's body, as `humanx serve --robot` (h1: the plan retargeted "
                   "onto the Unitree H1 every frame)", None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_lazy("humanx_jax.bench.serve:bench_serve"))

    p = bsub.add_parser("env", help="tracking env control steps/s (physics only, with policy)")
    _config_args(p)
    p.add_argument("--envs", type=int, nargs="*", default=[4096, 16384])
    p.add_argument("--steps", type=int, default=100, help="control steps timed per setting")
    p.add_argument("--json", default=None, help="also write the figures as JSON")
    p.set_defaults(func=_lazy("train.bench_tracker:cmd_bench_env"))
    p = bsub.add_parser("train", help="tracker PPO env steps/s end to end and compile time")
    _config_args(p)
    p.add_argument("--epochs", type=int, default=2, help="timed PPO epochs after the compile")
    p.add_argument("--json", default=None)
    p.set_defaults(func=_lazy("train.bench_tracker:cmd_bench_train"))
    p = bsub.add_parser("step", help="one live interaction on this machine: time per frame "
                        "(planner + tracker + physics) for several replan_every")
    p.add_argument("--replan-every", dest="replan_every", type=int, nargs="*", default=[10, 20, 40])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--checkpoint", default=None, help="planner checkpoint (default: shipped)")
    p.add_argument("--tracker", default=None, help="tracker checkpoint (default: shipped)")
    p.add_argument("--json", default=None)
    p.add_argument("--random-tracker", dest="random_tracker", action="store_true",
                   help="time with a randomly initialised tracker of the config's size "
                        "(no checkpoint needed; timing only)")
    p.set_defaults(func=_lazy("humanx_jax.bench.step:cmd_bench_step"))


def _add_train(sub):
    """``humanx train``: training."""
    train = sub.add_parser("train", help="training")
    tsub = train.add_subparsers(dest="train_command", required=True)
    p = tsub.add_parser("planner", help="scheduled training of the interaction diffusion planner")
    _config_args(p)
    p.add_argument("--out", default=None, help="run folder (default: the config's out_dir)")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="stop (with a checkpoint) after this wall time; for chunked runs")
    p.add_argument("--data", default=None, help="dataset folder written by `humanx data synth`")
    p.add_argument("--init-from", dest="init_from", default=None,
                   help="fine-tune: start from a planner checkpoint's (EMA) weights and "
                        "normalisation stats, with a fresh optimizer "
                        "(e.g. humanx_jax/assets/planner)")
    p.set_defaults(func=_lazy("train.planner:cmd_train_planner"))
    p = tsub.add_parser("distill", help="distil a planner checkpoint into a one/few-step "
                        "sampler (progressive distillation, guidance folded in)")
    _config_args(p)
    p.set_defaults(config="default-onestep")
    p.add_argument("--teacher", required=True, help="planner checkpoint folder (the teacher)")
    p.add_argument("--out", required=True, help="run folder (checkpoints/ is a planner checkpoint)")
    p.add_argument("--steps", type=int, default=None,
                   help="iterations over all halving stages (default: the config's distill.steps)")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="stop (with a checkpoint) after this wall time; for chunked runs")
    p.add_argument("--data", default=None, help="dataset folder written by `humanx data synth`")
    p.set_defaults(func=_lazy("train.distill:cmd_train_distill"))
    p = tsub.add_parser("evaluator",
                        help="contrastive text-motion evaluator (for FID, R-precision)")
    p.add_argument("--out", default="runs/evaluator", help="output folder (Orbax checkpoint)")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-clips", dest="n_clips", type=int, default=None,
                   help="built-in clips to train on (default: the config's)")
    p.add_argument("--batch", type=int, default=None)
    p.add_argument("--hidden", type=int, default=None)
    p.set_defaults(func=_lazy("eval.evaluator:cmd_train_evaluator"))
    p = tsub.add_parser("tracker", help="Brax PPO training of the physics tracker (MJX humanoid)")
    _config_args(p)
    p.add_argument("--out", default=None, help="run folder (default: the config's tracker.out_dir)")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="stop (with a checkpoint) after this wall time; for chunked runs")
    p.add_argument("--init-from", dest="init_from", default=None,
                   help="start from another tracker's parameters (e.g. fine-tune actor-aware)")
    p.set_defaults(func=_lazy("train.tracker:cmd_train_tracker"))
    p = tsub.add_parser("campaign", help="the tracker's training as resumable chunks: assist "
                        "curriculum, held-out evaluation and hard-negative mining per chunk")
    _config_args(p)
    p.add_argument("--out", required=True, help="campaign run folder")
    p.add_argument("--assist", default="0", help="pelvis-assist levels, high to low (e.g. "
                   "0.5,0.25,0.1,0); a stage moves on once success holds at the next level")
    p.add_argument("--stage-steps", dest="stage_steps", type=float, default=5e6,
                   help="env steps at least per assist stage")
    p.add_argument("--hold", type=float, default=0.8,
                   help="held-out success (mean over the sets) the next level must hold")
    p.add_argument("--chunks", type=int, default=1, help="chunks in this call")
    p.add_argument("--chunk-seconds", dest="chunk_seconds", type=float, default=480.0)
    p.add_argument("--init-from", dest="init_from", default=None,
                   help="first chunk starts from this tracker")
    p.add_argument("--eval-frames", dest="eval_frames", type=int, default=300)
    p.add_argument("--test-clips", dest="test_clips", type=int, default=16)
    p.add_argument("--mine", action="store_true", help="hard-negative mining after each chunk")
    p.add_argument("--mine-boost", dest="mine_boost", type=float, default=4.0)
    p.set_defaults(func=_lazy("train.campaign:cmd_train_campaign"))


def _add_eval(sub):
    """``humanx eval``: evaluation and the results table."""
    p = sub.add_parser("eval", help="the built-in test split through the planner, paper metrics")
    p.add_argument("--checkpoint", default=None, help="planner checkpoint (default: shipped)")
    p.add_argument("--evaluator", default=None, help="evaluator checkpoint (default: shipped)")
    p.add_argument("--n-clips", dest="n_clips", type=int, default=2400,
                   help="size of the built-in set whose test split is evaluated")
    p.add_argument("--data-seed", dest="data_seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=120, help="crop length (30 fps)")
    p.add_argument("--seeds", type=int, default=20, help="planner seeds (mean and 95%% interval)")
    p.add_argument("--iv-every", dest="iv_every", type=int, default=10,
                   help="interpenetration volume on every N-th frame (it is costly on a CPU)")
    p.add_argument("--max-clips", dest="max_clips", type=int, default=None)
    p.add_argument("--physics", action=argparse.BooleanOptionalAction, default=None,
                   help="also a row through the tracker and MJX (default: when a tracker "
                        "checkpoint is present)")
    p.add_argument("--tracker", default=None, help="tracker checkpoint (default: shipped)")
    p.add_argument("--replan-every", dest="replan_every", type=int,
                   default=DEFAULT_REPLAN_EVERY, help="physics row: frames between plans")
    add_contact_guidance_args(p)
    _robot_args(p, "h1: also the kinematic row's reactions on the Unitree H1, physics and "
                   "interaction metrics on the robot (eval/robot.py)",
                "adds a row simulated on MJX")
    p.add_argument("--json", default=None, help="write every number as JSON")
    p.add_argument("--report", default=None, help="write DIR/results.md")
    p.set_defaults(func=_lazy("eval.sweep:cmd_eval"))
    esub = p.add_subparsers(dest="eval_command", required=False, metavar="{table}",
                            help="optional sub-command (none: evaluate one planner)")
    t = esub.add_parser("table", help="the paper's comparison/ablation table from a config: "
                        "train every row, evaluate, write markdown/JSON/plots (resumable)")
    t.add_argument("--config", required=True, help="table config, e.g. configs/eval/table.yaml")
    t.add_argument("--out", default=None, help="output folder (default: the config's out_dir)")
    t.add_argument("--resume", action="store_true",
                   help="continue a run in --out: finished trainings and evaluations are reused")
    t.add_argument("--iterations", type=int, default=None,
                   help="training iterations per row (overrides the config's budget)")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override for every row, after the table's own (repeatable)")
    t.add_argument("--optional", action="store_true", help="also run the rows marked optional")
    t.add_argument("--max-seconds", dest="max_seconds", type=float, default=None,
                   help="start no new work after this wall time (training stops with a "
                        "checkpoint); pending rows continue with --resume")
    t.add_argument("--report", default=None,
                   help="also write a docs-ready report (markdown, plots, videos) to DIR")
    t.add_argument("--quiet", action="store_true", help="no progress bars")
    t.set_defaults(func=_lazy("eval.table:cmd_eval_table"))


def _robot_args(p: argparse.ArgumentParser, robot_help: str, tracker_use: str | None):
    """--robot (and, unless tracker_use is None, --robot-tracker) of react / eval / serve."""
    p.add_argument("--robot", choices=ROBOT_CHOICES, default="human", help=robot_help)
    if tracker_use is not None:
        p.add_argument("--robot-tracker", dest="robot_tracker", default=None,
                       help="--robot h1: an H1 tracking policy checkpoint (humanx train tracker "
                            f"--set tracker.robot=h1) or 'shipped' (humanx_jax/assets/"
                            f"h1_tracker); {tracker_use}")


def _add_react(sub):
    """``humanx react``: the main job."""
    p = sub.add_parser("react", help="generate the reactor for an actor motion (the main job)")
    p.add_argument("--actor", required=True, help="actor motion file (BVH, npz, ...)")
    p.add_argument("--out", required=True, help="output npz (actor + reactor)")
    p.add_argument("--text", default=None, help="text prompt (default: none)")
    p.add_argument("--checkpoint", default=None, help="planner checkpoint (default: shipped)")
    p.add_argument("--video", default=None, help="also write an mp4")
    p.add_argument("--fps", type=float, default=None, help="source frame rate override")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=None, help="only the first N frames (30 fps)")
    p.add_argument("--physics", dest="physics", action="store_true", default=None,
                   help="reactor from the MJX simulation (default: on when a tracker is present; "
                        "with --robot h1: off, and --physics simulates the robot with the "
                        "shipped H1 policy)")
    p.add_argument("--no-physics", dest="physics", action="store_false")
    p.add_argument("--tracker", default=None, help="tracker checkpoint (default: shipped)")
    p.add_argument("--replan-every", dest="replan_every", type=int, default=None,
                   help=f"physics: frames between plans (default {DEFAULT_REPLAN_EVERY})")
    add_contact_guidance_args(p)
    p.add_argument("--calibration", default="auto",
                   help="floor and up of the capture: auto (estimated from it, default), off, "
                        "UX,UY,UZ,FLOOR or a JSON file (humanx_jax/live/PROTOCOL.md)")
    _robot_args(p, "the reactor's body: human (default) or h1 (the Unitree H1: the planned "
                   "reaction retargeted onto it; kinematic unless --physics or --robot-tracker)",
                "simulates the robot on MJX")
    p.set_defaults(func=_lazy("humanx_jax.react:cmd_react"))


def _add_serve(sub):
    """``humanx serve``: live mode."""
    p = sub.add_parser("serve", help="live mode: WebSocket actor stream in, reactor out at 30 Hz, "
                       "browser viewer")
    p.add_argument("--actor", default=None,
                   help="replay FILE (looping) or 'synthetic[:KIND[:SEED]]' (built-in example); "
                        "default: actor frames from WebSocket clients")
    p.add_argument("--fps", type=float, default=None, help="source frame rate override for FILE")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--allow-remote", action="store_true",
                   help="required with a --host other than 127.0.0.1/localhost/::1")
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--text", default=None, help="initial prompt (default: the source's text)")
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--replan-every", type=int, default=DEFAULT_REPLAN_EVERY,
                   help="frames between plans")
    add_contact_guidance_args(p)
    p.add_argument("--physics", dest="physics", action="store_true", default=None,
                   help="reactor from the MJX tracker (default: on when a tracker is present)")
    p.add_argument("--no-physics", dest="physics", action="store_false")
    p.add_argument("--tracker", default=None, help="tracker checkpoint (default: shipped)")
    p.add_argument("--calibration", default="auto",
                   help="floor and up of the actor frames: auto (estimated from the stream, "
                        "default), off, UX,UY,UZ,FLOOR or a JSON file (PROTOCOL.md)")
    _robot_args(p, "the reactor's body: human (default) or h1 (the Unitree H1: each frame "
                   "the planned reaction retargeted onto it, kinematic; the frames carry its "
                   "keypoints and qpos, the viewer draws its links)", None)
    p.set_defaults(func=_lazy("humanx_jax.live.server:cmd_serve"))


def _add_demo(sub):
    """``humanx demo``: the main job on built-in data."""
    p = sub.add_parser("demo",
                       help="the main job on built-in data: plan a reactor, write npz + video")
    p.add_argument("--out", default="out/demo", help="output folder")
    p.add_argument("--kind", default="handshake", help="built-in interaction kind for the actor")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--text", default=None, help="prompt (default: the clip's own description)")
    p.add_argument("--checkpoint", default=None, help="planner checkpoint (default: shipped)")
    p.add_argument("--no-video", action="store_true")
    p.set_defaults(func=_lazy("humanx_jax.react:cmd_demo"))

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="humanx", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for add in (_add_data, _add_bench, _add_train, _add_eval, _add_react, _add_serve, _add_demo):
        add(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        rc = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (FileNotFoundError, FileExistsError, ValueError) as e:
        # Bad input is reported as one clear line, not a traceback.
        print(f"humanx: error: {e}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())

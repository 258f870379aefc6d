"""Orbax checkpoints: one pytree of arrays (``state``) plus JSON metadata (``meta``) per step,
and where the shipped checkpoints are (``ASSETS``, the default planner / tracker / evaluator
folders, whether physics is on by default: :func:`use_physics`). The loaders sit beside what
they load: ``planner.checkpoint.load_planner``, ``policy.load_tracker``,
``eval.evaluator.Evaluator.load``; ``interaction.load_interaction`` composes them.

Orbax writes each step into a temporary folder and renames it when complete, so a run killed at
any moment leaves the previous steps intact and never a half-written one that looks finished.
Errors are reported as :class:`CheckpointError` with the folder and what is wrong.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

# Orbax logs every save at INFO; keep the console for progress bars.
logging.getLogger("absl").setLevel(logging.WARNING)

ASSETS = Path(__file__).resolve().parent / "assets"
DEFAULT_PLANNER = ASSETS / "planner"
DEFAULT_TRACKER = ASSETS / "tracker"
DEFAULT_EVALUATOR = ASSETS / "evaluator"
TRACKER_ENV = "HUMANX_TRACKER"   # overrides the shipped tracker: a checkpoint folder, or "none"


class CheckpointError(RuntimeError):
    """A missing, corrupt or mismatched checkpoint."""


def _manager(directory, max_to_keep: int | None = 3, create: bool = True):
    directory = Path(directory).resolve()
    if not create and not directory.exists():
        raise CheckpointError(f"no checkpoint folder at {directory}")
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=create)
    return ocp.CheckpointManager(directory, options=options)


def save(directory, step: int, state, meta: dict, max_to_keep: int | None = 3) -> Path:
    """Write ``state`` (pytree of arrays/scalars) and ``meta`` (JSON-able dict) as ``step``."""
    state = jax.device_get(state)
    with _manager(directory, max_to_keep) as mgr:
        mgr.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave(state),
                                                     meta=ocp.args.JsonSave(meta)), force=True)
        mgr.wait_until_finished()
    return Path(directory) / str(int(step))


def latest_step(directory) -> int | None:
    """Newest complete step in ``directory`` or None (also when the folder does not exist)."""
    if not Path(directory).exists():
        return None
    with _manager(directory, create=False) as mgr:
        return mgr.latest_step()


def read_meta(directory, step: int | None = None) -> dict:
    """The JSON metadata of ``step`` (default: latest)."""
    with _manager(directory, create=False) as mgr:
        step = mgr.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"{directory}: no complete checkpoint in this folder")
        try:
            return dict(mgr.restore(
                step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"])
        except Exception as e:  # noqa: BLE001
            raise CheckpointError(f"{directory} step {step}: unreadable metadata ({e})") from e


def restore(directory, target=None, step: int | None = None):
    """Read ``(state, meta, step)``. With ``target`` the stored tree must match its structure and
    shapes (else :class:`CheckpointError` names the first mismatch)."""
    with _manager(directory, create=False) as mgr:
        step = mgr.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"{directory}: no complete checkpoint in this folder")
        if target is not None:
            target = jax.device_get(target)
            _check_match(directory, step, _stored_tree(directory, step), target)
            args = ocp.args.StandardRestore(target)
        else:
            args = ocp.args.StandardRestore()
        try:
            out = mgr.restore(step, args=ocp.args.Composite(state=args,
                                                            meta=ocp.args.JsonRestore()))
        except Exception as e:  # noqa: BLE001
            raise CheckpointError(f"{directory} step {step}: cannot restore ({e})") from e
    return out["state"], dict(out["meta"]), step


def _stored_tree(directory, step):
    """Array metadata tree (shapes, dtypes) of a step's state, without reading the arrays."""
    # the handler, not ``StandardCheckpointer``: the checkpointer looks for a step-level
    # ``_CHECKPOINT_METADATA`` inside the item folder and warns on every load when it is not there
    try:
        meta = ocp.StandardCheckpointHandler().metadata(
            Path(directory).resolve() / str(step) / "state")
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"{directory} step {step}: corrupt checkpoint ({e})") from e
    return getattr(meta, "tree", meta)


def _check_match(directory, step, stored, target):
    try:
        flat_s = dict(_flatten(stored))
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"{directory} step {step}: corrupt checkpoint metadata ({e})") from e
    flat_t = dict(_flatten(target))
    missing = sorted(set(flat_t) - set(flat_s))
    extra = sorted(set(flat_s) - set(flat_t))
    if missing or extra:
        raise CheckpointError(
            f"{directory} step {step}: checkpoint does not match this model/config "
            f"(missing {missing[:3]}, unexpected {extra[:3]})")
    for key, t in flat_t.items():
        s_shape = tuple(getattr(flat_s[key], "shape", ()) or ())
        t_shape = tuple(np.shape(t))
        if s_shape != t_shape:
            raise CheckpointError(
                f"{directory} step {step}: {key} has shape {s_shape} in the checkpoint but "
                f"{t_shape} in this model/config")


def _flatten(tree, prefix=""):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _flatten(v, f"{prefix}/{k}" if prefix else str(k))
    elif isinstance(tree, (list, tuple)):
        for i, v in enumerate(tree):
            yield from _flatten(v, f"{prefix}/{i}")
    else:
        yield prefix, tree


# ----------------------------------------------------------------------------- shipped assets
def default_planner_path() -> Path:
    """The shipped planner checkpoint folder (an error naming the fix when it is missing)."""
    if not DEFAULT_PLANNER.exists():
        raise FileNotFoundError(
            f"no planner checkpoint at {DEFAULT_PLANNER}; train one with `humanx train planner` "
            "and pass --checkpoint RUN/checkpoints")
    return DEFAULT_PLANNER


def default_tracker_path() -> Path:
    """The tracker used when ``--tracker`` is not given: ``$HUMANX_TRACKER`` when set (``none``:
    no default tracker, so the kinematic reactor unless ``--tracker`` is passed), else the
    shipped checkpoint ``humanx_jax/assets/tracker``. The path may not exist."""
    env = os.environ.get(TRACKER_ENV)
    if env is not None:
        return Path(f"{TRACKER_ENV}=none") if env.strip().lower() in ("", "none") else Path(env)
    return DEFAULT_TRACKER


def use_physics(physics: bool | None, tracker) -> tuple[bool, Path | None]:
    """Resolve ``--physics/--no-physics`` (None: not given) and ``--tracker``.

    -> (physics on?, tracker path or None). Physics is on by default when a tracker checkpoint
    exists; ``--physics`` without one is an error.
    """
    path = Path(tracker) if tracker else default_tracker_path()
    if tracker and not path.exists():
        raise FileNotFoundError(f"--tracker {tracker}: no such checkpoint folder")
    present = path.exists()
    if physics is None:
        return present, path if present else None
    if physics and not present:
        raise FileNotFoundError(
            f"--physics needs a tracker checkpoint: none at {path}; train one with "
            "`humanx train tracker` and pass --tracker RUN/checkpoints (or use --no-physics)")
    return bool(physics), path if present else None

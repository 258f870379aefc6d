"""The live loop's physics reactor (``humanx serve --physics``): the tracker policy and the MJX
humanoid that :class:`humanx_jax.live.loop.LiveLoop` hands to the interaction step, so that each
30 Hz tick runs the same jit-compiled ``InteractionSystem.track_frame`` (tracking reference from
the plan, the predicted actor of the plan, ``TrackerPhysics.track``, the failure reset) as
``humanx react --physics`` and ``humanx eval``'s physics rows.
"""

from __future__ import annotations

import dataclasses

from humanx_jax.interaction import TrackerPhysics, tracker_physics


@dataclasses.dataclass(frozen=True, eq=False)
class LiveTracker:
    """What the live loop needs of a tracker: physics: the TrackerPhysics
    (``interaction.tracker_physics(load_tracker(path))``); params: its (normalizer, policy,
    value); compiler_options: passed to ``jax.jit`` of the loop's functions (tests)."""

    physics: TrackerPhysics
    params: object
    compiler_options: dict | None = None
    name = "physics"


def load_live_tracker(tracker_path, compiler_options=None) -> LiveTracker:
    """A LiveTracker from a tracker checkpoint folder."""
    from humanx_jax.policy import load_tracker

    tracker = load_tracker(tracker_path)
    return LiveTracker(tracker_physics(tracker), tracker.params, compiler_options)


def tracker_for(physics: bool | None, tracker) -> LiveTracker | None:
    """``humanx serve``'s tracker from ``--physics/--no-physics`` and ``--tracker``: a
    LiveTracker, or None for the kinematic reactor (with a one-line note when that is because no
    tracker exists). The loop compiles it in ``LiveLoop.warm_up``."""
    from humanx_jax.checkpoint import default_tracker_path, use_physics

    on, path = use_physics(physics, tracker)
    if not on:
        if physics is None:
            print(f"note: no tracker checkpoint ({default_tracker_path()}); the reactor is the "
                  "kinematic plan (pass --tracker PATH for physics)", flush=True)
        return None
    print(f"physics tracker: {path}", flush=True)
    return load_live_tracker(path)

"""The shipped tracker (humanx_jax/assets/tracker): it loads, it is the default, and it tracks
the built-in set's held-out clips (deterministic policy, the 0.5 m evaluation rule)."""

from __future__ import annotations

import numpy as np
import pytest

from humanx_jax import react


@pytest.fixture()
def shipped(monkeypatch):
    monkeypatch.delenv(react.TRACKER_ENV, raising=False)
    path = react.default_tracker_path()
    assert path == react.DEFAULT_TRACKER and path.exists(), f"no shipped tracker at {path}"
    return path


def test_shipped_tracker_is_the_default_and_tracks(shipped):
    from envs import motion_lib as ML
    from eval.tracking import track_clips, tracking_metrics
    from humanx_jax.config import load_config
    from humanx_jax.data import synth
    from humanx_jax.policy import load_tracker

    assert react.use_physics(None, None) == (True, shipped)
    tracker = load_tracker(shipped)
    assert tracker.meta["kind"] == "tracker" and tracker.meta["env_steps"] > 1_000_000
    cfg = load_config("default", [])
    test = synth.generate_dataset(cfg.tracker.synthetic_clips, cfg.data.synthetic_seed,
                                  splits=("test",), limit=4)
    # the four test clips and a still standing pose, one compiled rollout
    lib = ML.concatenate([ML.from_interactions(test), ML.from_motions([ML.standing_motion(90)])])
    roll = track_clips(tracker, lib, max_frames=90)
    m = tracking_metrics({k: (v[:4] if isinstance(v, (np.ndarray, list)) else v)
                          for k, v in roll.items()})
    # measured at release on the first 16 test clips x 300 frames: success 1.0, 27.5 mm
    assert m["success_rate"] >= 0.75, m["per_clip"]
    assert m["mpjpe_g"] < 45.0, m["per_clip"]
    assert np.all(np.isfinite(roll["sim"][roll["valid"]]))
    # the skating fix (issue 24): the shipped tracker runs with its PD targets low-passed
    # (ctrl_smoothing), which stopped its feet shuffling on a standing reference: 3.85 -> 0.32
    # mm/frame (benchmarks/NOTES.md, "Physics stage"); bound 1.0 mm/frame, the bar
    from eval.skating import breakdown

    assert tracker.env_config["ctrl_smoothing"] == 0.5
    sk = breakdown(roll["sim"][4:], roll["sim_quats"][4:], roll["ref"][4:], roll["valid"][4:])
    assert sk["contact_pairs"] > 100 and sk["skating"] < 1.0, sk
    # and it runs its physics at 240 Hz (8 substeps; trained at 120 Hz): a planted foot's slide
    # was most of the physics row's skating (benchmarks/NOTES.md, "Session 33"). The four test
    # clips above, walking and turning: 1.79 mm/frame at 240 Hz, 3.93 at 120 Hz (measured at
    # release); bound 2.5
    assert tracker.env_config["substeps"] == 8
    walk = breakdown(roll["sim"][:4], roll["sim_quats"][:4], roll["ref"][:4], roll["valid"][:4])
    assert walk["contact_pairs"] > 500 and walk["skating"] < 2.5, walk

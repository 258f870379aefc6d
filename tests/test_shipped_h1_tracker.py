"""The shipped H1 tracking policy (humanx_jax/assets/h1_tracker): it loads as an H1 tracker,
``--robot-tracker shipped`` and ``--physics`` resolve to it, and it is a trained policy: on the
built-in set's held-out val clips it keeps the simulated H1 on its reference for longer than
the same networks with a zero mean action (PD on the retargeted reference) do.

Real retargeting, real MJX. Reads Unitree's MJCF (../shared/models/unitree_h1, $HUMANX_H1_DIR or the
meshless copy envs/unitree_h1).
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from envs import h1

try:
    h1.model_dir()
except FileNotFoundError as e:  # pragma: no cover - the shared folder is there in CI
    pytest.skip(f"no H1 model: {e}", allow_module_level=True)

from humanx_jax import policy as P  # noqa: E402
from humanx_jax import robot as RB  # noqa: E402

CLIPS, FRAMES = 8, 120


def test_shipped_is_resolved_and_is_an_h1_tracker(tmp_path, monkeypatch):
    shipped = RB.default_robot_tracker_path()
    assert shipped.exists(), f"no shipped H1 tracker at {shipped}"
    assert RB.robot_tracker_path(None) is None                   # kinematic by default
    assert RB.robot_tracker_path(None, physics=True) == shipped
    assert RB.robot_tracker_path("shipped") == shipped
    assert RB.robot_tracker_path("shipped", physics=False) is None
    assert RB.robot_tracker_path(tmp_path) == tmp_path
    trk = RB.load_robot_tracker("shipped")
    assert RB.trained_robot(trk) == "h1" and trk.meta["env_steps"] > 5_000_000
    monkeypatch.setattr(RB, "default_robot_tracker_path", lambda: tmp_path / "none")
    with pytest.raises(FileNotFoundError, match="no shipped H1 tracker"):
        RB.robot_tracker_path(None, physics=True)


@pytest.mark.timeout(900)
def test_shipped_h1_tracker_holds_the_robot_up():
    from envs import h1_tracking as HT
    from eval.tracking import track_clips, tracking_metrics
    from humanx_jax.config import load_config
    from humanx_jax.data import synth

    cfg = load_config("default", [])
    val = synth.generate_dataset(cfg.tracker.synthetic_clips, cfg.data.synthetic_seed,
                                 splits=("val",), limit=CLIPS)
    lib = HT.from_interactions(val)
    trk = RB.load_robot_tracker("shipped")
    roll, runner = track_clips(trk, lib, max_frames=FRAMES, return_runner=True)
    zero = P.Tracker(trk.networks, (trk.params[0], jax.tree.map(np.zeros_like, trk.params[1]),
                                    trk.params[2]), trk.meta)
    roll0 = track_clips(zero, lib, max_frames=FRAMES, runner=runner)   # one compile for both
    m, m0 = tracking_metrics(roll), tracking_metrics(roll0)
    up, up0 = roll["valid"].sum(1), roll0["valid"].sum(1)      # frames before a fall, per clip
    # measured at release (benchmarks/NOTES.md, session 26) on these 8 clips x 150 frames, read
    # at 120: frames up 685 against 383 with the zero action, 3 of 8 clips tracked to the end
    # (none with the zero action); 34 mm mean keypoint error on the tracked ones at 150 frames
    assert np.all(np.isfinite(roll["sim"][roll["valid"]]))
    assert up.sum() > 1.5 * up0.sum(), (up, up0)
    assert m["success_rate"] >= 0.25 and m0["success_rate"] == 0.0, (m["per_clip"], m0["per_clip"])
    assert m["mpjpe_g"] < 45.0, m["per_clip"]

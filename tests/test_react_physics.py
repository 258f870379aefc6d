"""``humanx react --physics``: a tiny real planner checkpoint and a random real tracker checkpoint
(Orbax) drive the interaction step; the reactor comes from MJX, the video from MuJoCo's offscreen
renderer (EGL), the physics metrics JSON sits next to the npz. The physics run is a real CLI
subprocess with XLA's CPU optimisation level 0 (halves the compile)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from humanx_jax import checkpoint as ckpt
from humanx_jax import react
from humanx_jax.skeleton import WARMUP_DISTANCE
from tests.physics_utils import random_tracker, save_planner, tiny_planner

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    from humanx_jax.data import synth
    from humanx_jax.motion import Motion, save_npz

    root = tmp_path_factory.mktemp("react_physics")
    planner, params, stats = tiny_planner(history=4, future=8)
    save_planner(root / "planner", planner, params, stats)
    random_tracker(root / "tracker", hidden=(32, 32), zero_policy=True)
    clip = synth.generate_clip("handshake", 7)
    save_npz(root / "actor.npz", Motion(clip.actor.joints, name="handshake_actor"))
    return root


def test_physics_switch_resolution(tmp_path, monkeypatch):
    monkeypatch.delenv(react.TRACKER_ENV)                       # the shipped default decides
    monkeypatch.setattr(ckpt, "DEFAULT_TRACKER", tmp_path / "no_tracker")
    assert react.use_physics(None, None) == (False, None)       # no tracker: kinematic
    assert react.use_physics(False, None) == (False, None)
    with pytest.raises(FileNotFoundError, match="--physics needs a tracker"):
        react.use_physics(True, None)
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        react.use_physics(None, tmp_path / "missing")
    (tmp_path / "trk").mkdir()
    assert react.use_physics(None, tmp_path / "trk") == (True, tmp_path / "trk")  # default on
    assert react.use_physics(False, tmp_path / "trk")[0] is False
    monkeypatch.setattr(ckpt, "DEFAULT_TRACKER", tmp_path / "trk")               # "shipped"
    assert react.use_physics(None, None) == (True, tmp_path / "trk")
    monkeypatch.setenv(react.TRACKER_ENV, "none")                # HUMANX_TRACKER overrides it
    assert react.use_physics(None, None) == (False, None)
    monkeypatch.setenv(react.TRACKER_ENV, str(tmp_path / "trk"))
    monkeypatch.setattr(ckpt, "DEFAULT_TRACKER", tmp_path / "no_tracker")
    assert react.use_physics(None, None) == (True, tmp_path / "trk")


def test_physics_flag_without_tracker_is_a_clear_error(ckpts, tmp_path, monkeypatch, capsys):
    from humanx_jax.cli import main

    monkeypatch.setattr(ckpt, "DEFAULT_TRACKER", tmp_path / "no_tracker")
    rc = main(["react", "--actor", str(ckpts / "actor.npz"), "--out", str(tmp_path / "o.npz"),
               "--checkpoint", str(ckpts / "planner"), "--physics"])
    err = capsys.readouterr().err
    assert rc == 2 and "--physics needs a tracker checkpoint" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o.npz").exists()


def test_no_tracker_falls_back_to_kinematic_with_a_note(ckpts, tmp_path, monkeypatch, capsys):
    from humanx_jax.cli import main
    from humanx_jax.motion import load_npz

    monkeypatch.setattr(ckpt, "DEFAULT_TRACKER", tmp_path / "no_tracker")
    out = tmp_path / "kin.npz"
    rc = main(["react", "--actor", str(ckpts / "actor.npz"), "--out", str(out),
               "--checkpoint", str(ckpts / "planner"), "--frames", "20"])
    text = capsys.readouterr().out
    assert rc == 0 and "note: no tracker checkpoint" in text and "kinematic" in text
    inter = load_npz(out)
    assert inter.reactor.joints.shape == (20, 22, 3)
    assert not (tmp_path / "kin.physics.json").exists()


def test_react_physics_cli_writes_npz_metrics_and_mujoco_video(ckpts, tmp_path):
    from humanx_jax.motion import load_npz

    out, video = tmp_path / "react.npz", tmp_path / "react.mp4"
    env = dict(os.environ, XLA_FLAGS=os.environ["HUMANX_TEST_XLA_FLAGS_OPT0"], JAX_PLATFORMS="cpu",
               PYTHONPATH=str(REPO), MUJOCO_GL="egl")
    cmd = [sys.executable, "-m", "humanx_jax.cli", "react", "--actor", str(ckpts / "actor.npz"),
           "--out", str(out), "--checkpoint", str(ckpts / "planner"), "--tracker",
           str(ckpts / "tracker"), "--video", str(video), "--frames", "30", "--replan-every", "5"]
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    inter = load_npz(out)
    reactor, actor = inter.reactor.joints, inter.actor.joints
    assert reactor.shape == actor.shape == (30, 22, 3) and np.isfinite(reactor).all()
    assert inter.reactor.rotations.shape == (30, 22, 4)
    # the reactor is the simulation: standing (zero policy holds the standing plans), soles on
    # the floor, WARMUP_DISTANCE in front of where the actor started
    assert np.abs(reactor[:, 0, 2] - 0.92).max() < 0.03
    assert np.abs(reactor[:, [10, 11], 2]).max() < 0.03
    start = actor[0, 0, :2]
    assert abs(np.linalg.norm(reactor[0, 0, :2] - start) - WARMUP_DISTANCE) < 0.2
    m = json.loads((tmp_path / "react.physics.json").read_text())
    assert m["frames"] == 30 and m["warmup_frames"] == 4 and m["plans"] == 6   # 4, 9, ..., 29
    assert m["physics_events"] == 0 and m["bad_plans"] == 0
    assert 0.0 <= m["tracking_error_vs_plan_mm"]["mean"] < 40.0
    for part in ("simulated", "kinematic_plan"):
        for key in ("penetration_mm", "floating_mm", "skating_mm", "iv_max_cm3", "iv_mean_cm3"):
            assert np.isfinite(m[part][key]) and m[part][key] >= 0.0, (part, key)
    assert m["simulated"]["penetration_mm"] < 20.0
    import imageio.v2 as imageio

    frames = np.stack([f for f in imageio.get_reader(video)])   # (list() trips on len = inf)
    assert frames.shape[0] == 30 and frames.shape[-1] == 3
    f = frames[-1].astype(int)
    red = (f[..., 0] > 150) & (f[..., 1] < 90) & (f[..., 2] < 90)
    blue = (f[..., 2] > 120) & (f[..., 0] < 90)
    assert red.sum() > 500 and blue.sum() > 500          # both people are in the picture

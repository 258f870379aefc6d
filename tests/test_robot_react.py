"""``humanx react --robot h1``: the planned human reaction on the Unitree H1 (humanx_jax/robot.py,
the H1 scene of humanx_jax/render.py, the react command's --robot option).

Real retargeting (envs/retarget.py), real MuJoCo rendering and real MJX physics, on 24 frames of
a built-in clip. The physics tests use a tiny freshly initialised H1 policy checkpoint (the
format train/h1_tracker.py writes; no PPO run: its mean action is 0, i.e. PD on the retargeted
reference) compiled at XLA optimisation level 0. Reads Unitree's MJCF (../shared/models/unitree_h1, $HUMANX_H1_DIR or the
meshless copy envs/unitree_h1).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import h1

try:
    h1.model_dir()
except FileNotFoundError as e:  # pragma: no cover - the shared folder is there in CI
    pytest.skip(f"no H1 model: {e}", allow_module_level=True)

from envs import retarget as RT  # noqa: E402
from humanx_jax import robot as RB  # noqa: E402
from humanx_jax.cli import main  # noqa: E402
from humanx_jax.motion import MotionFormatError  # noqa: E402

T = 24
OPT0 = {"xla_backend_optimization_level": "0"}


@pytest.fixture(scope="module")
def clip():
    from humanx_jax.data import synth

    c = synth.generate_clip("handshake", 7)
    return c.reactor.joints[:T], c.actor.joints[:T]


@pytest.fixture(scope="module")
def kinematic(clip):
    return RB.react_robot(*clip)


def _limits():
    return h1.joint_range(RT.default_model())


def _tiny_tracker(path, **env):
    """A freshly initialised H1 tracker checkpoint (policy MLP of 16 units, 'normal'
    distribution: zero mean action) with the env settings ``env`` over the defaults."""
    from envs import h1_tracking as HT
    from envs import tracking as TR
    from humanx_jax import policy as P

    hid = (16,)
    nets = P.make_networks(HT.OBS_SIZE, HT.ACTION_SIZE, hid, hid, distribution="normal",
                           init_noise_std=0.1)
    params = P.init_params(nets, HT.OBS_SIZE, jax.random.PRNGKey(0))
    meta = dict(obs_size=HT.OBS_SIZE, action_size=HT.ACTION_SIZE, policy_hidden=list(hid),
                value_hidden=list(hid), normalize=True, distribution="normal",
                init_noise_std=0.1, env=dataclasses.asdict(TR.EnvConfig(**env)),
                libraries={"robot": "h1"}, env_steps=0)
    P.save_tracker(path, 0, params, meta)
    return RB.load_robot_tracker(path)


def test_kinematic_reaction_is_the_retargeted_qpos(clip, kinematic):
    reactor, actor = clip
    out = kinematic
    assert out["mode"] == "kinematic" and out["note"] == RB.KINEMATIC_NOTE
    q, kp = out["qpos"], out["keypoints"]
    assert q.shape == (T, 26) and kp.shape == (T, RT.NUM_KEYPOINTS, 3)
    assert np.isfinite(q).all() and np.isfinite(kp).all()
    lim = _limits()
    assert np.all(q[:, 7:] >= lim[:, 0] - 1e-5) and np.all(q[:, 7:] <= lim[:, 1] + 1e-5)
    np.testing.assert_allclose(np.linalg.norm(q[:, 3:7], axis=-1), 1.0, atol=1e-4)
    # the keypoints are the robot's at that qpos, near the scaled human reference
    np.testing.assert_allclose(np.asarray(RT.keypoints_from_qpos(RT.default_kinematics(),
                                                                 jnp.asarray(q))), kp, atol=1e-4)
    err = out["keypoint_error"]
    assert err.shape == (T,) and float(err.mean()) < 0.03 and float(err.max()) < 0.06, err
    assert float(np.abs(out["tracking_error"]).max()) == 0.0
    np.testing.assert_array_equal(out["reference_qpos"], q)
    # the robot stands on the floor: its pelvis at a standing H1's height
    assert 0.75 < float(np.median(q[:, 2])) < 1.15
    # the actor moved with the scene: its distance to the robot is the scaled human distance
    k = out["scene_factor"]
    d_h = np.linalg.norm(actor[:, 0, :2] - reactor[:, 0, :2], axis=-1)
    d_r = np.linalg.norm(out["actor"][:, 0, :2] - kp[:, 0, :2], axis=-1)
    assert 0.6 < k < 1.2 and np.all(np.abs(d_r - k * d_h) < 0.1), (k, d_r, d_h)
    assert out["actor"].shape == (T, 22, 3) and out["events"].size == 0


def test_npz_keys_and_video(clip, kinematic, tmp_path):
    import imageio.v2 as imageio

    from humanx_jax.render import robot_video

    reactor, actor = clip
    path = RB.save_robot_npz(tmp_path / "r.npz", kinematic, reactor, actor, "shake hands")
    with np.load(path) as z:
        assert set(z.files) == set(RB.NPZ_KEYS)
        assert z["robot_qpos"].shape == (T, 26) and z["robot_keypoints"].shape == (T, 13, 3)
        assert str(z["mode"]) == "kinematic" and str(z["text"]) == "shake hands"
        assert list(z["hinge_names"]) == list(h1.JOINT_NAMES)
        assert list(z["keypoint_names"]) == list(RT.KEYPOINT_NAMES)
        np.testing.assert_array_equal(z["reactor_plan"], reactor)
    video = robot_video(tmp_path / "r.mp4", kinematic["qpos"], kinematic["actor"],
                        size=(120, 160))
    frames = imageio.mimread(video)
    assert len(frames) == T and frames[0].shape == (120, 160, 3)
    # the robot moves in the picture: not every frame is the same
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.1


@pytest.mark.timeout(600)
def test_fresh_h1_policy_drives_the_simulated_robot(clip, kinematic, tmp_path):
    """A policy checkpoint in train/h1_tracker.py's format runs the H1 on MJX: the simulated
    robot starts on the reference, stays finite and near it (PD on the reference), and its
    hinges stay within the joint limits (MuJoCo's soft limits: a small tolerance)."""
    trk = _tiny_tracker(tmp_path / "h1_tracker")
    out = RB.react_robot(*clip, tracker=trk, compiler_options=OPT0)
    assert out["mode"] == "physics" and "simulated" in out["note"]
    q = out["qpos"]
    assert q.shape == (T, 26) and np.isfinite(q).all()
    np.testing.assert_allclose(q[0], kinematic["qpos"][0], atol=1e-5)
    lim = _limits()
    assert np.all(q[:, 7:] >= lim[:, 0] - 0.05) and np.all(q[:, 7:] <= lim[:, 1] + 0.05)
    assert out["events"].size == 0
    assert float(out["tracking_error"].mean()) < 0.08, out["tracking_error"]
    assert float(out["tracking_error"][1:].mean()) > 1e-4          # it is simulated, not copied
    assert float(out["keypoint_error"].mean()) < 0.1
    np.testing.assert_allclose(out["reference_qpos"], kinematic["qpos"], atol=1e-5)


@pytest.mark.timeout(600)
def test_fallen_robot_is_put_back_on_the_reference(clip, kinematic, tmp_path):
    """With a failure threshold of 0 every step counts as a fall: each frame but the last is a
    physics event and the robot is reset onto that frame's reference."""
    trk = _tiny_tracker(tmp_path / "h1_strict", eval_threshold=0.0)
    out = RB.react_robot(*clip, tracker=trk, compiler_options=OPT0)
    assert out["events"].tolist() == list(range(1, T - 1))
    np.testing.assert_allclose(out["qpos"][1:T - 1], kinematic["qpos"][1:T - 1], atol=1e-5)


def test_bad_input_errors(clip, kinematic, tmp_path, monkeypatch):
    reactor, actor = clip
    with pytest.raises(ValueError, match="unknown robot 'g1'"):
        RB.check_robot("g1")
    bad = reactor.copy()
    bad[5:8] = np.nan
    with pytest.raises(MotionFormatError, match=r"cannot retarget: 3 frame\(s\) with NaN"):
        RB.react_robot(bad, actor)
    with pytest.raises(MotionFormatError, match="need at least 2"):
        RB.check_capture(reactor[:1], "short")
    with pytest.raises(MotionFormatError, match="height"):
        RB.check_capture(reactor * 100.0, "centimetres")
    from envs import h1_tracking as HT

    q, e = kinematic["reference_qpos"], np.zeros((T, len(RT.KEYPOINT_NAMES)), np.float32)
    with pytest.raises(ValueError, match="one \\(qpos, error\\) pair per clip"):
        HT.build([reactor], [actor], ["r"], retargeted=[(q[:-1], e[:-1])])
    with pytest.raises(FileNotFoundError, match="no H1 tracker checkpoint"):
        RB.load_robot_tracker(tmp_path / "none")
    from tests.physics_utils import random_tracker

    smpl = random_tracker(tmp_path / "smpl", hidden=(8,))     # a human (SMPL) tracker
    with pytest.raises(ValueError, match="not an H1 tracker"):
        RB.load_robot_tracker(smpl)
    missing = tmp_path / "no_h1_here"
    monkeypatch.setenv(h1.ENV_VAR, str(missing))
    with pytest.raises(FileNotFoundError, match="HUMANX_H1_DIR"):
        RB.check_model()


@pytest.fixture(scope="module")
def actor_file(tmp_path_factory):
    from humanx_jax.data import synth
    from humanx_jax.motion import save_npz

    path = tmp_path_factory.mktemp("actor") / "handshake.npz"
    save_npz(path, synth.generate_clip("handshake", 7))
    return path


def test_cli_react_robot_h1(actor_file, tmp_path, capsys):
    import imageio.v2 as imageio

    out, video = tmp_path / "h1.npz", tmp_path / "h1.mp4"
    rc = main(["react", "--robot", "h1", "--actor", str(actor_file), "--frames", str(T),
               "--out", str(out), "--video", str(video)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert RB.KINEMATIC_NOTE in printed
    with np.load(out) as z:
        assert set(z.files) == set(RB.NPZ_KEYS)
        q = z["robot_qpos"]
        assert q.shape == (T, 26) and np.isfinite(q).all()
        assert z["actor"].shape == (T, 22, 3) and str(z["robot"]) == "h1"
        assert float(z["keypoint_error"].mean()) < 0.05
        assert RT.limit_violations(RT.default_kinematics(), q) == 0
    assert len(imageio.mimread(video)) == T


def test_cli_bad_input(actor_file, tmp_path, capsys, monkeypatch):
    base = ["react", "--actor", str(actor_file), "--out", str(tmp_path / "x.npz")]
    with pytest.raises(SystemExit) as e:
        main(base + ["--robot", "g1"])
    assert e.value.code == 2 and "invalid choice: 'g1'" in capsys.readouterr().err
    assert main(base + ["--robot", "h1", "--frames", "1"]) == 2
    assert "cannot retarget: 1 frame(s)" in capsys.readouterr().err
    assert main(base + ["--robot", "h1", "--tracker", str(tmp_path)]) == 2
    assert "--robot-tracker" in capsys.readouterr().err
    assert main(base + ["--robot-tracker", str(tmp_path)]) == 2      # human reactor
    assert "use it with --robot h1" in capsys.readouterr().err
    missing = tmp_path / "no_h1_here"
    monkeypatch.setenv(h1.ENV_VAR, str(missing))
    assert main(base + ["--robot", "h1"]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "HUMANX_H1_DIR" in err and "Traceback" not in err
    assert not (tmp_path / "x.npz").exists()

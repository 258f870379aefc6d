"""`humanx train tracker`: real Brax PPO on the real MJX tracking env (tiny config), chunked
resume with Orbax checkpoints, curves; and the tracker evaluation's numbers on known cases."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.timeout(1600)
def test_train_chunks_and_resume(tmp_path):
    """Real Brax PPO on the real MJX tracking env (two-person clips and a single-person one),
    one process: a time-limited first chunk stops
    after its first epoch with a checkpoint, a second run without --resume is refused, --resume
    finishes the run (steps continue, metrics append, Adam's state carries over), the checkpoint
    loads as a tracker.
    (Reward rise is shown by tests/test_brax_compat.py on a point mass; on the tracking env a
    few thousand CPU steps did not raise it -- see benchmarks/NOTES.md, "Tracker".)"""
    code = textwrap.dedent(f"""
        import json
        from pathlib import Path
        from humanx_jax.config import load_config
        from humanx_jax import checkpoint as ckpt
        from humanx_jax.policy import load_tracker
        from train.tracker import build_libraries, train_tracker
        # no training-episode rows here (tests/test_h1_tracking.py checks them): Brax logs them
        # through a host callback, and an executable with one never enters JAX's persistent
        # cache, so the resumed chunk would compile its training epoch again (~30 s)
        over = ["tracker.total_steps=960", "tracker.epoch_steps=320",
                "tracker.log_training_metrics=false"]
        cfg = load_config("tiny", over)
        libs = build_libraries(cfg)
        # plus a single-person clip (absent actor) in the training library: PPO trains on both
        # kinds of clip (this was tests/test_tracking.py::test_brax_ppo_runs_on_the_tracking_env's
        # job, a second PPO compile of the same env in its own process)
        from envs import motion_lib as ML
        from tests.test_tracking import _walking_motion
        libs = (ML.concatenate([libs[0], ML.from_motions([_walking_motion()])]),) + tuple(libs[1:])
        assert not bool(libs[0].present[-1]) and bool(libs[0].present[0])
        out = Path({str(tmp_path)!r}) / "run"
        s1 = train_tracker(cfg, out, max_seconds=1.0, progress=False, libraries=libs)
        assert s1["stopped_by_time"] and s1["env_steps"] == 320, s1
        assert not s1["optimizer_restored"]

        def adam_count():       # Adam's update counter, in the saved optimiser state
            st, meta, step = ckpt.restore(out / "optimizer")
            n = [int(x) for x in st["leaves"] if x.ndim == 0 and x.dtype.kind in "iu"]
            assert meta["kind"] == "ppo_optimizer" and len(n) == 1, (meta, n)
            return step, n[0]

        step1, n1 = adam_count()
        assert step1 == 320 and n1 > 0, (step1, n1)
        try:
            train_tracker(cfg, out, progress=False, libraries=libs)
            raise SystemExit("expected FileExistsError")
        except FileExistsError:
            pass
        s2 = train_tracker(cfg, out, resume=True, progress=False, libraries=libs)
        assert s2["finished"] and s2["env_steps"] == 960, s2
        # Adam continued from the first chunk's state: 3 epochs of updates in all, not 2
        assert s2["optimizer_restored"] and adam_count() == (960, 3 * n1), (adam_count(), n1)
        assert [p.name for p in (out / "optimizer").iterdir() if p.name.isdigit()] == ["960"]
        every = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
        rows = [r for r in every if "eval/episode_reward" in r]          # held-out evaluations
        steps = [r["env_steps"] for r in rows]
        assert steps == [0, 320, 320, 640, 960], steps
        assert not [r for r in every if "episode/length" in r]       # log_training_metrics off
        rewards = [r["eval/episode_reward"] for r in rows]
        assert all(r == r and r > 0 for r in rewards), rewards
        assert all(0.0 <= r["eval/success"] <= 1.0 for r in rows)
        t = load_tracker(out / "checkpoints")
        assert t.meta["env_steps"] == 960 and t.meta["kind"] == "tracker"
        assert sorted(int(p.name) for p in (out / "checkpoints").iterdir()
                      if p.name.isdigit()) == [320, 640, 960]
        assert (out / "curves.png").stat().st_size > 1000
        print("OK")
    """)
    # JAX's persistent compilation cache: the resumed chunk's graphs equal the first chunk's,
    # so the second train call loads them instead of compiling again (177 -> 145 s alone with
    # the training-episode rows off, benchmarks/NOTES.md "Test suite time (session 19)").
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO),
               XLA_FLAGS=os.environ["HUMANX_TEST_XLA_FLAGS_OPT0"],
               JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax_cache"),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=1500)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "OK" in res.stdout


def _roll(sim, ref, valid, failed, actor=None, present=None):
    C = sim.shape[0]
    return dict(sim=sim, ref=ref, valid=valid, failed=np.asarray(failed),
                actor=actor if actor is not None else ref + 100.0,
                present=np.asarray(present if present is not None else [False] * C),
                lengths=valid.sum(1), names=[f"c{i}" for i in range(C)])


def test_tracking_metrics_known_answers():
    from eval.tracking import tracking_metrics
    from humanx_jax.skeleton import standing_pose

    T = 10
    pose = np.asarray(standing_pose((0.0, 0.0), 0.0), np.float32)
    ref = np.broadcast_to(pose, (2, T, 22, 3)).copy()
    ref[:, :, :, 0] += np.arange(T)[None, :, None] * 0.03          # walking along +X
    sim = ref.copy()
    sim[0, :, :, 1] += 0.02                                          # 20 mm off, constant
    sim[1, :, :, 2] += 0.6                                           # fails (0.6 m) ...
    valid = np.ones((2, T), bool)
    valid[1, 5:] = False                                             # ... at frame 5
    m = tracking_metrics(_roll(sim, ref, valid, [False, True]))
    assert m["success_rate"] == 0.5
    assert abs(m["mpjpe_g"] - 20.0) < 1e-3 and abs(m["mpjpe_l"]) < 1e-3   # a rigid offset
    assert abs(m["vel"]) < 1e-3 and abs(m["accel"]) < 1e-3            # same motion, shifted
    assert abs(m["mpjpe_g_all"] - (20.0 + 600.0) / 2) < 1e-2
    assert m["per_clip"][1]["frames"] == 5
    assert "iv_cm3" not in m                                          # no actor present


def test_evaluation_sets_include_the_absent_actor_set(tmp_path):
    from envs import motion_lib as ML
    from eval.tracking import evaluation_sets
    from humanx_jax.config import load_config

    cfg = load_config("default", ["tracker.synthetic_clips=120", f"tracker.cmu_dir={tmp_path}/none",
                                  f"data.cache_dir={tmp_path}"])
    sets = evaluation_sets(cfg, 1.0, test_clips=3)
    assert "cmu_heldout" not in sets                                 # no CMU folder
    lib, opts = sets["synthetic_test"]
    absent, aopts = sets["synthetic_test_absent"]
    assert opts == {} and aopts == {}
    # the same reactor clips, frame for frame, with no actor: the absent stand-in everywhere
    np.testing.assert_array_equal(np.asarray(absent.lengths), np.asarray(lib.lengths))
    np.testing.assert_allclose(np.asarray(absent.joints), np.asarray(lib.joints), atol=1e-5)
    assert not np.any(np.asarray(absent.present)) and np.all(np.asarray(lib.present))
    far = np.linalg.norm(np.asarray(absent.actor)[:, 0, :2], axis=-1)
    assert np.allclose(far, ML.ABSENT_DISTANCE, atol=1e-3)


def test_tracking_metrics_interpenetration_with_actor():
    from eval.tracking import tracking_metrics
    from humanx_jax.skeleton import standing_pose

    T = 6
    pose = np.asarray(standing_pose((0.0, 0.0), 0.0), np.float32)
    sim = np.broadcast_to(pose, (2, T, 22, 3)).copy()
    actor = sim.copy()
    actor[1] += np.array([3.0, 0.0, 0.0], np.float32)               # clip 1: 3 m apart
    valid = np.ones((2, T), bool)
    m = tracking_metrics(_roll(sim, sim.copy(), valid, [False, False], actor, [True, True]),
                         iv_every=1)
    # clip 0: the actor stands inside the reactor -> a large overlap; clip 1: none
    assert m["per_clip"][0]["iv_cm3"] > 1e4 and m["per_clip"][1]["iv_cm3"] == 0.0
    assert abs(m["iv_cm3"] - m["per_clip"][0]["iv_cm3"] / 2) < 1e-3


@pytest.fixture(scope="module")
def small_tracker(tmp_path_factory):
    import jax

    from envs.tracking import OBS_SIZE
    from envs import humanoid as H
    from humanx_jax import policy as P

    nets = P.make_networks(OBS_SIZE, H.NUM_ACTUATORS, (16,), (16,))
    params = P.init_params(nets, OBS_SIZE, jax.random.PRNGKey(0))
    # zero policy weights: the action is 0 (pure PD on the reference targets)
    params = (params[0], jax.tree_util.tree_map(np.zeros_like, params[1]), params[2])
    d = tmp_path_factory.mktemp("trk")
    P.save_tracker(d, 1, params, dict(obs_size=OBS_SIZE, action_size=H.NUM_ACTUATORS,
                                      policy_hidden=[16], value_hidden=[16],
                                      env=dict(reset_kinematics=False), env_steps=1))
    return P.load_tracker(d)


def test_track_clips_standing_reference(small_tracker):
    """A standing reference, zero action (PD on the reference targets): the humanoid stays up
    for 1 s, a few cm from the reference, and the rollout's masks and shapes are right."""
    from envs import motion_lib as ML
    from eval.tracking import track_clips, tracking_metrics

    lib = ML.concatenate([ML.from_motions([ML.standing_motion(30)]),
                          ML.from_motions([ML.standing_motion(20)])])
    roll = track_clips(small_tracker, lib)
    assert roll["sim"].shape == (2, 30, 22, 3) and roll["valid"].shape == (2, 30)
    assert roll["valid"][1, 20:].sum() == 0 and roll["valid"][0].all()
    m = tracking_metrics(roll)
    assert m["success_rate"] == 1.0 and m["mpjpe_g"] < 60.0, m


def test_track_clips_several_starts(small_tracker):
    """starts=2: each clip rolled out from frame 0 and from a later frame (clamped to 30 frames
    before the clip's end); the frame-0 rollouts are the default rollout's, and the metrics
    count rollouts and clips apart."""
    from envs import motion_lib as ML
    from eval.tracking import track_clips, tracking_metrics

    lib = ML.concatenate([ML.from_motions([ML.standing_motion(40)]),
                          ML.from_motions([ML.standing_motion(35)])])
    one = track_clips(small_tracker, lib)
    roll = track_clips(small_tracker, lib, starts=2, start_stride=8)
    assert list(roll["starts"]) == [0, 8, 0, 5] and list(roll["clip"]) == [0, 0, 1, 1]
    assert list(roll["lengths"]) == [40, 32, 35, 30] and roll["sim"].shape == (4, 40, 22, 3)
    assert roll["names"][1].endswith("@8")
    for k in (0, 2):   # the frame-0 rollouts are the evaluation rule's
        np.testing.assert_allclose(roll["sim"][k, :35], one["sim"][k // 2, :35], atol=1e-5)
    np.testing.assert_allclose(roll["ref"][1, :32], lib.joints[8:40], atol=1e-6)
    assert roll["valid"][1, 32:].sum() == 0 and roll["valid"][3, 30:].sum() == 0
    m = tracking_metrics(roll)
    assert m["rollouts"] == 4 and m["clips"] == 2 and m["starts_per_clip"] == 2
    assert m["success_rate"] == 1.0 and m["success_from_frame0"] == 1.0, m
    assert m["clips_held_every_start"] == 1.0
    with pytest.raises(ValueError, match="starts"):
        track_clips(small_tracker, lib, starts=0)


def test_normal_policy_starts_as_pd_with_the_given_std():
    """The "normal" distribution's mean head starts at zero (mean action 0 = PD on the
    reference) and its std at init_noise_std; the deterministic action is 0 for any input."""
    import jax
    import jax.numpy as jnp

    from envs.tracking import OBS_SIZE
    from envs import humanoid as H
    from humanx_jax import policy as P

    nets = P.make_networks(OBS_SIZE, H.NUM_ACTUATORS, (16,), (16,), True, "normal", 0.3)
    params = P.init_params(nets, OBS_SIZE, jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, OBS_SIZE)) * 3.0
    mean, std = nets.policy_network.apply(params[0], params[1], obs)
    np.testing.assert_array_equal(np.asarray(mean), 0.0)
    np.testing.assert_allclose(np.asarray(std), 0.3, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(P.act(nets, params, obs)), 0.0)
    # the rest of the network is initialised as usual (the gradient reaches the mean head)
    g = jax.grad(lambda p: jnp.sum(nets.policy_network.apply(params[0], p, obs)[0]
                                   * obs[:, :63]))(params[1])
    assert any(float(jnp.abs(x).max()) > 0 for x in jax.tree_util.tree_leaves(g))


def test_evaluate_trackers_of_different_architectures(small_tracker, tmp_path):
    """eval.tracking.evaluate shares a compiled rollout only between trackers of one
    architecture: a [16] tracker and a [32, 32] zero-policy tracker on one set both run (the
    second used to be fed to the first one's compiled network), and the zero policy, PD on a
    standing reference, keeps every clip."""
    import sys

    sys.path.insert(0, str(REPO / "tests"))
    from physics_utils import random_tracker

    from envs import motion_lib as ML
    from envs import tracking as TR
    from eval.tracking import evaluate
    from humanx_jax.policy import load_tracker

    zero = load_tracker(random_tracker(tmp_path / "zero", zero_policy=True,
                                       env=TR.EnvConfig(reset_kinematics=False)))
    lib = ML.from_motions([ML.standing_motion(12)])
    res = evaluate({"small": small_tracker, "zero": zero}, {"stand": (lib, {})}, max_frames=12)
    assert set(res) == {"small", "zero"}
    assert res["zero"]["stand"]["success_rate"] == 1.0
    assert np.isfinite(res["small"]["stand"]["mpjpe_g_all"])


def test_truncate_metrics_drops_rows_past_the_checkpoint(tmp_path):
    """A chunk killed mid-epoch logged rows past its last checkpoint; resuming drops them (and a
    line the kill cut short) so the redone steps are not repeated in the curves."""
    from train.tracker import truncate_metrics

    f = tmp_path / "metrics.jsonl"
    rows = [{"env_steps": s, "eval/episode_reward": 1.0} for s in (0, 320, 480, 640)]
    f.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"env_steps": 8')
    assert truncate_metrics(f, 320) == 3
    assert [json.loads(x)["env_steps"] for x in f.read_text().splitlines()] == [0, 320]
    assert truncate_metrics(f, 320) == 0                       # nothing past it any more
    assert truncate_metrics(tmp_path / "absent.jsonl", 0) == 0


def test_resume_without_a_matching_optimizer_state_says_so(tmp_path, capsys):
    """A checkpoint with no optimiser state of its step (a run from before it was saved, or a
    kill between the two writes) resumes with fresh Adam moments and says so."""
    from humanx_jax import checkpoint as ckpt
    from train.tracker import _optimizer_state

    folder = tmp_path / "optimizer"
    assert _optimizer_state(folder, 320, progress=True) is None
    assert "no optimiser state for step 320" in capsys.readouterr().out
    ckpt.save(folder, 640, {"leaves": [np.int32(7), np.ones(3, np.float32)]},
              {"kind": "ppo_optimizer", "env_steps": 640}, max_to_keep=1)
    assert _optimizer_state(folder, 320, progress=False) is None           # newer than the ckpt
    got = _optimizer_state(folder, 640, progress=False)
    assert int(got[0]) == 7 and np.array_equal(got[1], np.ones(3, np.float32))

"""The H1 tracking env (envs/h1_tracking.py) and its PPO wiring (tracker.robot=h1).

Real MJX and real Brax PPO on tiny configurations; every program compiled at XLA optimisation
level 0 (one compile per shape). Reads Unitree's MJCF (../shared/models/unitree_h1, $HUMANX_H1_DIR or the
meshless copy envs/unitree_h1).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import h1

try:
    h1.model_dir()
except FileNotFoundError as e:  # pragma: no cover - the shared folder is there in CI
    pytest.skip(f"no H1 model: {e}", allow_module_level=True)

from envs import h1_tracking as HT  # noqa: E402
from envs import retarget as RT  # noqa: E402
from envs import tracking as TR  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
OPT0 = {"xla_backend_optimization_level": "0"}
START = 10


@pytest.fixture(scope="module")
def clips():
    from humanx_jax.data import synth

    return synth.generate_dataset(3, 0)


@pytest.fixture(scope="module")
def lib(clips):
    """Two two-person clips and one single-person clip (the third clip's reactor alone)."""
    from humanx_jax.motion import Motion

    solo = Motion(joints=clips[2].reactor.joints, name="solo")
    return HT.build([c.reactor.joints for c in clips[:2]] + [solo.joints],
                    [c.actor.joints for c in clips[:2]] + [None], ["a", "b", "solo"])


@pytest.fixture(scope="module")
def env(lib):
    return HT.H1TrackingEnv(lib, TR.EnvConfig(mismatch_prob=0.0, actor_noise_std=0.0))


@pytest.fixture(scope="module")
def compiled(env):
    reset = jax.jit(env.reset_to).lower(jax.random.PRNGKey(0), 0, START).compile(OPT0)
    s = reset(jax.random.PRNGKey(0), 0, START)
    step = jax.jit(env.step).lower(s, jnp.zeros(HT.ACTION_SIZE)).compile(OPT0)
    return reset, step


def test_library_shapes_and_save(lib, clips, tmp_path):
    n = [len(c.reactor.joints) for c in clips]
    F = sum(n)
    assert np.asarray(lib.lengths).tolist() == n and lib.num_frames == F
    assert np.asarray(lib.offsets).tolist() == [0, n[0], n[0] + n[1]]
    for name, shape in (("qpos", (F, 26)), ("qvel", (F, 25)), ("keypoints", (F, 13, 3)),
                        ("key_quats", (F, 13, 4)), ("key_vel", (F, 13, 3)),
                        ("key_angvel", (F, 13, 3)), ("error", (F,)), ("actor", (F, 22, 3)),
                        ("pred_actor", (F, 22, 3)), ("clip_of_frame", (F,))):
        a = np.asarray(getattr(lib, name))
        assert a.shape == shape and np.all(np.isfinite(a)), (name, a.shape)
    assert np.asarray(lib.present).tolist() == [True, True, False]
    kin = RT.default_kinematics()
    assert RT.limit_violations(kin, np.asarray(lib.qpos)) == 0
    assert float(np.mean(lib.error)) < 0.03                   # built-in clips: ~1 cm
    # keypoints are the FK of qpos; the solo clip's actor is the absent stand-in, 100 m away
    np.testing.assert_allclose(np.asarray(RT.keypoints_from_qpos(kin, lib.qpos[:5])),
                               np.asarray(lib.keypoints[:5]), atol=1e-4)
    far = np.linalg.norm(np.asarray(lib.actor)[n[0] + n[1]:, 0, :2], axis=-1)
    assert np.all(far > 90.0)
    # the actor moved with the scene: its distance to the reactor's pelvis scaled like the path
    k = HT.scene_factor(clips[0].reactor.joints)
    a_h, r_h = clips[0].actor.joints, clips[0].reactor.joints
    d_h = np.linalg.norm(a_h[:, 0, :2] - r_h[:, 0, :2], axis=-1)
    d_r = np.linalg.norm(np.asarray(lib.actor[:n[0], 0, :2] - lib.keypoints[:n[0], 0, :2]), axis=-1)
    assert 0.6 < k < 1.1 and abs(np.median(d_r) - k * np.median(d_h)) < 0.1, (k, d_r, d_h)
    HT.save_lib(lib, tmp_path / "h1.npz")
    back = HT.load_lib(tmp_path / "h1.npz")
    np.testing.assert_array_equal(np.asarray(back.qpos), np.asarray(lib.qpos))
    assert back.names == lib.names
    sub = HT.select(lib, [2, 0])
    assert np.asarray(sub.lengths).tolist() == [n[2], n[0]] and sub.names == ("solo", "a")
    np.testing.assert_array_equal(np.asarray(sub.qpos[:n[2]]), np.asarray(lib.qpos[F - n[2]:]))


def test_reset_step_obs_and_reward_on_reference(env, compiled):
    """The robot placed on the reference and given the reference's hinge targets (action 0):
    a finite observation of the documented size and nearly the maximum reward (1)."""
    reset, step = compiled
    assert env.observation_size == HT.OBS_SIZE == 578 and env.action_size == 19
    assert max(s.stop for s in HT.OBS_SLICES.values()) == HT.OBS_SIZE
    s = reset(jax.random.PRNGKey(0), 0, START)
    assert s.obs.shape == (HT.OBS_SIZE,) and bool(jnp.all(jnp.isfinite(s.obs)))
    assert abs(float(s.obs[HT.OBS_SLICES["actor_present"]][0]) - 1.0) < 1e-6
    assert float(s.metrics["tracking_error_mm"]) < 1.0        # on the reference
    s1 = step(s, jnp.zeros(HT.ACTION_SIZE))
    assert s1.obs.shape == (HT.OBS_SIZE,) and bool(jnp.all(jnp.isfinite(s1.obs)))
    assert float(s1.reward) > 0.95 and float(s1.metrics["r_phc"]) > 0.95, s1.metrics
    assert float(s1.metrics["w"]) < 1e-6 and float(s1.done) == 0.0
    assert int(s1.info["t"]) == START + 1
    # actions are residuals inside the joint ranges
    ctrl = env.control(s.pipeline_state, HT.frame(env.lib, 0, START + 1), 10 * jnp.ones(19))
    assert bool(jnp.all(ctrl <= env.upper + 1e-6)) and bool(jnp.all(ctrl >= env.lower - 1e-6))


def test_termination_far_from_reference(compiled):
    reset, step = compiled
    s = reset(jax.random.PRNGKey(0), 0, START)
    d = s.pipeline_state
    s = s.replace(pipeline_state=d.replace(qpos=d.qpos.at[0].add(1.0)))   # 1 m off the ref
    s1 = step(s, jnp.zeros(HT.ACTION_SIZE))
    assert float(s1.done) == 1.0 and float(s1.metrics["fail"]) == 1.0
    assert float(s1.metrics["tracking_error_mm"]) > 800.0
    # restart_on_done: the next episode starts where this one did
    assert int(s1.info["t"]) == START


def test_failed_rule_on_keypoints():
    ref = jnp.zeros((13, 3))
    one = ref.at[3, 2].set(0.3)                                 # one keypoint 0.3 m off
    assert bool(TR.failed(one, ref, TR.EnvConfig()))           # training: any keypoint > 0.25
    assert not bool(TR.failed(one, ref, TR.EnvConfig(eval_mode=True)))   # eval: mean <= 0.5
    assert bool(TR.failed(ref + 0.6, ref, TR.EnvConfig(eval_mode=True)))


def test_actor_aware_weight_acts(env, lib):
    """An actor that moves unlike the plan's prediction turns w on, and the reward moves from
    the imitation term to the default-pose and root-distance terms."""
    fr = HT.frame(lib, 0, START)
    sim = TR.Kinematics(fr.keypoints, fr.key_quats, fr.key_vel, fr.key_angvel)

    @jax.jit
    def terms(real, pred, actor_root):
        return HT.reward_terms(sim, fr.qpos, fr, real, pred, actor_root, jnp.array(True),
                               jnp.zeros(()), env.stand_rel, env.cfg)

    real = fr.actor
    r0, p0 = terms(real, real, real[0])
    assert float(p0["w"]) < 1e-6 and abs(float(r0) - float(p0["r_phc"])) < 1e-6
    flipped = 2.0 * real[0] - real                           # the pose mirrored through its pelvis
    r1, p1 = terms(real, flipped, real[0])
    w = float(p1["w"])
    assert w > 0.5, w
    want = (1 - w) * float(p1["r_phc"]) + w * (float(p1["r_default"]) + float(p1["r_root"]))
    assert abs(float(r1) - want) < 1e-5
    # the actor on the robot's pelvis: the root penalty at its full -1
    _, p2 = terms(real, flipped, fr.keypoints[0])
    assert float(p2["r_root"]) < -0.99


def test_config_rejects_smpl_only_settings(lib):
    with pytest.raises(ValueError, match="not supported by the H1 env"):
        HT.H1TrackingEnv(lib, TR.EnvConfig(collide_prob=0.5))


def test_pelvis_assist_holds_the_robot_on_the_reference(lib, compiled):
    """root_assist (training only, the SMPL env's curriculum): a soft weld of the pelvis to a
    mocap body that follows the reference's root. Under action 0 (PD on the reference) the
    assisted robot's pelvis stays on the reference (~16 mm over 15 steps at root_assist 10),
    the free one drifts off (up to ~120 mm)."""
    env_a = HT.H1TrackingEnv(lib, TR.EnvConfig(mismatch_prob=0.0, actor_noise_std=0.0,
                                               root_assist=10.0))
    assert env_a.mj_model.neq == 1 and env_a.mj_model.nmocap == 1
    key, zero = jax.random.PRNGKey(0), jnp.zeros(HT.ACTION_SIZE)
    reset_a = jax.jit(env_a.reset_to).lower(key, 0, START).compile(OPT0)
    s_a = reset_a(key, 0, START)
    step_a = jax.jit(env_a.step).lower(s_a, zero).compile(OPT0)
    reset, step = compiled
    s = reset(key, 0, START)
    ref_q = np.asarray(lib.qpos)[int(lib.offsets[0]):]

    def root_mm(st):    # pelvis position against the reference frame it tracks now
        return 1000.0 * float(np.linalg.norm(np.asarray(st.pipeline_state.qpos[:3])
                                             - ref_q[int(st.info["t"]), :3]))

    free, held, kp_free, kp_held = [], [], [], []
    for _ in range(15):
        s, s_a = step(s, zero), step_a(s_a, zero)
        free.append(root_mm(s))
        held.append(root_mm(s_a))
        kp_free.append(float(s.metrics["tracking_error_mm"]))
        kp_held.append(float(s_a.metrics["tracking_error_mm"]))
    assert np.all(np.isfinite(held)), held
    assert np.mean(held) < 0.5 * np.mean(free), (held, free)
    assert np.mean(kp_held) < np.mean(kp_free), (kp_held, kp_free)


@pytest.mark.timeout(900)
def test_h1_campaign_chunk_trains_evaluates_and_mines(tmp_path):
    """One chunk of ``humanx train campaign`` for the H1 (tiny config, tracker.robot=h1, real
    Brax PPO for 320 env steps: one epoch, under the stage's pelvis assist): a checkpoint of the
    robot's sizes that loads as a tracker and acts, the training-episode rows (Brax's host
    callback) every half epoch, the held-out evaluation on the retargeted val clips at both
    assist levels with issue 28's within-80-mm share, hard-negative weights over the training
    clips, and the schedule's next stage."""
    code = textwrap.dedent(f"""
        import json
        import numpy as np
        from humanx_jax.config import load_config, to_dict
        from humanx_jax import policy as P
        from train.campaign import run_campaign
        from train.tracker import build_libraries
        over = ["tracker.robot=h1", "tracker.synthetic_clips=12", "tracker.total_steps=320",
                "tracker.epoch_steps=320", "data.cache_dir={tmp_path / 'cache'}"]
        cfg = load_config("tiny", over)
        assert to_dict(cfg)["tracker"]["robot"] == "h1"
        assert "robot" not in to_dict(load_config("tiny"))["tracker"]   # hashes unchanged
        run = {str(tmp_path / 'run')!r}
        rows = run_campaign(run, "tiny", over, levels=(0.5, 0.0), stage_steps=320, hold=0.0,
                            chunks=1, chunk_seconds=1e9, eval_frames=8, mine=True,
                            test_clips=2, progress=False)
        (row,) = rows
        assert row["env_steps"] == 320 and row["assist"] == 0.5, row
        t = P.load_tracker(run + "/checkpoints")
        assert t.meta["obs_size"] == 578 and t.meta["action_size"] == 19, t.meta
        assert t.meta["libraries"]["robot"] == "h1"
        # trained under the stage's assist; a loaded tracker runs unassisted
        assert t.meta["env"]["root_assist"] == 0.5 and t.env_config["root_assist"] == 0.0
        a = np.asarray(t.act(t.params, np.zeros((2, 578), np.float32)))
        assert a.shape == (2, 19) and np.all(np.isfinite(a)), a
        every = [json.loads(x) for x in open(run + "/metrics.jsonl")]
        train = [r for r in every if "episode/length" in r]
        assert sorted(r["env_steps"] for r in train) == [160, 320], train
        assert all(1.0 <= r["episode/length"] <= r["episode_length_cap"] for r in train), train
        for ev in (row["eval_unassisted"], row["eval_assisted"]):
            val = ev["h1_synthetic_val"]
            assert 0.0 <= val["within_80mm"] <= val["success"] <= 1.0, ev
            assert ev["mean_success"] == val["within_80mm"], ev     # the H1's bar gates --hold
        train_lib, _, _ = build_libraries(cfg, 1.0)
        w = np.load(run + "/clip_weights.npy")
        assert w.shape == (train_lib.num_clips,) and set(np.unique(w)) <= {{1.0, 4.0}}, w
        assert abs(np.mean(w == 4.0) - row["mined_failure_rate"]) < 1e-6, (w, row)
        state = json.load(open(run + "/campaign.json"))
        assert state == {{"stage": 1, "stage_start_steps": 320, "chunks": 1}}, state
        print("OK", row["eval_unassisted"])
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO),
               XLA_FLAGS=os.environ["HUMANX_TEST_XLA_FLAGS_OPT0"])   # quicker compiles
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=880)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "OK" in res.stdout


def test_track_clips_evaluates_an_h1_tracker(lib):
    """eval.tracking on retargeted clips: a fresh H1 policy (zero-mean "normal" head: action 0,
    PD on the reference's hinges) rolled out from frame 0 on every clip at once. The reference
    is the library's keypoints frame by frame, the robot starts on it, and the metrics are over
    the 13 keypoints, with issue 28's tracked-within-80-mm share; an SMPL-sized tracker is
    refused."""
    from eval.tracking import track_clips, tracker_body, tracking_metrics
    from humanx_jax import policy as P

    nets = P.make_networks(HT.OBS_SIZE, HT.ACTION_SIZE, (16,), (16,), distribution="normal",
                           init_noise_std=0.3)
    meta = dict(obs_size=HT.OBS_SIZE, action_size=HT.ACTION_SIZE, policy_hidden=[16],
                value_hidden=[16], distribution="normal", env={}, libraries={"robot": "h1"})
    trk = P.Tracker(nets, P.init_params(nets, HT.OBS_SIZE, jax.random.PRNGKey(0)), meta)
    assert tracker_body(trk) == "h1"
    T = 12
    roll = track_clips(trk, lib, max_frames=T)
    assert roll["body"] == "h1" and roll["sim"].shape == (3, T, RT.NUM_KEYPOINTS, 3)
    off = np.asarray(lib.offsets)
    for c in range(3):
        np.testing.assert_allclose(roll["ref"][c], np.asarray(lib.keypoints)[off[c]:off[c] + T],
                                   atol=1e-6)
    start = np.linalg.norm(roll["sim"][:, 0] - roll["ref"][:, 0], axis=-1).mean()
    assert start < 1e-3, start
    m = tracking_metrics(roll)
    assert m["clips"] == 3 and "iv_cm3" not in m
    per = m["per_clip"]
    assert all(r["frames"] == T for r in per if r["success"]), per
    err = [r["mpjpe_g"] for r in per]
    assert all(0.0 < e < 150.0 for e in err), err      # action 0 drifts a few mm per step
    want = sum(r["success"] and r["mpjpe_g"] <= 80.0 for r in per) / 3
    assert m["success_within_80mm"] == pytest.approx(want)
    smpl = P.Tracker(nets, trk.params, dict(meta, obs_size=TR.OBS_SIZE, libraries={}))
    with pytest.raises(ValueError, match="observations"):
        track_clips(smpl, lib, max_frames=T)


def test_batched_step_runs_on_the_cpu():
    """128 H1 envs stepped at once on the CPU finish. With MJX's dense mass-matrix factorisation
    (its default for the H1's 25 dofs) jaxlib's batched LAPACK Cholesky deadlocked the 2-core
    machine's thread pool here every time (benchmarks/NOTES.md, session 22), so on the CPU the
    env's model factorises the sparse way; GPUs keep the dense default."""
    import mujoco

    cfg = TR.EnvConfig()
    assert HT.sim_model(cfg, backend="cpu").opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE
    assert HT.sim_model(cfg, backend="gpu").opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO
    code = textwrap.dedent("""
        import jax, jax.numpy as jnp
        from humanx_jax.data import synth
        from envs import h1_tracking as HT, tracking as TR
        c = synth.generate_dataset(1, 0)[0]
        env = HT.H1TrackingEnv(HT.build([c.reactor.joints[:60]], [c.actor.joints[:60]], ["a"]),
                               TR.EnvConfig())
        n = 128
        s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
        step = jax.jit(jax.vmap(env.step))
        for _ in range(3):
            s = step(s, jnp.zeros((n, HT.ACTION_SIZE)))
        jax.block_until_ready(s)
        print("OK", float(s.metrics["tracking_error_mm"].mean()))
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO),
               XLA_FLAGS=os.environ["HUMANX_TEST_XLA_FLAGS_OPT0"])
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0 and "OK" in res.stdout, res.stdout[-2000:] + res.stderr[-2000:]

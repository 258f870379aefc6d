"""envs/motion_lib.py and envs/tracking.py: motion library look-ups, reward pieces against hand
computations, and the real MJX tracking env (one env compiled once per module, XLA CPU opt
level 0). Brax PPO on this env: tests/test_train_tracker.py::test_train_chunks_and_resume."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import humanoid as H
from envs import motion_lib as ML
from envs import tracking as T
from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.motion import Interaction, Motion, MotionFormatError

OPT0 = {"xla_backend_optimization_level": "0"}


def _standing_pair(n=90, gap=1.5):
    """Reactor standing at the origin facing +X, actor standing ``gap`` m in front facing it."""
    reactor = ML.standing_motion(n)
    actor = ML.standing_motion(n, root_xy=(gap, 0.0), yaw=np.pi)
    return Interaction(actor=actor, reactor=reactor, name="standing_pair")


def _walking_motion(n=40, speed=1.0):
    """Standing pose sliding along +X at ``speed`` m/s, yawing slowly (a single-person clip)."""
    m = ML.standing_motion(n)
    t = np.arange(n) / 30.0
    rot = m.rotations.copy()
    yaw = 0.3 * t
    rot[:, 0] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
    root = np.stack([speed * t, 0 * t, np.full(n, H.standing_root_height())], -1)
    pos, _ = S.forward_kinematics(rot, root.astype(np.float32), S.rest_offsets())
    return Motion(joints=np.asarray(pos), rotations=rot, name="walk")


@pytest.fixture(scope="module")
def lib():
    from humanx_jax.data.synth import generate_clip
    clip = generate_clip("handshake", 3)
    return ML.concatenate([ML.from_interactions([_standing_pair(), clip]),
                           ML.from_motions([_walking_motion()])])


# reset_kinematics=False: no mjx.kinematics in the reset graph (~10 s less compile); placement
# and velocities are checked with CPU MuJoCo below.
CFG = T.EnvConfig(actor_noise_std=0.0, mismatch_prob=0.0, reset_kinematics=False)


@pytest.fixture(scope="module")
def env(lib):
    e = T.TrackingEnv(lib, CFG)
    key = jax.random.PRNGKey(0)
    reset_to = jax.jit(e.reset_to).lower(key, jnp.int32(0), jnp.int32(0)).compile(OPT0)
    s0 = reset_to(key, jnp.int32(0), jnp.int32(0))
    step = jax.jit(e.step).lower(s0, jnp.zeros(e.action_size)).compile(OPT0)
    return e, reset_to, step


# --------------------------------------------------------------------------------------------
# motion library
def test_motion_lib_layout_and_lookups(lib):
    assert lib.num_clips == 3
    lengths = np.asarray(lib.lengths)
    assert lengths[0] == 90 and lengths[2] == 40 and lengths[1] > 100
    np.testing.assert_array_equal(np.asarray(lib.offsets), [0, 90, 90 + lengths[1]])
    assert lib.num_frames == lengths.sum()
    np.testing.assert_array_equal(np.asarray(lib.present), [True, True, False])
    for k in ("joints", "joint_vel", "joint_angvel", "actor", "pred_actor"):
        assert getattr(lib, k).shape == (lib.num_frames, 22, 3), k
    assert lib.local_quats.shape == lib.global_quats.shape == (lib.num_frames, 22, 4)
    assert lib.hinge_vel.shape == (lib.num_frames, 63)
    # predicted actor defaults to the real one; absent actor far away (100 m)
    np.testing.assert_array_equal(np.asarray(lib.pred_actor), np.asarray(lib.actor))
    absent = np.asarray(ML.frame(lib, 2, 5).actor)
    assert np.all(np.linalg.norm(absent[:, :2], axis=-1) > 99.0)
    assert not bool(ML.frame(lib, 2, 5).present) and bool(ML.frame(lib, 1, 5).present)
    # frame clamps at the clip's ends and never reads a neighbouring clip
    f_end = jax.jit(lambda c, t: ML.frame(lib, c, t).joints)
    np.testing.assert_array_equal(np.asarray(f_end(1, 10_000)),
                                  np.asarray(lib.joints[90 + lengths[1] - 1]))
    np.testing.assert_array_equal(np.asarray(f_end(2, -3)), np.asarray(lib.joints[90 + lengths[1]]))
    # sample: in range, covers every clip
    cs, ts = jax.vmap(lambda k: ML.sample(lib, k))(jax.random.split(jax.random.PRNGKey(1), 300))
    cs, ts = np.asarray(cs), np.asarray(ts)
    assert set(cs.tolist()) == {0, 1, 2}
    assert np.all(ts >= 0) and np.all(ts < lengths[cs] - 1 + 1e-9)
    # by_frames: clips in proportion to their length (2000 draws, 3 sigma)
    cs = np.asarray(jax.vmap(lambda k: ML.sample(lib, k, 1, True)[0])(
        jax.random.split(jax.random.PRNGKey(2), 2000)))
    share = np.bincount(cs, minlength=3) / len(cs)
    want = np.asarray(lengths) / np.sum(lengths)
    assert np.all(np.abs(share - want) < 3 * np.sqrt(want * (1 - want) / len(cs))), (share, want)
    # solo_share: clip 2 (no actor) drawn 3 times in 4, clips 0 and 1 by length in the rest
    draw = jax.jit(jax.vmap(lambda k, lb: ML.sample(lb, k, 1, True, 0.75)[0], (0, None)))
    cs = np.asarray(draw(jax.random.split(jax.random.PRNGKey(3), 4000), lib))
    share = np.bincount(cs, minlength=3) / len(cs)
    duo = np.asarray(lengths[:2], float) / np.sum(lengths[:2])
    want = np.array([0.25 * duo[0], 0.25 * duo[1], 0.75])
    assert np.all(np.abs(share - want) < 3 * np.sqrt(want * (1 - want) / len(cs))), (share, want)
    # a group without clips is never drawn (libraries of two-person clips only, solo clips only)
    duo_lib = ML.from_interactions([_standing_pair(), _standing_pair(60)])
    cs = np.asarray(draw(jax.random.split(jax.random.PRNGKey(4), 200), duo_lib))
    assert set(cs.tolist()) == {0, 1}, np.bincount(cs)
    solo_lib = ML.from_motions([_walking_motion(), _walking_motion(50)])
    cs = np.asarray(draw(jax.random.split(jax.random.PRNGKey(5), 200), solo_lib))
    assert set(cs.tolist()) == {0, 1}, np.bincount(cs)
    with pytest.raises(ValueError, match="solo_share"):
        T.EnvConfig(solo_share=1.5)
    # the reference is the model's FK: the standing clip has its soles (toe joints) on z = 0
    np.testing.assert_allclose(np.asarray(lib.joints[0, [10, 11], 2]), 0.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(ML.lowest_sole_z(lib.joints[:1], lib.global_quats[:1],
                                                           1.0)), 0.0, atol=1e-5)


def test_collision_course_puts_another_actor_in_the_way(lib):
    """Clip 0 (standing at the origin facing +X) gets clip 1's actor, pelvis 0.3 m in front of
    the reference pelvis on the ground (+X), its pose and heights unchanged; clip 1 gets clip 0's
    actor (cyclic); the clip without an actor and every predicted actor stay as they were."""
    col = ML.collision_course(lib, gap=0.3)
    o, n = np.asarray(lib.offsets), np.asarray(lib.lengths)
    new, old = np.asarray(col.actor), np.asarray(lib.actor)
    ref = np.asarray(lib.joints)
    t = np.arange(n[0])
    donor = old[o[1] + t]                                              # clip 1 is longer than 0
    np.testing.assert_allclose(new[t] - new[t, :1], donor - donor[:, :1], atol=1e-5)
    np.testing.assert_allclose(new[t, :, 2], donor[:, :, 2], atol=1e-6)
    np.testing.assert_allclose(new[t, 0, :2], ref[t, 0, :2] + [0.3, 0.0], atol=1e-4)
    # clip 1 borrows clip 0's (90 frames) actor, holding its last frame past frame 89
    r1 = o[1] + np.arange(n[1])
    donor1 = old[np.minimum(np.arange(n[1]), n[0] - 1)]
    np.testing.assert_allclose(new[r1] - new[r1, :1], donor1 - donor1[:, :1], atol=1e-5)
    gap1 = np.linalg.norm((new[r1, 0] - ref[r1, 0])[:, :2], axis=-1)
    np.testing.assert_allclose(gap1, 0.3, atol=1e-4)
    r2 = o[2] + np.arange(n[2])
    np.testing.assert_array_equal(new[r2], old[r2])
    np.testing.assert_array_equal(np.asarray(col.pred_actor), np.asarray(lib.pred_actor))
    one = ML.from_interactions([_standing_pair()])
    with pytest.raises(ValueError, match=">= 2 clips with an actor"):
        ML.collision_course(one)


def test_motion_lib_velocities(lib):
    # walking clip: 1 m/s along +X, yaw rate 0.3 rad/s about +Z
    o = int(lib.offsets[2])
    np.testing.assert_allclose(np.asarray(lib.root_vel[o:o + 39]), [[1.0, 0, 0]] * 39, atol=1e-3)
    np.testing.assert_allclose(np.asarray(lib.root_angvel_local[o:o + 39]), [[0, 0, 0.3]] * 39,
                               atol=1e-3)
    np.testing.assert_allclose(np.asarray(lib.joint_angvel[o + 3]), [[0, 0, 0.3]] * 22, atol=1e-3)
    # hinge velocities zero (the pose does not change), last frame repeats the previous one
    np.testing.assert_allclose(np.asarray(lib.hinge_vel[o:o + 40]), 0.0, atol=1e-3)
    np.testing.assert_array_equal(np.asarray(lib.root_vel[o + 39]),
                                  np.asarray(lib.root_vel[o + 38]))
    # a moving clip whose length is not a bucket length (the library pads it to one to compile
    # once per bucket): the same velocities as humanoid.hinge_velocities on the clip alone
    o1, n1 = int(lib.offsets[1]), int(lib.lengths[1])
    assert n1 & (n1 - 1)                                   # not a power of two: padded
    hinge = np.asarray(H.hinge_targets(np.asarray(lib.local_quats[o1:o1 + n1])))
    want = np.asarray(H.hinge_velocities(hinge, 30.0))
    assert np.abs(want).max() > 0.1                        # the pose does move
    np.testing.assert_allclose(np.asarray(lib.hinge_vel[o1:o1 + n1]), want, atol=1e-4)
    # joint velocity is the finite difference of the joints
    np.testing.assert_allclose(np.asarray(lib.joint_vel[o + 5]),
                               30.0 * np.asarray(lib.joints[o + 6] - lib.joints[o + 5]), atol=1e-4)


def test_motion_lib_bad_input_and_planner_actor():
    pair = _standing_pair(10)
    pred = pair.actor.joints + np.array([0.0, 0.5, 0.0], np.float32)
    lb = ML.from_interactions([pair], predicted_actors=[pred])
    np.testing.assert_allclose(np.asarray(lb.pred_actor), pred, atol=1e-6)
    with pytest.raises(MotionFormatError, match="motion_lib.py.*1 frame"):
        ML.from_motions([ML.standing_motion(1)])
    bad = ML.standing_motion(10)
    bad.rotations[7, 3] = np.nan
    with pytest.raises(MotionFormatError, match="motion_lib.py.*'standing'.*frame 7"):
        ML.from_motions([bad])
    m = ML.standing_motion(10)
    m.fps = 60.0
    with pytest.raises(MotionFormatError, match="60.0 fps"):
        ML.from_motions([m])
    with pytest.raises(ValueError, match="predicted actors"):
        ML.from_interactions([pair], predicted_actors=[pred, pred])
    # scene retargeting: a reactor of scale 0.9 on a scale-1 model scales its trajectory
    small = Interaction(actor=ML.standing_motion(5, 0.9, (1.0, 0.0), np.pi),
                        reactor=ML.standing_motion(5, 0.9, (0.45, 0.0)), name="small")
    ls = ML.from_interactions([small], scale=1.0)
    np.testing.assert_allclose(np.asarray(ls.joints[0, 0]), [0.5, 0.0, H.standing_root_height()],
                               atol=1e-5)
    np.testing.assert_allclose(np.asarray(ls.actor[0, 0, 0]), 1.0 / 0.9, atol=1e-5)


def test_level_feet_flattens_a_tilted_planted_sole():
    """A standing clip whose ankles are pitched 20 deg toes-up (what IK of a capture with a
    higher toe joint gives) gets its soles flat again; a flat clip is left unchanged."""
    m = ML.standing_motion(20)
    kernel = ML._kinematics_kernel(1.0)
    root = m.joints[:, 0]
    rot0, pos0, glob0 = kernel(m.rotations, root)[:3]
    assert not ML.level_feet(np.asarray(rot0), np.asarray(pos0), np.asarray(glob0))[1]
    tilt = np.asarray(R.axis_angle_to_quat(jnp.array([0.0, -np.deg2rad(20.0), 0.0])))
    rot = m.rotations.copy()
    for a in ML.ANKLES:
        rot[:, a] = np.asarray(R.quat_mul(rot[:, a], np.broadcast_to(tilt, rot[:, a].shape)))
    _, pos, glob = kernel(rot, root)[:3]
    fixed, changed = ML.level_feet(rot, np.asarray(pos), np.asarray(glob))
    assert changed
    _, pos1, glob1 = kernel(fixed, root)[:3]
    up = np.asarray(R.quat_rotate(glob1[:, list(ML.ANKLES)], jnp.array([0.0, 0.0, 1.0])))
    np.testing.assert_allclose(up, np.broadcast_to([0.0, 0.0, 1.0], up.shape), atol=1e-4)
    # the whole pose equals the untilted clip's: toes back on the floor
    np.testing.assert_allclose(np.asarray(pos1), np.asarray(pos0), atol=1e-4)


CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


def test_motion_lib_from_a_real_cmu_capture():
    path = CMU / "iclone" / "002_01.bvh"
    if not path.exists():
        pytest.skip(f"CMU captures not found at {CMU}")
    from humanx_jax.data.bvh import load_bvh
    m = load_bvh(path)
    lb = ML.from_motions([m])
    assert lb.num_frames == m.num_frames and not bool(lb.present[0])
    j = np.asarray(lb.joints)
    assert np.all(np.isfinite(j)) and np.all(np.isfinite(np.asarray(lb.joint_vel)))
    # retargeted onto the model's legs: pelvis at about the model's standing height, the feet
    # on the floor (lowest toe joint ~0 in most frames), a walking pace
    assert abs(np.median(j[:, 0, 2]) - H.standing_root_height()) < 0.1
    # on the floor by the model's own foot boxes: their lowest corner on z = 0 in the
    # 10th-percentile frame (the capture's ankles sit lower over the toes than the model's, so
    # toe-joint flooring left the heels 2-9 cm under the floor and PD tracking dragged them)
    sole = np.asarray(ML.lowest_sole_z(lb.joints, lb.global_quats, 1.0))
    assert abs(np.percentile(sole, 10)) < 1e-4 and np.median(sole) < 0.05
    # level_feet: the capture's toe joint sits higher over its ankle than the model's, so IK
    # pitched the soles toes-up and the toes floated ~5 cm; levelled, the lower toe joint is
    # near the floor (the model's planted toe joint is at z = 0) in most frames
    toe = j[:, [10, 11], 2].min(-1)
    assert np.median(toe) < 0.02 and np.percentile(toe, 10) > -0.01
    speed = np.linalg.norm(np.asarray(lb.root_vel)[:, :2], axis=-1).mean()
    assert 0.5 < speed < 2.5, speed
    # the reference's pose follows the capture's (IK rotations): heading agrees
    yaw_ref = np.asarray(S.heading_yaw(j))
    yaw_cap = np.asarray(S.heading_yaw(m.joints))
    assert np.abs(np.angle(np.exp(1j * (yaw_ref - yaw_cap)))).max() < 0.2


# --------------------------------------------------------------------------------------------
# reward pieces (pure functions, hand-computed)
def _frame_of(lib, c, t):
    return ML.frame(lib, c, t)


def _sim_like(fr):
    return T.Kinematics(fr.joints, fr.global_quats, fr.joint_vel, fr.joint_angvel)


def test_phc_reward_known_values(lib):
    fr = _frame_of(lib, 1, 30)
    cfg = T.EnvConfig()
    r, err = T.phc_reward(_sim_like(fr), fr, jnp.float32(0.0), cfg)
    assert float(r) == pytest.approx(1.0, abs=1e-5)
    r, _ = T.phc_reward(_sim_like(fr), fr, jnp.float32(200.0), cfg)
    assert float(r) == pytest.approx(1.0 - 200.0 * cfg.power_weight, abs=1e-5)
    # every joint 0.1 m off: pos = 0.01 m^2 -> 0.5 e^-1
    sim = _sim_like(fr)
    sim = T.Kinematics(sim.joints + jnp.array([0.1, 0.0, 0.0]), sim.quats, sim.lin_vel, sim.ang_vel)
    r, err = T.phc_reward(sim, fr, jnp.float32(0.0), cfg)
    assert float(err["pos"]) == pytest.approx(0.01, rel=1e-4)
    assert float(r) == pytest.approx(0.5 * np.exp(-1.0) + 0.5, abs=1e-5)
    # every body rotated 0.3 rad; velocities off by 2 m/s and 3 rad/s
    dq = R.axis_angle_to_quat(jnp.array([0.0, 0.3, 0.0]))
    sim = T.Kinematics(fr.joints, R.quat_mul(jnp.broadcast_to(dq, (22, 4)), fr.global_quats),
                       fr.joint_vel + jnp.array([0.0, 2.0, 0.0]),
                       fr.joint_angvel + 3.0 / np.sqrt(3))
    r, err = T.phc_reward(sim, fr, jnp.float32(0.0), cfg)
    assert float(err["rot"]) == pytest.approx(0.09, rel=1e-3)
    assert float(err["vel"]) == pytest.approx(4.0, rel=1e-4)
    assert float(err["angvel"]) == pytest.approx(9.0, rel=1e-4)
    want = 0.5 + 0.3 * np.exp(-0.9) + 0.1 * np.exp(-0.4) + 0.1 * np.exp(-0.9)
    assert float(r) == pytest.approx(want, abs=1e-4)


def test_actor_weight_and_root_penalty():
    real = np.zeros((22, 3), np.float32)
    real[:, 0] = np.arange(22) * 0.05 + 2.0
    real[0] = [2.0, 0.0, 0.9]
    real[1:] = real[0] + np.stack([np.arange(1, 22) * 0.05, np.zeros(21), np.zeros(21)], -1)
    same = T.actor_weight(real, real, True)
    assert float(same) == pytest.approx(0.0, abs=1e-6)
    ortho = real.copy()
    ortho[1:] = real[0] + (real[1:] - real[0])[:, [1, 0, 2]]          # x -> y: orthogonal
    assert float(T.actor_weight(ortho, real, True)) == pytest.approx(0.5, abs=1e-6)
    opp = real.copy()
    opp[1:] = real[0] - (real[1:] - real[0])
    assert float(T.actor_weight(opp, real, True)) == pytest.approx(1.0, abs=1e-6)
    assert float(T.actor_weight(opp, real, False)) == 0.0              # absent actor
    # translation of the whole predicted actor does not matter (relative to its own root)
    assert float(T.actor_weight(real + 3.0, real, True)) == pytest.approx(0.0, abs=1e-6)
    # the position term (w_distance): pelvises 0.2 m apart on the ground -> 0.4 of 0.5 m;
    # height does not count; far apart -> 1 at most; the larger of the two terms
    shift = real + np.array([0.2, 0.0, 0.0], np.float32)
    assert float(T.actor_weight(shift, real, True, 0.5)) == pytest.approx(0.4, abs=1e-5)
    lift = real + np.array([0.0, 0.0, 0.3], np.float32)
    assert float(T.actor_weight(lift, real, True, 0.5)) == pytest.approx(0.0, abs=1e-6)
    assert float(T.actor_weight(real + 3.0, real, True, 0.5)) == pytest.approx(1.0)
    assert (float(T.actor_weight(opp + np.float32(0.1), real, True, 0.5))
            == pytest.approx(1.0, abs=1e-5))
    assert float(T.actor_weight(shift, real, False, 0.5)) == 0.0
    # root penalty: zero beyond 0.4 m (ground plane), linear inside, -1 at contact
    a = jnp.array([0.0, 0.0, 0.9])
    assert float(T.root_penalty(jnp.array([0.5, 0.0, 0.0]), a, True)) == 0.0
    assert float(T.root_penalty(jnp.array([0.0, 0.41, 0.9]), a, True)) == 0.0
    assert float(T.root_penalty(jnp.array([0.2, 0.0, 0.5]), a, True)) == pytest.approx(-0.5)
    assert float(T.root_penalty(a, a, True)) == pytest.approx(-1.0)
    assert float(T.root_penalty(a, a, False)) == 0.0


def test_reward_blend_and_default_pose(lib):
    cfg = T.EnvConfig()
    fr = _frame_of(lib, 0, 10)              # standing reactor, actor 1.5 m in front
    sim = _sim_like(fr)
    real = fr.actor
    # default pose at the standing reactor is the reactor itself
    dflt = T.default_pose(sim.joints[0], sim.quats[0], cfg.scale)
    np.testing.assert_allclose(np.asarray(dflt), np.asarray(fr.joints), atol=1e-5)
    r, parts = T.reward_terms(sim, fr, real, real, fr.actor[0], fr.present, 0.0, cfg)
    assert (float(parts["w"]) == pytest.approx(0.0, abs=1e-6)
            and float(r) == pytest.approx(1.0, abs=1e-5))
    # an opposite prediction: w = 1 -> reward = r_default (0.5 here) + r_root (0: 1.5 m away)
    opp = real.at[1:].set(real[0] - (real[1:] - real[0]))
    r, parts = T.reward_terms(sim, fr, real, opp, fr.actor[0], fr.present, 0.0, cfg)
    assert float(parts["w"]) == pytest.approx(1.0, abs=1e-5)
    assert float(r) == pytest.approx(0.5, abs=1e-4)
    # the actor right on the reactor's root: r_root = -1
    r, parts = T.reward_terms(sim, fr, real, opp, sim.joints[0], fr.present, 0.0, cfg)
    assert (float(parts["r_root"]) == pytest.approx(-1.0)
            and float(r) == pytest.approx(-0.5, abs=1e-4))
    # the contact proxy: reactor joints near actor bones
    assert float(T.actor_contacts(fr.joints, fr.actor, 0.1)) == 0.0
    assert float(T.actor_contacts(fr.joints, fr.joints, 0.1)) == 22.0


def test_mismatched_and_noisy_actor(lib):
    """The predicted actor under a mismatch: another clip's pose, moved in the ground plane to
    the real actor's root; actor noise has the configured std."""
    e = T.TrackingEnv.__new__(T.TrackingEnv)       # helpers only: no MJX model needed
    e.lib, e.cfg = lib, T.EnvConfig(actor_noise_std=0.05)
    fr = ML.frame(lib, 0, 10)
    info = dict(mismatch=jnp.bool_(True), pred_clip=jnp.int32(1), pred_t0=jnp.int32(50),
                start=jnp.int32(4), collide=jnp.bool_(False), gap=jnp.float32(0.3),
                angle=jnp.float32(0.0))
    pred = np.asarray(e._pred_actor(info, fr, jnp.int32(10)))
    other = np.asarray(lib.pred_actor[ML.frame_index(lib, 1, 56)])
    np.testing.assert_allclose(pred[0, :2], np.asarray(fr.actor[0, :2]), atol=1e-5)
    np.testing.assert_allclose(pred - pred[0], other - other[0], atol=1e-5)
    same = np.asarray(e._pred_actor({**info, "mismatch": jnp.bool_(False)}, fr, jnp.int32(10)))
    np.testing.assert_array_equal(same, np.asarray(fr.pred_actor))
    real, _, true = e._actor_obs(info, fr, jnp.int32(10), jax.random.PRNGKey(0))
    np.testing.assert_array_equal(np.asarray(true), np.asarray(fr.actor))
    noise = np.asarray(real - fr.actor)
    assert 0.03 < noise.std() < 0.07 and abs(noise.mean()) < 0.02


def test_collide_episode_puts_another_actor_in_the_way(lib):
    """A collide episode's real actor: the donor clip's actor (clip/time as a mismatch would
    take), its pelvis moved on the ground to ``gap`` m from the reference pelvis along the
    reference heading turned by ``angle``; the predicted actor stays the clip's own."""
    e = T.TrackingEnv.__new__(T.TrackingEnv)
    e.lib, e.cfg = lib, T.EnvConfig(actor_noise_std=0.0, collide_prob=0.5)
    fr = ML.frame(lib, 0, 10)             # standing reactor at the origin facing +X
    info = dict(mismatch=jnp.bool_(False), pred_clip=jnp.int32(1), pred_t0=jnp.int32(50),
                start=jnp.int32(4), collide=jnp.bool_(True), gap=jnp.float32(0.3),
                angle=jnp.float32(np.pi / 2))
    real, pred, true = (np.asarray(a) for a in e._actor_obs(info, fr, jnp.int32(10),
                                                            jax.random.PRNGKey(0)))
    donor = np.asarray(lib.actor[ML.frame_index(lib, 1, 56)])
    root = np.asarray(fr.joints[0])
    # facing +X turned by +90 deg about Z: the actor stands 0.3 m to the reactor's left (+Y)
    np.testing.assert_allclose(true[0, :2], root[:2] + [0.0, 0.3], atol=1e-5)
    assert true[0, 2] == pytest.approx(donor[0, 2], abs=1e-6)        # its own height
    np.testing.assert_allclose(true - true[0], donor - donor[0], atol=1e-5)
    np.testing.assert_array_equal(real, true)                          # no noise configured
    np.testing.assert_array_equal(pred, np.asarray(fr.pred_actor))
    # with the position term the weight sees the actor that is not where the plan has it
    w = T.actor_weight(jnp.asarray(pred), jnp.asarray(real), True, 0.5)
    d = np.linalg.norm((pred[0] - real[0])[:2])
    assert d > 0.5 and float(w) == pytest.approx(1.0)


def test_reset_draws_collide_episodes(lib):
    """The real reset (eager, no jit): with collide_prob 1 an episode collides exactly when its
    clip and the donor clip both have an actor, gap and angle in the configured ranges, and the
    observation's real actor is the moved one; with collide_prob 0 never."""
    for p in (1.0, 0.0):
        cfg = T.EnvConfig(actor_noise_std=0.0, reset_kinematics=False, collide_prob=p,
                          collide_gap=[0.2, 0.5], collide_angle=0.8)
        assert cfg.collide_gap == (0.2, 0.5)                           # a list from JSON -> tuple
        e = T.TrackingEnv(lib, cfg)
        seen = set()
        for seed in range(4):
            for clip in (0, 2):                                        # with / without an actor
                s = e.reset_to(jax.random.PRNGKey(seed), jnp.int32(clip), jnp.int32(3))
                i = s.info
                want = p > 0 and clip == 0 and bool(lib.present[int(i["pred_clip"])])
                assert (bool(i["collide"]) == want
                        and not (bool(i["collide"]) and bool(i["mismatch"])))
                assert 0.2 <= float(i["gap"]) <= 0.5 and abs(float(i["angle"])) <= 0.8
                if want:
                    fr = ML.frame(lib, clip, 3)
                    true = np.asarray(e._real_actor(i, fr, i["t"]))
                    d = np.linalg.norm(true[0, :2] - np.asarray(fr.joints[0, :2]))
                    assert d == pytest.approx(float(i["gap"]), abs=1e-5)
                    obs = np.asarray(s.obs[T.OBS_SLICES["actor_real"]]).reshape(21 + 1, 3)
                    # heading frame of the standing reactor facing +X is the world frame
                    np.testing.assert_allclose(obs, true - np.asarray(fr.joints[0]), atol=1e-4)
                seen.add(bool(i["collide"]))
        assert seen == ({True, False} if p > 0 else {False})


def test_reset_hides_the_actor_with_absent_prob(lib):
    """absent_prob 1: every two-person episode reads like a single-person clip (the absent
    actor 100 m away, shortened to ACTOR_OBS_RANGE, present flag 0, actor-aware weight 0 even
    with a mismatched prediction); a solo clip is unchanged; absent_prob 0 keeps the actor; the
    range is checked."""
    with pytest.raises(ValueError, match="absent_prob"):
        T.EnvConfig(absent_prob=1.5)
    far = np.asarray(ML.absent_actor(1)[0])
    stepped = False
    for p in (1.0, 0.0):
        cfg = T.EnvConfig(actor_noise_std=0.0, reset_kinematics=False, absent_prob=p,
                          collide_prob=0.5, mismatch_prob=1.0)
        e = T.TrackingEnv(lib, cfg)
        for seed in range(2 if p > 0 else 1):
            for clip in (0, 1, 2):                                     # two-person x2, solo
                s = e.reset_to(jax.random.PRNGKey(seed), jnp.int32(clip), jnp.int32(3))
                i, fr = s.info, ML.frame(lib, clip, 3)
                hidden = p > 0 and clip != 2
                assert bool(i["absent"]) == hidden
                assert (float(s.obs[T.OBS_SLICES["actor_present"]][0])
                        == float(clip != 2 and not hidden))
                if hidden:
                    assert not bool(i["collide"])                      # hidden beats collide
                    real, pred, true = (np.asarray(a) for a in e._actor_obs(i, fr, i["t"],
                                                                            jax.random.PRNGKey(1)))
                    np.testing.assert_array_equal(true, far)
                    np.testing.assert_array_equal(pred, far)           # the mismatch is gone too
                    obs = np.asarray(s.obs[T.OBS_SLICES["actor_real"]]).reshape(22, 3)
                    np.testing.assert_allclose(np.linalg.norm(obs, axis=-1), T.ACTOR_OBS_RANGE,
                                               rtol=1e-5)
                    if not stepped:                                    # one (eager, slow) step
                        s1, stepped = e.step(s, jnp.zeros(e.action_size)), True
                        assert float(s1.metrics["w"]) == 0.0 and float(s1.metrics["r_root"]) == 0.0
                        assert float(s1.obs[T.OBS_SLICES["actor_present"]][0]) == 0.0
                elif clip != 2:
                    _, _, true = e._actor_obs(i, fr, i["t"], jax.random.PRNGKey(1))
                    assert np.linalg.norm(np.asarray(true)[0, :2]
                                          - np.asarray(fr.joints[0, :2])) < 5
    assert stepped


def test_termination_rules():
    ref = jnp.zeros((22, 3))
    one = ref.at[20, 0].set(0.3)            # one joint 0.3 m off
    train, ev = T.EnvConfig(), T.EnvConfig(eval_mode=True)
    assert bool(T.failed(one, ref, train)) and not bool(T.failed(one, ref, ev))
    assert not bool(T.failed(ref + jnp.array([0.2, 0.0, 0.0]), ref, train))
    assert bool(T.failed(ref + jnp.array([0.6, 0, 0]), ref, ev))
    # the actor-aware slack: the limit grows to 0.25 + 0.5 w
    slack = T.EnvConfig(aware_slack=0.5)
    assert bool(T.failed(one, ref, slack, 0.0))
    assert not bool(T.failed(one, ref, slack, jnp.float32(0.2)))        # limit 0.35 m
    assert bool(T.failed(one, ref, slack, jnp.float32(0.05)))           # limit 0.275 m
    ws = jnp.array([0.0, 0.2])                                          # batched
    np.testing.assert_array_equal(np.asarray(T.failed(jnp.stack([one, one]), jnp.stack([ref, ref]),
                                                      slack, ws)), [True, False])


# --------------------------------------------------------------------------------------------
# the env (real MJX)
def test_reset_on_reference_and_observation(env, lib):
    e, reset_to, step = env
    assert e.observation_size == T.OBS_SIZE == 989 and e.action_size == 63 and e.backend == "mjx"
    assert T.OBS_SLICES["actor_present"].stop == T.OBS_SIZE
    import mujoco
    m = H.build_model()
    d = mujoco.MjData(m)
    for clip, start in ((1, 40), (0, 0), (2, 10)):
        s = reset_to(jax.random.PRNGKey(clip), jnp.int32(clip), jnp.int32(start))
        ref = np.asarray(ML.frame(lib, clip, start).joints)
        d.qpos[:] = np.asarray(s.pipeline_state.qpos)
        mujoco.mj_kinematics(m, d)
        jp = H.joint_positions(d)                   # MuJoCo's own kinematics of the reset qpos
        assert np.abs(jp - ref).max() < 0.02, (clip, np.abs(jp - ref).max())
        assert np.abs(np.asarray(T.kinematics_of(s.pipeline_state).joints) - ref).max() < 1e-3
        assert s.obs.shape == (T.OBS_SIZE,) and np.all(np.isfinite(np.asarray(s.obs)))
        o = np.asarray(s.obs)
        assert o[T.OBS_SLICES["actor_present"]][0] == (1.0 if clip < 2 else 0.0)
        # actor observation clipped to 5 m (absent actor 100 m away)
        act = o[T.OBS_SLICES["actor_real"]].reshape(22, 3)
        assert np.linalg.norm(act, axis=-1).max() <= T.ACTOR_OBS_RANGE + 1e-4
        assert o[0] == pytest.approx(ref[0, 2], abs=0.02)
        # goal at reset: ref[start + 1] - sim joints is small (one frame of motion)
        assert np.abs(o[T.OBS_SLICES["goal_pos_diff"]]).max() < 0.1
    # qvel from finite differences: the walking clip's root moves at 1 m/s along world +X
    # (free-joint linear qvel is in the world frame) and yaws at 0.3 rad/s (local frame)
    s = reset_to(jax.random.PRNGKey(0), jnp.int32(2), jnp.int32(10))
    np.testing.assert_allclose(np.asarray(s.pipeline_state.qvel[:3]), [1.0, 0.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(np.asarray(s.pipeline_state.qvel[3:6]), [0, 0, 0.3], atol=1e-3)
    # body velocities from cvel (kinematics_of's formula, on CPU MuJoCo's forward pass of the
    # reset state) agree with the reference's finite-difference velocities
    d.qpos[:], d.qvel[:] = np.asarray(s.pipeline_state.qpos), np.asarray(s.pipeline_state.qvel)
    mujoco.mj_forward(m, d)
    kin = T.kinematics_of(d)
    np.testing.assert_allclose(np.asarray(kin.lin_vel), np.asarray(ML.frame(lib, 2, 10).joint_vel),
                               atol=0.02)
    np.testing.assert_allclose(np.asarray(kin.ang_vel),
                               np.asarray(ML.frame(lib, 2, 10).joint_angvel), atol=0.02)


def _rotate_scene(sim, fr, real, pred, yaw):
    q = R.yaw_to_quat(jnp.float32(yaw))
    rv = lambda v: R.quat_rotate(jnp.broadcast_to(q, v.shape[:-1] + (4,)), v)  # noqa: E731
    rq = lambda x: R.quat_mul(jnp.broadcast_to(q, x.shape), x)  # noqa: E731
    sim2 = T.Kinematics(rv(sim.joints), rq(sim.quats), rv(sim.lin_vel), rv(sim.ang_vel))
    fr2 = fr.replace(joints=rv(fr.joints), global_quats=rq(fr.global_quats),
                     joint_vel=rv(fr.joint_vel), joint_angvel=rv(fr.joint_angvel))
    return sim2, fr2, rv(real), rv(pred)


def test_observation_heading_invariance(env, lib):
    e, reset_to, step = env
    s = reset_to(jax.random.PRNGKey(3), jnp.int32(1), jnp.int32(60))
    s = step(s, 0.3 * jnp.ones(63))                 # a non-trivial simulated state
    sim = T.kinematics_of(s.pipeline_state)
    fr = ML.frame(lib, 1, int(s.info["t"]) + 1)
    real = fr.actor + 0.05
    pred = fr.actor[::-1]
    obs = jax.jit(T.observation)
    o1 = np.asarray(obs(sim, fr, real, pred, fr.present))
    for yaw in (0.7, -2.5, np.pi):
        o2 = np.asarray(obs(*_rotate_scene(sim, fr, real, pred, yaw), fr.present))
        np.testing.assert_allclose(o2, o1, atol=1e-4)
    # ... and it does change when only the reactor turns (the actor does not)
    sim2, fr2, _, _ = _rotate_scene(sim, fr, real, pred, 0.7)
    o3 = np.asarray(obs(sim2, fr2, real, pred, fr.present))
    assert np.abs(o3[T.OBS_SLICES["actor_real"]] - o1[T.OBS_SLICES["actor_real"]]).max() > 0.1


def test_displaced_root_terminates(env, lib):
    e, reset_to, step = env
    s = reset_to(jax.random.PRNGKey(0), jnp.int32(0), jnp.int32(5))
    d = s.pipeline_state
    d = d.replace(qpos=d.qpos.at[0].add(0.3))    # step's physics recomputes the kinematics
    s2 = step(s.replace(pipeline_state=d), jnp.zeros(63))
    assert float(s2.done) == 1.0
    assert float(s2.metrics["tracking_error_mm"]) > 250.0
    s3 = step(s, jnp.zeros(63))                      # undisplaced: alive
    assert float(s3.done) == 0.0
    assert set(s3.metrics) == set(s.metrics) and set(s3.info) == set(s.info)


def test_episode_end_returns_the_first_info_for_brax_autoreset(env, lib):
    """Brax's AutoResetWrapper restores only pipeline_state and obs on done: the env itself must
    return the episode's first info (reference time, success), else every later episode starts
    with its reference running ahead of the body and fails at once."""
    e, reset_to, step = env
    s = reset_to(jax.random.PRNGKey(0), jnp.int32(0), jnp.int32(5))
    d = s.pipeline_state
    s2 = step(s.replace(pipeline_state=d.replace(qpos=d.qpos.at[0].add(0.3))), jnp.zeros(63))
    assert float(s2.done) == 1.0 and float(s2.metrics["fail"]) == 1.0
    assert int(s2.info["t"]) == 5 and float(s2.info["success"]) == 1.0
    # what the wrapper then does, followed by one step: the second episode starts like the first
    s3 = step(s2.replace(pipeline_state=s.pipeline_state, obs=s.obs, done=jnp.zeros(())),
              jnp.zeros(63))
    first = step(s, jnp.zeros(63))
    assert int(s3.info["t"]) == 6 and float(s3.done) == 0.0
    assert abs(float(s3.metrics["tracking_error_mm"])
               - float(first.metrics["tracking_error_mm"])) < 1.0
    # the clip's last frame ends the episode too, and restarts the reference time
    s = reset_to(jax.random.PRNGKey(0), jnp.int32(0), jnp.int32(88))
    end = step(s, jnp.zeros(63))
    assert float(end.done) == 1.0 and int(end.info["t"]) == 88


def test_action_rate_penalty_and_the_previous_action(env):
    """The smoothness term reads the clipped action against the previous one; an episode starts
    (and restarts on done) from a zero previous action."""
    a = jnp.zeros(63).at[:3].set(jnp.array([2.0, -0.5, 0.25]))
    prev = jnp.zeros(63).at[0].set(0.5)
    # clipped: (1 - 0.5)^2 + 0.5^2 + 0.25^2 over 63 joints-axes
    assert (float(T.action_rate_penalty(a, prev))
            == pytest.approx((0.25 + 0.25 + 0.0625) / 63, rel=1e-5))
    e, reset_to, step = env
    s = reset_to(jax.random.PRNGKey(0), jnp.int32(0), jnp.int32(5))
    assert np.all(np.asarray(s.info["prev_action"]) == 0.0)
    s1 = step(s, jnp.full(63, 3.0))
    assert float(s1.metrics["action_rate"]) == pytest.approx(1.0, rel=1e-6)
    assert np.allclose(np.asarray(s1.info["prev_action"]), 1.0)
    s2 = step(s1, jnp.full(63, 0.5))
    assert float(s2.metrics["action_rate"]) == pytest.approx(0.25, rel=1e-6)
    d = s2.pipeline_state       # a failing step restarts the episode: the previous action too
    s3 = step(s2.replace(pipeline_state=d.replace(qpos=d.qpos.at[0].add(0.3))), jnp.full(63, 0.5))
    assert float(s3.done) == 1.0 and np.all(np.asarray(s3.info["prev_action"]) == 0.0)


def test_zero_action_standing_stays_alive_30_steps(env, lib):
    e, reset_to, step = env
    s = reset_to(jax.random.PRNGKey(0), jnp.int32(0), jnp.int32(0))
    rewards, errs = [], []
    for _ in range(30):
        s = step(s, jnp.zeros(63))
        assert float(s.done) == 0.0, int(s.info["t"])
        rewards.append(float(s.reward))
        errs.append(float(s.metrics["tracking_error_mm"]))
    assert int(s.info["t"]) == 30
    # the env's joints (FK of the final qpos) vs MJX's xpos of the last substep (1/120 s older)
    kin = T.kinematics_of(s.pipeline_state)
    assert np.abs(np.asarray(kin.joints)
                  - np.asarray(H.joint_positions(s.pipeline_state))).max() < 0.01
    assert max(errs) < 60.0, errs                    # mm
    assert min(rewards) > 0.6 and float(s.metrics["success"]) == 1.0
    assert float(s.metrics["actor_contacts"]) == 0.0 and float(s.metrics["w"]) < 0.01
    # the episode ends at the clip's last frame
    s = reset_to(jax.random.PRNGKey(0), jnp.int32(0), jnp.int32(88))
    assert float(step(s, jnp.zeros(63)).done) == 1.0

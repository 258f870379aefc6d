"""humanx_jax/interaction.py: the one jit-compiled interaction step with a real tiny planner
(configs/tiny.yaml, h=4, k=8, fresh weights), a real random Brax tracker and real MJX.

The fresh planner's output layer is zero, so every plan is exactly the feature mean, which
tests/physics_utils.standing_stats makes a still standing pair: every plan says "stand where you
are", and with a zero-output policy the PD controllers hold the reference -- a case whose answer
is known by hand. The physics step is compiled once per module (XLA CPU optimisation level 0)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import humanoid as H
from envs import motion_lib as ML
from humanx_jax import interaction as I
from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.motion import Motion
from tests.physics_utils import OPT0, standing_pair, tiny_planner, tracker_params

T_RUN = 24
EVERY = 3


@pytest.fixture(scope="module")
def bits():
    planner, pp, stats = tiny_planner(history=4, future=8)
    nets, tp = tracker_params(hidden=(32, 32), zero_policy=True)
    system = I.InteractionSystem(planner, I.TrackerPhysics(nets), replan_every=EVERY,
                                 compiler_options=OPT0)
    return system, system.params(pp, stats, tp)


@pytest.fixture(scope="module")
def standing_run(bits):
    """T_RUN frames of a standing actor WARMUP_DISTANCE away through the jitted physics step."""
    system, params = bits
    _, actor, _ = standing_pair(T_RUN)
    text = jnp.zeros(system.text_dim)
    state = system.init_jit(jnp.asarray(actor[0]), jax.random.PRNGKey(0))
    states, outs = [state], []
    for t in range(T_RUN):
        state, out = system.step_jit(params, state, jnp.asarray(actor[t]), text, jnp.float32(0))
        states.append(state)
        outs.append(jax.tree_util.tree_map(np.asarray, out))
    stacked = {k: np.stack([o[k] for o in outs]) for k in outs[0]}
    return actor, states, stacked


# --------------------------------------------------------------------------------------------
def _turning_walk(n=24):
    m = ML.standing_motion(n)
    t = np.arange(n) / 30.0
    rot = m.rotations.copy()
    yaw = 0.6 * t
    rot[:, 0] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
    rot[:, 4] = np.stack([np.cos(0.2 * t), 0 * t, np.sin(0.2 * t), 0 * t], -1)   # L_knee bends
    root = np.stack([0.8 * t, 0.1 * t, np.full(n, H.standing_root_height())], -1)
    pos, _ = S.forward_kinematics(rot, root.astype(np.float32), S.rest_offsets())
    return np.asarray(pos), rot.astype(np.float32)


def test_reference_from_plan_equals_motion_lib():
    """A plan's reference is what envs.motion_lib computes for the same clip (known answer),
    including the floor rule: a plan floating 5 cm comes back onto the floor."""
    joints, rot = _turning_walk()
    lib = ML.from_motions([Motion(joints=joints, rotations=rot, name="walk")])
    lifted = joints + np.array([0.0, 0.0, 0.05], np.float32)
    ref = I.reference_from_plan(jnp.asarray(lifted), jnp.asarray(rot), 1.0)
    for f in ("joints", "global_quats", "joint_vel", "joint_angvel", "root_vel",
              "root_angvel_local", "hinge_vel"):
        a, b = np.asarray(getattr(ref, f)), np.asarray(getattr(lib, f))
        if f == "global_quats":
            a = a * np.sign(a[..., :1] * b[..., :1] + 1e-12)
        np.testing.assert_allclose(a, b, atol=2e-4, err_msg=f)
    low = np.asarray(ML.lowest_sole_z(ref.joints, ref.global_quats, 1.0))   # the foot boxes' floor
    assert abs(float(np.percentile(low, 10))) < 1e-5
    # velocity of a slide at 0.8 m/s along x, 0.1 along y: hand value
    np.testing.assert_allclose(np.asarray(ref.root_vel)[:, :2], [[0.8, 0.1]] * 24, atol=1e-3)


def test_warmup_pose_matches_online_planner():
    from humanx_jax.planner.online import warmup_pose

    _, actor, _ = standing_pair(1, gap=1.7)
    a = actor[0] + np.array([0.3, -0.4, 0.0], np.float32)
    np.testing.assert_allclose(np.asarray(I.warmup_joints(jnp.asarray(a), 1.0)), warmup_pose(a),
                               atol=1e-5)
    xy, yaw = I.warmup_xy_yaw(jnp.asarray(a))
    np.testing.assert_allclose(np.asarray(xy), a[0, :2] - [S.WARMUP_DISTANCE, 0.0],
                               atol=1e-5)                                    # actor faces -X
    assert abs(float(jnp.cos(yaw)) - 1.0) < 1e-5                                 # reactor faces +X
    # another distance (a planner trained on other data records its own)
    xy, _ = I.warmup_xy_yaw(jnp.asarray(a), 1.25)
    np.testing.assert_allclose(np.asarray(xy), a[0, :2] - [1.25, 0.0], atol=1e-5)
    np.testing.assert_allclose(np.asarray(I.warmup_joints(jnp.asarray(a), 1.0, 1.25)),
                               warmup_pose(a, distance=1.25), atol=1e-5)


def test_warmup_distance_comes_from_the_planner_checkpoint():
    import dataclasses

    from eval.sweep import batched_react
    from humanx_jax import checkpoint as ckpt
    from humanx_jax.config import from_dict
    from humanx_jax.planner.online import OnlinePlanner
    from humanx_jax.checkpoint import default_planner_path

    # hand case: median of the first-frame pelvis distances 1, 2 and 4 m (later frames ignored)
    def pair(d):
        a = np.zeros((3, 22, 3), np.float32)
        r = a.copy()
        r[0, 0, :2], r[1:, 0, :2] = (0.6 * d, 0.8 * d), (9.0, 9.0)
        return r, a

    assert S.first_frame_distance([pair(1.0), pair(4.0), pair(2.0)]) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="no clips"):
        S.first_frame_distance([])
    # the shipped planner (session 30) carries its training clips' median, 1.873 m; a
    # checkpoint without the field waits at the constant fitted to the same data, 1.9 m
    meta = ckpt.read_meta(default_planner_path())
    assert S.warmup_distance(from_dict(meta["config"])) == pytest.approx(1.873)
    old = dict(meta["config"], representation={
        k: v for k, v in meta["config"]["representation"].items() if k != "warmup_distance"})
    assert S.warmup_distance(from_dict(old)) == S.WARMUP_DISTANCE == 1.9

    planner, params, stats = tiny_planner(history=4, future=8)
    cfg = planner.cfg
    cfg = dataclasses.replace(cfg, representation=dataclasses.replace(cfg.representation,
                                                                      warmup_distance=1.3))
    planner = type(planner)(cfg)
    _, actor, _ = standing_pair(14)        # the actor stands at (1.9, 0) facing -X
    gap = lambda r: float(np.linalg.norm(np.asarray(r)[0, :2] - actor[0, 0, :2]))  # noqa: E731
    # the kinematic interaction step, the online planner and the sweep all wait 1.3 m away
    system = I.InteractionSystem(planner, None, replan_every=EVERY, use_physics=False)
    state = system.init_state(jnp.asarray(actor[0]), jax.random.PRNGKey(0))
    assert gap(state.reactor_hist[-1]) == pytest.approx(1.3, abs=1e-4)
    online = OnlinePlanner(planner, params, stats, lambda _: np.zeros(cfg.denoiser.text_dim))
    assert gap(online.warmup_pose(actor[0])) == pytest.approx(1.3, abs=1e-4)
    text = np.zeros((1, cfg.denoiser.text_dim), np.float32)
    reactor, _ = batched_react(planner, params, stats, actor[None], text,
                               np.zeros(1, np.float32), seed=0)
    assert gap(reactor[0, 0]) == pytest.approx(1.3, abs=1e-4)


def test_jit_once_and_replan_cadence(bits, standing_run):
    system, _ = bits
    _, states, out = standing_run
    assert system.traces == 1 and system.step_jit._cache_size() == 1   # no retrace in 24 frames
    expected = [n for n in range(T_RUN) if n >= 4 and (n - 4) % EVERY == 0]
    assert np.nonzero(out["replanned"])[0].tolist() == expected == [4, 7, 10, 13, 16, 19, 22]
    assert out["warmup"].tolist() == [True] * 4 + [False] * (T_RUN - 4)
    ages = out["plan_age"].tolist()
    assert ages[:4] == [-1] * 4 and ages[4:10] == [0, 1, 2, 0, 1, 2]
    assert int(states[-1].replans) == len(expected) and int(states[-1].t) == T_RUN
    shapes = {k: v.shape for k, v in out.items()}
    assert shapes["reactor"] == shapes["plan"] == shapes["target"] == (T_RUN, 22, 3)
    assert shapes["qpos"] == (T_RUN, 70) and shapes["events"] == (T_RUN,)
    for k, v in out.items():
        assert np.isfinite(v.astype(np.float64)).all(), k


def test_standing_reference_is_held(standing_run):
    """Zero policy + standing plans: the simulated reactor stays on the plan (hand-computable:
    the standing pose WARMUP_DISTANCE in front of the actor, facing it, soles on the floor)."""
    actor, _, out = standing_run
    # actor at (WARMUP_DISTANCE, 0)
    want = ML.standing_motion(1, root_xy=(0.0, 0.0), yaw=0.0).joints[0]
    assert not out["reset"].any() and int(out["events"][-1]) == 0
    assert out["error"].max() < 0.03                                       # m, sim vs target
    assert np.abs(out["target"] - want).max() < 0.03                       # target = standing
    assert np.abs(out["reactor"] - want).max() < 0.05
    toes = out["reactor"][:, [10, 11], 2]
    assert toes.min() > -0.01 and toes.max() < 0.02                        # feet on the floor
    # the kinematic plan: warm-up pose (planner side, skeleton.standing_pose) before the first
    # plan, then the standing pose the stats encode, at the reactor's place
    np.testing.assert_allclose(out["plan"][0], S.standing_pose((0.0, 0.0), 0.0), atol=1e-4)
    assert np.abs(out["plan"][4:] - want).max() < 0.03


def test_nan_state_and_fall_reset_with_event(bits, standing_run):
    system, params = bits
    actor, states, _ = standing_run
    text = jnp.zeros(system.text_dim)
    s = states[10]
    last = np.asarray(s.last_good)
    bad = s.replace(data=s.data.replace(qpos=jnp.full_like(s.data.qpos, jnp.nan),
                                        qvel=jnp.full_like(s.data.qvel, jnp.nan)))
    s2, out = system.step_jit(params, bad, jnp.asarray(actor[10]), text, jnp.float32(0))
    assert bool(out["reset"]) and int(out["events"]) == int(s.events) + 1
    r = np.asarray(out["reactor"])
    assert np.isfinite(r).all() and np.isfinite(np.asarray(s2.data.qpos)).all()
    np.testing.assert_allclose(r[0, :2], last[0, :2], atol=1e-3)          # near its last root
    assert abs(r[0, 2] - H.standing_root_height()) < 1e-3                 # standing
    for t in range(11, 15):                                               # and it carries on
        s2, out = system.step_jit(params, s2, jnp.asarray(actor[t]), text, jnp.float32(0))
        assert np.isfinite(np.asarray(out["reactor"])).all() and not bool(out["reset"])
    # a fall: lying on its back, pelvis 0.15 m above the floor
    lying = jnp.array([np.cos(np.pi / 4), 0.0, -np.sin(np.pi / 4), 0.0])
    fallen = s.replace(data=s.data.replace(qpos=s.data.qpos.at[2].set(0.15).at[3:7].set(lying)))
    _, out = system.step_jit(params, fallen, jnp.asarray(actor[10]), text, jnp.float32(0))
    assert bool(out["reset"]) and np.asarray(out["reactor"])[0, 2] > 0.9
    # a NaN actor frame is replaced by the previous one and flagged
    _, out = system.step_jit(params, s, np.full((22, 3), np.nan, np.float32), text, jnp.float32(0))
    assert bool(out["actor_bad"]) and np.isfinite(np.asarray(out["reactor"])).all()
    assert system.traces == 1                     # none of this traced the step again


def test_kinematic_mode_reproduces_online_planner():
    """physics=False with replan_every = k is Algorithm 1 exactly (OnlinePlanner.react)."""
    from humanx_jax.planner.online import OnlinePlanner
    from tests.planner_utils import fk_motion

    planner, pp, stats = tiny_planner(history=4, future=8, perturb=0.01)
    system = I.InteractionSystem(planner, None, replan_every=planner.k, use_physics=False,
                                 compiler_options=OPT0)
    actor = fk_motion(30, 3, offset=(1.0, 0.2), yaw0=np.pi)
    emb = np.zeros(system.text_dim, np.float32)
    got = system.run(system.params(pp, stats), actor, emb, 0.0, jax.random.PRNGKey(5))
    online = OnlinePlanner(planner, pp, stats, lambda p: emb, seed=5)
    want = online.react(actor, None)
    np.testing.assert_allclose(got["reactor"], want["reactor"], atol=2e-4)
    np.testing.assert_allclose(got["pred_actor"], want["predicted_actor"], atol=2e-4)
    np.testing.assert_array_equal(got["reactor"], got["plan"])
    assert np.nonzero(got["replanned"])[0].tolist() == want["plan_starts"] == [4, 12, 20, 28]


def test_batched_rollout_vmaps_and_matches_single(bits, standing_run):
    """rollout = scan over frames of vmap(step): interaction 0 equals the single-step run;
    interaction 1 is the same scene turned by 1 rad about Z and moved: its reactor is interaction
    0's turned and moved (the planner is reactor-centric, the observation heading-invariant)."""
    system, params = bits
    actor, _, single = standing_run
    n = 14
    yaw, move = 1.0, np.array([0.5, -0.3, 0.0], np.float32)
    turn = lambda x: np.asarray(R.rotate_z(jnp.asarray(x), yaw)) + move  # noqa: E731
    batch = np.stack([actor[:n], turn(actor[:n])])
    text = jnp.zeros((2, system.text_dim))
    out = system.rollout_jit(params, jnp.asarray(batch), text, jnp.zeros(2), jax.random.PRNGKey(0))
    out = jax.tree_util.tree_map(np.asarray, out)
    assert out["reactor"].shape == (2, n, 22, 3) and out["qpos"].shape == (2, n, 70)
    assert out["replanned"].shape == (2, n) and out["total_events"].shape == (2,)
    np.testing.assert_array_equal(out["replanned"][0], single["replanned"][:n])
    np.testing.assert_array_equal(out["replanned"][1], single["replanned"][:n])
    np.testing.assert_allclose(out["reactor"][0], single["reactor"][:n], atol=2e-3)
    np.testing.assert_allclose(out["reactor"][1], turn(out["reactor"][0]), atol=5e-3)
    assert np.isfinite(out["reactor"]).all() and out["total_events"].tolist() == [0, 0]

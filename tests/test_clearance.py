"""envs.clearance: the least ground-plane shift that clears the actor, its gate and rate limit,
and the tracking env's reset standing on the moved reference."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import clearance as CL
from envs import motion_lib as ML
from envs import tracking as T
from eval import metrics as M
from humanx_jax import skeleton as S
from humanx_jax.motion import Interaction


def _clearance(ref, actor):
    """Least (distance - radii) over the sample points of the two capsule bodies (m)."""
    p, a = np.asarray(CL.body_points(jnp.asarray(ref))), np.asarray(CL.body_points(
        jnp.asarray(actor)))
    d = np.linalg.norm(p[:, None] - a[None], axis=-1)
    r = np.asarray(CL._RADII)
    return float(np.min(d - r[:, None] - r[None, :]))


@pytest.mark.parametrize("gap,angle", [(0.15, 0.0), (0.1, 0.6), (0.0, 0.0)])
def test_needed_shift_is_the_least_that_clears(gap, angle):
    """An actor standing ``gap`` m in front of the reference (facing it): the shifted reference
    is exactly ``margin`` clear of the actor (so its interpenetration volume is 0), along the
    ground, and 98 % of the shift is not clear; an actor 3 m away needs no shift."""
    ref = S.standing_pose((0.0, 0.0), 0.0)                       # facing +X
    actor = S.standing_pose((gap * np.cos(angle), gap * np.sin(angle)), np.pi)
    assert float(M.interpenetration_volume(ref, actor)) > 50.0
    margin = 0.05
    s = np.asarray(CL.needed_shift(jnp.asarray(ref), jnp.asarray(actor), margin))
    assert s[2] == 0.0 and np.linalg.norm(s) > 0.1
    if gap > 0:   # away from the actor's pelvis
        assert np.dot(s[:2], [np.cos(angle), np.sin(angle)]) < 0
    else:         # on one spot: backwards (the reference faces +X)
        assert s[0] < 0 and abs(s[1]) < 1e-5
    assert _clearance(ref + s, actor) == pytest.approx(margin, abs=1e-4)
    assert float(M.interpenetration_volume(ref + s, actor)) == 0.0
    assert _clearance(ref + 0.98 * s, actor) < margin
    far = S.standing_pose((3.0, 0.0), np.pi)
    np.testing.assert_array_equal(np.asarray(CL.needed_shift(jnp.asarray(ref),
                                                             jnp.asarray(far), margin)), 0.0)


def test_gate_and_rate_limit():
    assert [float(CL.gate(jnp.float32(w), 0.1, 0.3)) for w in (0.0, 0.1, 0.2, 0.3, 0.9)] == \
        pytest.approx([0.0, 0.0, 0.5, 1.0, 1.0])
    prev, target = jnp.zeros(3), jnp.array([-0.3, 0.0, 0.0])
    up = np.asarray(CL.step_shift(prev, target, 0.05, 0.01))      # growing: the fast cap
    np.testing.assert_allclose(up, [-0.05, 0.0, 0.0], atol=1e-6)
    down = np.asarray(CL.step_shift(target, prev, 0.05, 0.01))    # shrinking: the slow cap
    np.testing.assert_allclose(down, [-0.29, 0.0, 0.0], atol=1e-6)
    near = np.asarray(CL.step_shift(prev, jnp.array([0.0, 0.02, 0.0]), 0.05, 0.01))
    np.testing.assert_allclose(near, [0.0, 0.02, 0.0], atol=1e-7)  # within the cap: reached


def test_env_reset_stands_on_the_cleared_reference():
    """TrackingEnv with clear_margin > 0 on clips whose real actor stands in the reactor's way
    (envs.motion_lib.collision_course: 0.1 m ahead; the predicted actor stays 1.5 m ahead): the
    reset places the humanoid on the reference moved by envs.clearance's shift and the info
    carries it; with the actor where the plan predicted it (the gate's w ~ 0) nothing moves.
    (clear_margin 0, the default, skips the whole computation statically.)"""
    def pair(gap):
        return Interaction(actor=ML.standing_motion(40, root_xy=(gap, 0.0), yaw=np.pi),
                           reactor=ML.standing_motion(40), name=f"pair {gap}")

    lib = ML.from_interactions([pair(1.5), pair(1.6)])
    way = ML.collision_course(lib, gap=0.1)
    for margin, library, moved in ((0.05, way, True), (0.05, lib, False)):
        cfg = T.EnvConfig(actor_noise_std=0.0, reset_kinematics=False, mismatch_prob=0.0,
                          clear_margin=margin)
        s = T.TrackingEnv(library, cfg).reset_to(jax.random.PRNGKey(0), jnp.int32(0),
                                                 jnp.int32(5))
        fr = ML.frame(library, 0, 5)
        want = np.asarray(T.clearance_target(cfg, fr.joints, fr.actor, fr.pred_actor,
                                             jnp.asarray(True)))
        shift = np.asarray(s.pipeline_state.qpos[:3]) - np.asarray(fr.joints[0])
        if moved:
            assert want[0] < -0.1 and want[2] == 0.0                 # backwards, on the ground
            np.testing.assert_allclose(shift, want, atol=1e-5)
            np.testing.assert_allclose(np.asarray(s.info["shift"]), want, atol=1e-5)
        else:
            np.testing.assert_allclose(shift, 0.0, atol=1e-6)
            np.testing.assert_allclose(np.asarray(s.info["shift"]), 0.0, atol=1e-6)


def test_interaction_tracker_moves_its_reference_like_the_env():
    """humanx_jax.interaction.TrackerPhysics.track (react / serve / eval) with clear_margin > 0:
    a real actor 0.1 m in front of a standing reference that the plan expected 1.5 m away moves
    the reference back by envs.tracking.clearance_step's shift, at most clear_speed / 30 m a
    frame, until it reaches the least clearing shift, and the step's error is measured to the
    moved reference. The actor where the plan expected it moves nothing."""
    from humanx_jax import interaction as I
    from tests.physics_utils import OPT0, tracker_params

    nets, tp = tracker_params(hidden=(16,), zero_policy=True)
    cfg = T.EnvConfig(clear_margin=0.1, clear_speed=1.5)
    phys = I.TrackerPhysics(nets, cfg)
    ref = ML.frame(ML.from_motions([ML.standing_motion(2)]), 0, 0)
    real = jnp.asarray(S.standing_pose((0.1, 0.0), np.pi))
    pred = jnp.asarray(S.standing_pose((1.5, 0.0), np.pi))
    need = np.asarray(T.clearance_target(cfg, ref.joints, real, pred, jnp.asarray(True)))
    assert need[0] < -0.2
    track = jax.jit(phys.track, compiler_options=OPT0)
    data, shift = phys.data_at(ref), jnp.zeros(3)
    for n in range(1, 13):
        data, joints, info = track(tp, data, ref, real, pred, jnp.asarray(ref.joints), shift)
        shift = info["shift"]
        want = need * min(1.0, n * 0.05 / np.linalg.norm(need))
        np.testing.assert_allclose(np.asarray(shift), want, atol=1e-5)
        err = np.linalg.norm(np.asarray(joints) - np.asarray(ref.joints + shift), axis=-1)
        assert not bool(info["reset"])
        assert float(info["error"]) == pytest.approx(float(err.mean()), abs=1e-5)
    data, _, info = track(tp, phys.data_at(ref), ref, pred, pred, jnp.asarray(ref.joints),
                          jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(info["shift"]), 0.0, atol=1e-7)

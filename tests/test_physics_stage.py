"""The physics stage's training and skating tools (issue 24): the env's physics options, the
PD-target smoothing, the pelvis assist, the foot-slip term, hard-negative sampling weights, the
campaign's schedule, and the skating breakdown on constructed feet."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from envs import humanoid as H
from envs import motion_lib as ML
from envs import tracking as T
from eval import skating as SK
from humanx_jax import rotations as R


def test_sim_model_applies_the_physics_settings():
    m = T.sim_model(T.EnvConfig(substeps=2, cone="elliptic", impratio=10.0, foot_friction=1.5,
                                solver_iterations=2, ls_iterations=3))
    assert m.opt.timestep == pytest.approx(1 / 60)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == 10.0
    assert np.all(m.pair_friction[:, :2] == 1.5) and m.opt.iterations == 2
    d = T.sim_model(T.EnvConfig())
    assert d.opt.timestep == pytest.approx(H.TIMESTEP) and d.opt.cone == 0
    assert np.all(d.pair_friction[:, 0] == 1.0)
    for bad in (dict(cone="square"), dict(ctrl_smoothing=1.0), dict(substeps=0),
                dict(root_assist=-1.0), dict(impratio=0.5)):
        with pytest.raises(ValueError):
            T.EnvConfig(**bad)


def _frame(lib, t=0):
    return ML.frame(lib, jnp.int32(0), jnp.int32(t))


def test_control_smoothing_mixes_the_previous_targets():
    lib = ML.from_motions([ML.standing_motion(4)])
    fr = _frame(lib)
    mx = mjx_model()
    from mujoco import mjx
    data = mjx.make_data(mx).replace(qpos=H.qpos_from_pose(fr.local_quats, fr.joints[0]),
                                     ctrl=jnp.full(H.NUM_ACTUATORS, 0.2))
    a = jnp.ones(H.NUM_ACTUATORS)
    plain = T.control(T.EnvConfig(), data, fr, a)
    half = T.control(T.EnvConfig(ctrl_smoothing=0.5), data, fr, a)
    np.testing.assert_allclose(half, 0.5 * plain + 0.5 * 0.2, atol=1e-6)
    # the residual is clipped: an action of 3 acts as 1
    np.testing.assert_allclose(T.control(T.EnvConfig(), data, fr, 3 * a), plain, atol=1e-6)


def mjx_model():
    from mujoco import mjx
    return mjx.put_model(T.sim_model(T.EnvConfig()))


def test_root_assist_welds_the_pelvis_to_its_target():
    """The assist is a soft weld to a mocap body: with the target moved 10 cm forward and the
    body under zero-residual PD, MuJoCo pulls the pelvis along (stiffer at a higher level);
    without the assist the model has no such body."""
    assert T.sim_model(T.EnvConfig()).nmocap == 0
    moved = {}
    for level in (1.0, 0.1):
        m = T.sim_model(T.EnvConfig(root_assist=level))
        assert m.nmocap == 1 and m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_WELD
        d = mujoco.MjData(m)
        d.ctrl[:] = 0.0
        d.mocap_pos[0] = d.mocap_pos[0] + np.array([0.1, 0.0, 0.0])
        for _ in range(60):
            mujoco.mj_step(m, d)
        assert np.all(np.isfinite(d.qpos))
        moved[level] = d.qpos[0]
    assert moved[1.0] > 0.03 and moved[1.0] > 2 * moved[0.1] > 0.0, moved


def test_a_loaded_tracker_never_runs_assisted():
    from humanx_jax.policy import Tracker

    t = Tracker(None, None, {"env": {"root_assist": 0.4, "slip_weight": 0.1}})
    assert t.env_config == {"root_assist": 0.0, "slip_weight": 0.1}


def test_foot_slip_counts_only_feet_on_the_floor():
    lib = ML.from_motions([ML.standing_motion(4)])
    fr = _frame(lib)
    vel = jnp.zeros((22, 3)).at[jnp.array(H.FOOT_JOINTS), 0].set(0.5)
    sim = T.Kinematics(fr.joints, fr.global_quats, vel, jnp.zeros((22, 3)))
    slip, contact = T.foot_slip(sim, T.EnvConfig())
    assert np.all(np.asarray(contact) == 1.0) and float(slip) == pytest.approx(0.25)
    up = T.Kinematics(fr.joints + jnp.array([0.0, 0.0, 0.2]), fr.global_quats, vel, vel * 0)
    slip, contact = T.foot_slip(up, T.EnvConfig())
    assert float(slip) == 0.0 and np.all(np.asarray(contact) == 0.0)


def test_sample_weights_draw_the_boosted_clips():
    lib = ML.from_motions([ML.standing_motion(40), ML.standing_motion(40),
                           ML.standing_motion(40)])
    keys = jax.random.split(jax.random.PRNGKey(0), 3000)
    w = jnp.array([1.0, 8.0, 0.0])
    clips = jax.vmap(lambda k: ML.sample(lib, k, 1, True, None, w)[0])(keys)
    share = np.bincount(np.asarray(clips), minlength=3) / 3000
    assert share[2] == 0.0 and share[1] == pytest.approx(8 / 9, abs=0.03)
    with pytest.raises(ValueError):
        T.TrackingEnv(lib, T.EnvConfig(), clip_weights=np.ones(2))


def test_campaign_schedule_moves_on_only_while_success_holds():
    from train.campaign import CampaignState, next_stage

    levels = (0.5, 0.25, 0.0)
    st = CampaignState()
    assert next_stage(st, levels, 900, 1000, 1.0, 0.8) == st              # too few steps
    assert next_stage(st, levels, 1000, 1000, 0.5, 0.8) == st             # success drops
    up = next_stage(st, levels, 1000, 1000, 0.9, 0.8)
    assert up.stage == 1 and up.stage_start_steps == 1000
    assert next_stage(up, levels, 1500, 1000, 0.9, 0.8) == up
    last = dataclasses.replace(up, stage=2)
    assert next_stage(last, levels, 10**9, 1000, 1.0, 0.8) == last       # the last stage stays


def _standing_feet(T_: int, slide_per_frame=0.0, lift=0.0, pitch=None):
    """Joints/quats of the standing pose over T_ frames, the feet moved by hand."""
    m = ML.standing_motion(T_)
    lib = ML.from_motions([m])
    joints = np.array(lib.joints)
    quats = np.array(lib.global_quats)
    fj = list(H.FOOT_JOINTS)
    for t in range(T_):
        joints[t, fj, 0] += slide_per_frame * t
        joints[t, fj, 2] += lift
        if pitch is not None:
            quats[t, fj] = np.asarray(R.quat_mul(
                jnp.asarray(pitch(t)), jnp.asarray(quats[t, fj])))
    return joints[None], quats[None]


def test_skating_breakdown_separates_slide_and_air():
    valid = np.ones((1, 20), bool)
    j, q = _standing_feet(20)
    still = SK.breakdown(j, q, j, valid)
    assert still["skating"] == pytest.approx(0.0, abs=1e-6) and still["contact_pairs"] > 0
    # the whole foot slides 4 mm a frame on the floor: all of it is the sole sliding
    j, q = _standing_feet(20, slide_per_frame=0.004)
    r = SK.breakdown(j, q, j, valid)
    assert r["skating"] == pytest.approx(4.0, abs=1e-3)
    assert r["sole_slide"] == pytest.approx(4.0, abs=1e-3) and r["airborne"] == 0.0
    assert r["reference"] == pytest.approx(4.0, abs=1e-3)     # the reference slid the same
    # lifted 3 cm (inside the metric's contact heights, off the floor): airborne
    j, q = _standing_feet(20, slide_per_frame=0.004, lift=0.03)
    r = SK.breakdown(j, q, j, valid)
    assert r["airborne"] == pytest.approx(r["skating"]) and r["sole_slide"] == 0.0
    # the sum of the parts is the metric
    for r in (still, r):
        assert r["sole_slide"] + r["pivot"] + r["airborne"] == pytest.approx(r["skating"])

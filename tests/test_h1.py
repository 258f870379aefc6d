"""The Unitree H1 model (envs/h1.py) and the JAX retargeting onto it (envs/retarget.py).

Unitree's MJCF from ../shared/models/unitree_h1 (or $HUMANX_H1_DIR), else the meshless copy in
envs/unitree_h1 (so these run in a clean clone too); the mesh test skips without the meshes.
CMU tests skip without ../shared/data/cmu; the mink test skips without mink (the dev extra).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from envs import h1
from envs import humanoid as H
from humanx_jax import skeleton as S
from humanx_jax.motion import MotionFormatError

try:
    h1.model_dir()
except FileNotFoundError as e:  # pragma: no cover - the shared folder is there in CI
    pytest.skip(f"no H1 model: {e}", allow_module_level=True)

from envs import retarget as RT  # noqa: E402  (needs the model folder)

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu" / "iclone"
T = 48                      # frames of every retargeted test clip (one compiled shape)
OPT0 = {"xla_backend_optimization_level": "0"}


@pytest.fixture(scope="module")
def model():
    return h1.build_model(meshes=False)


@pytest.fixture(scope="module")
def raw():
    """Unitree's MJCF compiled as it is (its visual meshes left out: they carry no dynamics,
    test_meshes_are_visual_only)."""
    return h1.strip_meshes(mujoco.MjSpec.from_file(str(h1.model_dir() / h1.MODEL_FILE))).compile()


def _compiled(config=RT.RetargetConfig(), batched=False, example=None, **kw):
    """retarget_fn compiled at XLA optimisation level 0 (8 s instead of 22 s on the shared
    2-core CPU; same results) for the shape of ``example`` (default one (T, 22, 3) clip)."""
    if example is None:
        example = np.zeros((T, 22, 3), np.float32)
    return RT.retarget_fn(config=config, batched=batched).lower(example, **kw).compile(OPT0)


@pytest.fixture(scope="module")
def retarget_jit():
    c = _compiled()
    return lambda j: c(np.asarray(j, np.float32))


def _name(m, kind, i):
    return mujoco.mj_id2name(m, kind, i)


def test_model_keeps_limits_and_torque_limits(model, raw):
    assert (model.nq, model.nv, model.nu) == (h1.NQ, h1.NV, h1.NUM_HINGES)
    names = [_name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(1, model.njnt)]
    assert tuple(names) == h1.JOINT_NAMES
    # joint ranges: Unitree's, all limited
    np.testing.assert_array_equal(h1.joint_range(model), raw.jnt_range[1:])
    assert model.jnt_limited[1:].all()
    # position servos: ctrl = target angle inside the joint range, force limited by the motor's
    # torque range from the MJCF
    np.testing.assert_array_equal(model.actuator_ctrlrange, raw.jnt_range[1:])
    assert model.actuator_ctrllimited.all() and model.actuator_forcelimited.all()
    np.testing.assert_array_equal(model.actuator_forcerange, raw.actuator_ctrlrange)
    np.testing.assert_array_equal(model.actuator_trnid[:, 0], np.arange(1, model.njnt))
    kp, kv = model.actuator_gainprm[:, 0], -model.actuator_biasprm[:, 2]
    np.testing.assert_allclose(np.c_[kp, kv], h1.PD_GAINS)
    np.testing.assert_allclose(-model.actuator_biasprm[:, 1], kp)
    assert np.all((kp[:11] >= 40) & (kp[:11] <= 300)) and np.all(kp[11:] <= 100)
    # same inertias and tree as Unitree's model; project timing and solver
    np.testing.assert_array_equal(model.body_mass[: raw.nbody], raw.body_mass)
    np.testing.assert_array_equal(model.body_pos[: raw.nbody], raw.body_pos)
    assert model.opt.timestep == pytest.approx(H.TIMESTEP)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert (model.opt.iterations, model.opt.ls_iterations) == (H.SOLVER_ITERATIONS,
                                                               H.SOLVER_LS_ITERATIONS)


def test_contacts_are_foot_floor_pairs_only(model):
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, h1.FLOOR_GEOM)
    feet = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in h1.FOOT_GEOMS}
    assert model.npair == 6
    assert {(int(a), int(b)) for a, b in zip(model.pair_geom1, model.pair_geom2)} == \
        {(floor, g) for g in feet}
    d = mujoco.MjData(model)
    d.qpos[:] = h1.default_qpos(model)
    d.qpos[2] -= 0.002
    mujoco.mj_forward(model, d)
    assert d.ncon >= 6
    for c in d.contact[: d.ncon]:
        assert c.geom1 == floor and c.geom2 in feet
    # default_qpos stands with the lowest foot point on the floor
    d.qpos[:] = h1.default_qpos(model)
    mujoco.mj_kinematics(model, d)
    assert h1.foot_bottom(model, d) == pytest.approx(0.0, abs=1e-9)


def test_mocap_actor_does_not_collide(model):
    m = h1.build_model(with_actor=True, meshes=False)
    assert m.nmocap == 22 and m.nq == model.nq and m.nu == model.nu and m.npair == model.npair
    ids = H.actor_body_ids(m)
    actor_geoms = np.where(np.isin(m.geom_bodyid, ids))[0]
    assert len(actor_geoms) == 22
    assert np.all(m.geom_contype[actor_geoms] == 0) and np.all(m.geom_conaffinity[actor_geoms] == 0)
    assert np.all(m.geom_group[actor_geoms] == H.ACTOR_GEOM_GROUP)
    # the actor right inside the robot and under the floor changes no contact and no force
    d, d0 = mujoco.MjData(m), mujoco.MjData(model)
    for dd, mm in ((d, m), (d0, model)):
        dd.qpos[:] = h1.default_qpos(mm)
        dd.qpos[2] -= 0.003
    d.mocap_pos[H.actor_mocap_ids(m)] = H.rest_joint_positions() - np.array([0, 0, 0.02])
    mujoco.mj_forward(m, d)
    mujoco.mj_forward(model, d0)
    assert d.ncon == d0.ncon > 0
    for c in d.contact[: d.ncon]:
        assert c.geom1 not in actor_geoms and c.geom2 not in actor_geoms
    np.testing.assert_allclose(d.qacc, d0.qacc, atol=1e-6)


@pytest.mark.skipif(not h1.has_meshes(), reason="the H1 folder has no meshes (the bundled copy)")
def test_meshes_are_visual_only(model):
    full = h1.build_model(meshes=True)
    assert full.nmesh == 21 and model.nmesh == 0
    mesh_geoms = full.geom_type == mujoco.mjtGeom.mjGEOM_MESH
    assert np.all(full.geom_contype[mesh_geoms] == 0)
    np.testing.assert_array_equal(full.body_mass, model.body_mass)
    np.testing.assert_array_equal(full.body_inertia, model.body_inertia)


def test_missing_model_folder_says_where_and_how(monkeypatch, tmp_path):
    monkeypatch.setenv(h1.ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="nowhere.*HUMANX_H1_DIR"):
        h1.build_model()
    monkeypatch.setenv(h1.ENV_VAR, str(tmp_path))
    with pytest.raises(FileNotFoundError, match="has no h1.xml.*HUMANX_H1_DIR"):
        h1.model_dir()
    monkeypatch.delenv(h1.ENV_VAR)
    if (h1.DEFAULT_DIR / "h1.xml").is_file():
        assert h1.model_dir() == h1.DEFAULT_DIR
    # away from ../shared: the meshless copy in the package, Unitree's file unchanged
    monkeypatch.setattr(h1, "DEFAULT_DIR", tmp_path / "no_shared")
    assert h1.model_dir() == h1.BUNDLED_DIR and not h1.has_meshes()
    assert (h1.BUNDLED_DIR / "LICENSE").read_text().startswith("Copyright (c) 2016-2023")
    bare = h1.build_model(meshes=False)
    assert bare.nq == h1.NQ and bare.nu == h1.NUM_HINGES
    with pytest.raises(FileNotFoundError, match="visual meshes"):
        h1.build_model(meshes=True)


def test_missing_meshes_are_one_clear_error_and_the_meshless_model_builds(monkeypatch, tmp_path):
    """A folder with Unitree's h1.xml but not its assets/: the simulation model builds, drawing
    the robot is a FileNotFoundError that says what is missing and where to point."""
    shutil.copy(h1.model_dir() / h1.MODEL_FILE, tmp_path / h1.MODEL_FILE)
    monkeypatch.setenv(h1.ENV_VAR, str(tmp_path))
    bare = h1.build_model(meshes=False)
    assert bare.nq == h1.NQ and bare.nu == h1.NUM_HINGES and bare.nmesh == 0
    with pytest.raises(FileNotFoundError, match=r"lacks 21 of the H1's 21 visual meshes "
                       r"\(first: pelvis.stl\).*HUMANX_H1_DIR"):
        h1.build_model(meshes=True)


def test_steps_in_mjx_like_mujoco(model):
    """Real MJX: 8 physics steps of PD control holding the standing pose (with the mocap actor),
    equal to MuJoCo C's steps."""
    from mujoco import mjx

    m = h1.build_model(with_actor=True, meshes=False)
    mx = mjx.put_model(m)
    d = mujoco.MjData(m)
    d.qpos[:] = h1.default_qpos(m)
    d.ctrl[:] = d.qpos[7:]
    dx = mjx.put_data(m, d)

    def rollout(dx):
        return jax.lax.fori_loop(0, 8, lambda _, x: mjx.step(mx, x), dx)

    out = jax.jit(rollout).lower(dx).compile(OPT0)(dx)
    for _ in range(8):
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(np.asarray(out.qpos)))
    np.testing.assert_allclose(np.asarray(out.qpos), d.qpos, atol=2e-4)
    assert abs(float(out.qpos[2]) - h1.default_qpos(m)[2]) < 0.03   # on its feet


# ------------------------------------------------------------------------------ retargeting
def test_fk_equals_mujoco():
    m = RT.keypoint_model()
    kin = RT.kinematics_from_model(m)
    rng = np.random.default_rng(0)
    qpos = np.zeros((6, m.nq))
    qpos[:, :3] = rng.normal(size=(6, 3))
    quat = rng.normal(size=(6, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 7:] = rng.uniform(kin.lower, kin.upper, (6, h1.NUM_HINGES))
    fk = jax.jit(jax.vmap(lambda q: RT.forward_kinematics(kin, q[:3], RT.matrix_from_quat(q[3:7]),
                                                          q[7:])[:2]))
    pos, rot = fk(jnp.asarray(qpos, jnp.float32))
    kp = np.asarray(RT.keypoints_from_qpos(kin, jnp.asarray(qpos, jnp.float32)))
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"kp_{n}") for n in RT.KEYPOINT_NAMES]
    d = mujoco.MjData(m)
    for i, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(pos[i], d.xpos[kin.body_ids], atol=1e-5)
        np.testing.assert_allclose(rot[i], d.xmat[kin.body_ids].reshape(-1, 3, 3), atol=1e-5)
        np.testing.assert_allclose(kp[i], d.site_xpos[sites], atol=1e-5)
    # the root quaternion round trip
    np.testing.assert_allclose(np.abs(np.asarray(RT.quat_from_matrix(RT.matrix_from_quat(
        jnp.asarray(qpos[:, 3:7], jnp.float32))))), np.abs(qpos[:, 3:7]), atol=1e-5)


def test_person_height_matches_skeleton():
    from humanx_jax.data import synth
    j = synth.generate_clip("wave_back", 3).reactor.joints
    assert float(RT.person_height(jnp.asarray(j))) == pytest.approx(S.standing_height(j),
                                                                     rel=1e-5)
    assert RT.robot_height(RT.default_model()) == pytest.approx(1.797, abs=0.01)


def _check(out, T_, bar=0.05):
    assert out.qpos.shape == (T_, 26) and out.keypoints.shape == (T_, 13, 3)
    assert out.targets.shape == (T_, 13, 3) and out.error.shape == (T_, 13)
    q = np.asarray(out.qpos)
    assert np.all(np.isfinite(q))
    np.testing.assert_allclose(np.linalg.norm(q[:, 3:7], axis=1), 1.0, atol=1e-5)
    assert RT.limit_violations(RT.default_kinematics(), q, tol=0.0) == 0
    err = float(np.asarray(out.error).mean())
    assert err <= bar, err
    return err


def test_retarget_synthetic_clip(retarget_jit):
    from humanx_jax.data import synth
    j = synth.generate_clip("handshake", 0).reactor.joints[:T]
    out = retarget_jit(j)
    _check(out, T, bar=0.05)
    feet = RT.foot_metrics(RT.default_model(), np.asarray(out.qpos))
    assert feet["min_foot_z"] > -0.03 and abs(feet["mean_low_foot_z"]) < 0.03, feet


@pytest.mark.skipif(not CMU.is_dir(), reason="no ../shared/data/cmu")
def test_retarget_cmu_walk(retarget_jit):
    from humanx_jax.data.bvh import load_bvh
    j = RT.check_joints(load_bvh(CMU / "002_01.bvh").joints[:T], "002_01")
    out = retarget_jit(j)
    _check(out, T, bar=0.05)
    feet = RT.foot_metrics(RT.default_model(), np.asarray(out.qpos))
    assert feet["min_foot_z"] > -0.03 and abs(feet["mean_low_foot_z"]) < 0.03, feet
    # the robot walks where the person walks (pelvis path at the leg-length scale)
    path = np.asarray(out.qpos)[[0, -1], :2]
    want = np.asarray(out.targets)[[0, -1], 0, :2]
    np.testing.assert_allclose(path, want, atol=0.08)


def test_retarget_jit_vmap_batched_equals_single(retarget_jit):
    from humanx_jax.data import synth
    clips = np.stack([synth.generate_clip(k, 1).reactor.joints[:T]
                      for k in ("bow", "push")]).astype(np.float32)
    # explicit per-clip scale and centre (batched too), here the defaults
    scale = jnp.stack([RT.scale_for(jnp.asarray(c)) for c in clips])
    center = jnp.asarray(clips[:, 0, 0, :2])
    batched = _compiled(batched=True, example=clips, scale=scale, center=center)(
        clips, scale=scale, center=center)
    assert batched.qpos.shape == (2, T, 26) and batched.scale.shape == (2,)
    for b in range(2):
        single = retarget_jit(clips[b])
        np.testing.assert_allclose(batched.qpos[b], single.qpos, atol=2e-4)
        np.testing.assert_allclose(batched.scale[b], single.scale, rtol=1e-6)


def test_temporal_smoothing_reduces_jitter(retarget_jit):
    import dataclasses
    from humanx_jax.data import synth
    j = synth.generate_clip("dance_mirror", 2).reactor.joints[:T].astype(np.float32)
    rough = _compiled(dataclasses.replace(RT.RetargetConfig(), smooth=0.0, smooth_root=0.0))
    acc = [np.abs(np.diff(np.asarray(out.qpos)[:, 7:], 2, axis=0)).mean()
           for out in (rough(j), retarget_jit(j))]
    assert acc[1] < 0.9 * acc[0], acc


def test_bad_input_is_rejected_clearly():
    j = np.asarray(S.standing_pose(), np.float32)[None].repeat(5, 0)
    assert RT.check_joints(j).shape == (5, 22, 3)
    bad = j.copy()
    bad[2, 3] = np.nan
    with pytest.raises(MotionFormatError, match=r"clip.*cannot retarget.*NaN.*\[2\]"):
        RT.check_joints(bad, "clip")
    with pytest.raises(MotionFormatError, match=r"\(T, 22, 3\)"):
        RT.check_joints(j[:, :20])
    with pytest.raises(MotionFormatError, match="height"):
        RT.check_joints(j * 100.0)              # centimetres
    with pytest.raises(ValueError, match="scaling"):
        RT.targets(j, 1.0, np.zeros(2), scaling="nope")


@pytest.mark.skipif(not CMU.is_dir(), reason="no ../shared/data/cmu")
def test_against_mink_on_cmu(retarget_jit):
    """mink (differential IK, the field's reference) on the same keypoint targets: ours is
    within 1 cm of its mean keypoint error, neither leaves the joint ranges, and ours keeps the
    feet nearer the floor (mink has no floor term)."""
    pytest.importorskip("mink")
    from humanx_jax.data.bvh import load_bvh
    j = load_bvh(CMU / "002_01.bvh").joints[:T]
    ours = retarget_jit(j)
    tk = np.asarray(ours.targets)[:16]
    q_mink, fps = RT.mink_retarget(tk, iters=3)
    assert fps > 0
    kin = RT.default_kinematics()
    e_mink = np.linalg.norm(np.asarray(RT.keypoints_from_qpos(
        kin, jnp.asarray(q_mink, jnp.float32))) - tk, axis=-1).mean()
    e_ours = float(np.asarray(ours.error)[:16].mean())
    assert e_mink < 0.05 and e_ours < e_mink + 0.01, (e_ours, e_mink)
    assert RT.limit_violations(kin, q_mink, tol=1e-3) == 0
    m = RT.default_model()
    f_ours = RT.foot_metrics(m, np.asarray(ours.qpos)[:16])
    f_mink = RT.foot_metrics(m, q_mink)
    assert f_ours["min_foot_z"] >= f_mink["min_foot_z"] - 0.005, (f_ours, f_mink)

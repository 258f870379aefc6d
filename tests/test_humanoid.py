"""envs/humanoid.py: the MjSpec-built SMPL-like humanoid (CPU MuJoCo for structure, real MJX for
the standing PD test)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from envs import humanoid as H
from humanx_jax import skeleton as S


@pytest.fixture(scope="module")
def model():
    return H.build_model()


def _name(m, obj, i):
    return mujoco.mj_id2name(m, obj, int(i))


def test_compiles_with_24_bodies_and_index_maps(model):
    m = model
    assert isinstance(H.build_spec(), mujoco.MjSpec)
    assert m.nbody == 1 + H.NUM_BODIES == 25
    assert tuple(_name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, m.nbody)) == H.BODY_NAMES
    for j, n in enumerate(S.JOINT_NAMES):
        assert _name(m, mujoco.mjtObj.mjOBJ_BODY, H.BODY_OF_JOINT[j]) == n
        # body tree = skeleton tree
        if j > 0:
            assert m.body_parentid[H.BODY_OF_JOINT[j]] == H.BODY_OF_JOINT[S.PARENTS[j]]
    for h, n in enumerate(H.HAND_NAMES):
        assert _name(m, mujoco.mjtObj.mjOBJ_BODY, H.HAND_BODIES[h]) == n
        assert m.body_parentid[H.HAND_BODIES[h]] == H.BODY_OF_JOINT[H.HAND_PARENT[h]]
        assert m.body_jntnum[H.HAND_BODIES[h]] == 0  # welded to the wrist
    # root free joint at the pelvis, 3 hinges per other joint, one position actuator per hinge
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.jnt_bodyid[0] == H.BODY_OF_JOINT[0]
    assert m.njnt == 1 + 63 and m.nq == 7 + 63 and m.nv == 6 + 63 and m.nu == H.NUM_ACTUATORS == 63
    for j in range(1, S.NUM_JOINTS):
        for a, ax in enumerate(H.AXES):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{S.JOINT_NAMES[j]}_{ax}")
            assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
            assert m.jnt_bodyid[jid] == H.BODY_OF_JOINT[j]
            np.testing.assert_array_equal(m.jnt_axis[jid], np.eye(3)[a])
            assert m.jnt_qposadr[jid] == H.QPOS_OF_JOINT[j, a]
            assert m.jnt_dofadr[jid] == H.DOF_OF_JOINT[j, a]
            act = H.ACTUATOR_OF_JOINT[j, a]
            assert m.actuator_trnid[act, 0] == jid          # actuator k drives qpos[7 + k]
            assert H.ACTUATOR_JOINT[act] == j and H.ACTUATOR_AXIS[act] == a
            assert not m.jnt_limited[jid] and not m.actuator_ctrllimited[act]  # JOINT_LIMITS off
    np.testing.assert_array_equal(np.sort(H.QPOS_OF_JOINT[1:].ravel()), 7 + np.arange(63))
    np.testing.assert_array_equal(H.QPOS_OF_JOINT[list(H.HINGED_JOINTS)].ravel(), 7 + np.arange(63))


def test_physics_options_and_gains(model):
    m = model
    assert m.opt.timestep == pytest.approx(1 / 120)
    assert H.SUBSTEPS == 4 and H.CONTROL_DT == pytest.approx(1 / 30)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.iterations == H.SOLVER_ITERATIONS and m.opt.ls_iterations == H.SOLVER_LS_ITERATIONS

    def gains(name):
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        # position actuator: force = kp * ctrl - kp * q - kv * qdot
        return m.actuator_gainprm[a, 0], -m.actuator_biasprm[a, 2]

    assert gains("L_knee_y") == pytest.approx((800, 80))
    assert gains("R_hip_x") == pytest.approx((800, 80))
    assert gains("spine2_z") == pytest.approx((1000, 100))
    assert gains("L_elbow_z") == pytest.approx((500, 50))
    assert gains("neck_y") == pytest.approx((500, 50))
    assert gains("R_wrist_x") == pytest.approx((300, 30))


@pytest.mark.parametrize("scale", [1.0, 0.85, 1.2])
def test_rest_joint_positions_and_soles(scale):
    m = H.build_model(scale)
    d = mujoco.MjData(m)
    np.testing.assert_allclose(m.qpos0, H.default_qpos(m))
    d.qpos[:] = H.default_qpos(m)
    mujoco.mj_kinematics(m, d)
    # body frames at the skeleton joints: REST_POSITIONS * scale, shifted down by the sole offset
    want = S.REST_POSITIONS * scale - np.array([0, 0, H.REST_FOOT_Z * scale])
    np.testing.assert_allclose(H.joint_positions(d), want, atol=1e-3)
    np.testing.assert_allclose(H.rest_joint_positions(scale), want, atol=1e-6)
    assert d.qpos[2] == pytest.approx(H.standing_root_height(scale))
    # soles on z = 0 (foot boxes' bottoms), toe joints on the floor, ankles SOLE_BELOW_ANKLE up
    for g in ("L_ankle_geom", "R_ankle_geom", "L_foot_geom", "R_foot_geom"):
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners = d.geom_xpos[gid] + (signs * m.geom_size[gid]) @ d.geom_xmat[gid].reshape(3, 3).T
        assert corners[:, 2].min() == pytest.approx(0.0, abs=1e-6), g
    jp = H.joint_positions(d)
    np.testing.assert_allclose(jp[[10, 11], 2], 0.0, atol=1e-6)
    np.testing.assert_allclose(jp[[7, 8], 2], H.SOLE_BELOW_ANKLE * scale, atol=1e-6)
    assert H.SOLE_BELOW_ANKLE == pytest.approx(0.056, abs=1e-6)
    # in the rest pose only the soles touch the floor: no other contact-pair geom penetrates
    mujoco.mj_forward(m, d)
    assert m.ngeom == 25  # floor + 22 joints + 2 hands
    for c in d.contact[: d.ncon]:
        other = c.geom2 if c.geom1 == 0 else c.geom1
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other) in (
            "L_ankle_geom", "R_ankle_geom", "L_foot_geom", "R_foot_geom")
        assert c.dist > -1e-6


@pytest.mark.parametrize("scale", [0.8, 1.15])
def test_masses_scale_with_cube(model, scale):
    m1 = model
    assert m1.body_mass.sum() == pytest.approx(H.TOTAL_MASS)
    assert 60 < H.TOTAL_MASS < 80
    ms = H.build_model(scale)
    assert ms.body_mass.sum() == pytest.approx(H.TOTAL_MASS * scale ** 3, rel=1e-6)
    np.testing.assert_allclose(ms.body_mass[1:], m1.body_mass[1:] * scale ** 3, rtol=1e-6)
    np.testing.assert_allclose(ms.body_inertia[1:], m1.body_inertia[1:] * scale ** 5, rtol=1e-4)
    # plausible segments: thigh 7 kg, chest the heaviest body, every moving body has mass
    thigh = m1.body_mass[H.BODY_OF_JOINT[1]]
    assert 5 < thigh < 9 and m1.body_mass[1:].min() > 0.05
    assert m1.body_mass[H.BODY_OF_JOINT[9]] == m1.body_mass[1:].max()


def test_contacts_only_with_the_floor(model):
    m = model
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, H.FLOOR_GEOM)
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)  # pairs only
    assert m.npair == len(H.CONTACT_GEOMS) == 9
    names = set()
    for p in range(m.npair):
        g1, g2 = m.pair_geom1[p], m.pair_geom2[p]
        assert floor in (g1, g2)
        names.add(_name(m, mujoco.mjtObj.mjOBJ_GEOM, g2 if g1 == floor else g1))
    assert names == set(H.CONTACT_GEOMS)
    # feet are boxes; shins, hands, pelvis in the list
    for g in ("L_ankle_geom", "R_foot_geom", "L_hand_geom"):
        assert (m.geom_type[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)]
                == mujoco.mjtGeom.mjGEOM_BOX)
    # crossing limbs (both arms swung through the chest and each other) make no contact
    d = mujoco.MjData(m)
    d.qpos[:] = H.default_qpos(m)
    d.qpos[H.QPOS_OF_JOINT[16, 2]] = -2.0    # L shoulder swings the arm forward across the chest
    d.qpos[H.QPOS_OF_JOINT[17, 2]] = 2.0
    d.qpos[2] -= 0.005                       # press the soles 5 mm into the floor
    mujoco.mj_forward(m, d)
    mujoco.mj_kinematics(m, d)
    wl, wr = H.joint_positions(d)[[20, 21]]
    assert wl[0] > 0.3 and wl[1] < 0 < wr[1]  # the hands really did cross in front
    assert d.ncon >= 8                          # 4 corners per sole box
    for c in d.contact[: d.ncon]:
        assert floor in (c.geom1, c.geom2)


def test_actor_mocap_bodies_do_not_collide(model):
    m = H.build_model(with_actor=True)
    assert m.nbody == 1 + 24 + 22 and m.nmocap == 22 and m.nq == model.nq and m.nu == model.nu
    ids = H.actor_body_ids(m)
    assert ([_name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in ids]
            == [f"actor_{n}" for n in S.JOINT_NAMES])
    assert np.all(m.body_mocapid[ids] >= 0)
    np.testing.assert_array_equal(H.actor_mocap_ids(m), m.body_mocapid[ids])
    # the humanoid's index maps still hold with the actor added
    for j, n in enumerate(S.JOINT_NAMES):
        assert _name(m, mujoco.mjtObj.mjOBJ_BODY, H.BODY_OF_JOINT[j]) == n
    actor_geoms = np.where(np.isin(m.geom_bodyid, ids))[0]
    assert len(actor_geoms) == 22
    assert np.all(m.geom_contype[actor_geoms] == 0) and np.all(m.geom_conaffinity[actor_geoms] == 0)
    assert np.all(m.geom_group[actor_geoms] == H.ACTOR_GEOM_GROUP)
    assert m.npair == model.npair
    # the actor placed right inside the humanoid (and below the floor) adds no contact
    d, d0 = mujoco.MjData(m), mujoco.MjData(model)
    for dd, mm in ((d, m), (d0, model)):
        dd.qpos[:] = H.default_qpos(mm)
        dd.qpos[2] -= 0.003
    d.mocap_pos[H.actor_mocap_ids(m)] = H.rest_joint_positions() - np.array([0, 0, 0.02])
    mujoco.mj_forward(m, d)
    mujoco.mj_forward(model, d0)
    assert d.ncon == d0.ncon > 0
    for c in d.contact[: d.ncon]:
        assert c.geom1 not in actor_geoms and c.geom2 not in actor_geoms
    np.testing.assert_allclose(d.qacc, d0.qacc, atol=1e-6)
    # driving the actor: mocap rows 0..21 in joint order take FK positions / global rotations;
    # each bone capsule then spans its joint and its first child
    np.testing.assert_array_equal(H.actor_mocap_ids(m), np.arange(22))
    rng = np.random.default_rng(1)
    from humanx_jax import rotations as R
    lq = np.asarray(H.hinge_angles_to_quats(rng.uniform(-0.6, 0.6, (22, 3))))
    pos, glob = S.forward_kinematics(lq, np.array([1.0, 2.0, 0.9]), S.rest_offsets())
    d.mocap_pos[:22], d.mocap_quat[:22] = np.asarray(pos), np.asarray(R.quat_normalize(glob))
    mujoco.mj_kinematics(m, d)
    pos = np.asarray(pos)
    for j, c in ((1, 4), (4, 7), (16, 18), (18, 20), (3, 6), (12, 15)):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"actor_{S.JOINT_NAMES[j]}_geom")
        np.testing.assert_allclose(d.geom_xpos[g], 0.5 * (pos[j] + pos[c]), atol=1e-3)


def test_qpos_and_project_pose_agree_with_skeleton_fk(model):
    """MuJoCo's kinematics of qpos_from_pose(q) == skeleton.forward_kinematics(q) (positions and
    global rotations), for random poses; and the hinge-angle round trip."""
    from humanx_jax import rotations as R

    rng = np.random.default_rng(0)
    ang = rng.uniform(-0.7, 0.7, (5, 22, 3)).astype(np.float32)
    lq = np.array(H.hinge_angles_to_quats(ang))
    lq[:, 0] = np.asarray(R.quat_normalize(rng.normal(size=(5, 4))))
    root = rng.normal(size=(5, 3)).astype(np.float32)
    qpos = np.asarray(H.qpos_from_pose(lq, root))
    assert qpos.shape == (5, 70)
    pos, glob = S.forward_kinematics(lq, root, S.rest_offsets())
    d = mujoco.MjData(model)
    for i in range(5):
        d.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, d)
        np.testing.assert_allclose(H.joint_positions(d), np.asarray(pos[i]), atol=1e-5)
        mj_q = d.xquat[H.BODY_OF_JOINT]
        dots = np.abs(np.sum(mj_q * np.asarray(glob[i]), -1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(H.quats_to_hinge_angles(lq[:, 1:])), ang[:, 1:],
                               atol=1e-5)
    lq2, root2 = H.pose_from_qpos(qpos)
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(lq2) * lq, -1)), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(root2), root, atol=1e-6)
    np.testing.assert_allclose(np.asarray(H.hinge_targets(lq)), qpos[:, 7:], atol=1e-6)
    with pytest.raises(ValueError, match="humanoid.py"):
        H.pose_from_qpos(np.zeros(69))


def test_hinge_signs_match_the_documented_ranges(model):
    """Knee flexion (+y) swings the shin back, hip flexion (-y) the thigh forward, left elbow
    flexion (-z) the forearm forward; right side mirrored."""
    d = mujoco.MjData(model)

    def pos_with(**hinges):
        d.qpos[:] = H.default_qpos(model)
        for name, v in hinges.items():
            j, ax = name.rsplit("_", 1)
            d.qpos[H.QPOS_OF_JOINT[S.JOINT_INDEX[j], H.AXES.index(ax)]] = v
        mujoco.mj_kinematics(model, d)
        return H.joint_positions(d).copy()

    rest = pos_with()
    assert pos_with(L_knee_y=1.0)[7, 0] < rest[7, 0] - 0.2
    assert pos_with(R_hip_y=-1.0)[5, 0] > rest[5, 0] + 0.2
    assert pos_with(L_elbow_z=-1.0)[20, 0] > rest[20, 0] + 0.15
    assert pos_with(R_elbow_z=1.0)[21, 0] > rest[21, 0] + 0.15
    assert pos_with(spine1_y=0.5)[15, 0] > rest[15, 0] + 0.15
    # mirrored ranges: right = left reflected across the x-z plane
    np.testing.assert_allclose(H.JOINT_RANGES[17, 0], -H.JOINT_RANGES[16, 0, ::-1])
    np.testing.assert_allclose(H.JOINT_RANGES[17, 1], H.JOINT_RANGES[16, 1])
    assert H.JOINT_RANGES[4, 1, 1] > np.deg2rad(120) and H.JOINT_RANGES[4, 1, 0] <= 0


def test_stands_under_pd_in_mjx(model):
    """Real MJX: 240 physics steps (2 s) of PD control at the rest pose under jit."""
    from mujoco import mjx

    mx = mjx.put_model(model)
    q0 = jnp.asarray(H.default_qpos(model))
    d = mjx.make_data(mx).replace(qpos=q0, ctrl=jnp.zeros(model.nu))  # targets: rest hinges

    def rollout(d):
        def f(d, _):
            d = mjx.step(mx, d)
            return d, (d.qpos[:3], d.qpos[3])
        return jax.lax.scan(f, d, None, length=240)

    # XLA's CPU backend at optimisation level 0 compiles mjx.step in ~half the time (measured
    # 21 s vs 37 s on the shared 2-core CPU; the 240 steps then run in 0.8 s instead of 0.3 s)
    # and gives the same trajectory.
    compiled = jax.jit(rollout).lower(d).compile({"xla_backend_optimization_level": "0"})
    dN, (root, qw) = compiled(d)
    root, qw = np.asarray(root), np.asarray(qw)
    assert np.all(np.isfinite(root))
    z0 = H.standing_root_height()
    assert np.abs(root[:, 2] - z0).max() < 0.05, (root[:, 2].min(), root[:, 2].max())
    assert np.abs(root[-1, :2]).max() < 0.05          # no drifting
    assert np.abs(qw).min() > np.cos(np.deg2rad(10) / 2)  # stays upright (tilt < 10 deg)
    # toes still planted at z ~ 0 (within 1 cm), joint_positions works on mjx.Data
    jp = np.asarray(H.joint_positions(dN))
    assert jp.shape == (22, 3)
    np.testing.assert_allclose(jp[[10, 11], 2], 0.0, atol=0.01)


def test_joint_limits_option():
    """With joint_limits=True the hinges and actuator targets are limited to JOINT_RANGES."""
    m = H.build_model(1.0, joint_limits=True)
    for j in range(1, S.NUM_JOINTS):
        for a, ax in enumerate(H.AXES):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{S.JOINT_NAMES[j]}_{ax}")
            lo, hi = m.jnt_range[jid]
            assert m.jnt_limited[jid] and lo < 0 <= hi + 1e-9 and hi - lo > np.deg2rad(15)
            np.testing.assert_allclose(lo, H.JOINT_RANGES[j, a, 0], atol=1e-6)
            np.testing.assert_allclose(m.actuator_ctrlrange[H.ACTUATOR_OF_JOINT[j, a]], [lo, hi])


def test_pd_targets_wrap_and_lead():
    """Targets are the reference angles nearest the current ones (2 pi wraps), plus the
    residual, plus PD_LEAD * hinge velocity clipped to PD_LEAD_MAX."""
    ang = np.zeros(63, np.float32)
    ang[0], ang[5] = np.pi - 0.1, 0.3                  # first hinge near +pi
    lq = np.zeros((22, 4), np.float32)
    lq[:, 0] = 1.0
    hq = np.asarray(H.hinge_angles_to_quats(ang.reshape(21, 3)))
    lq[list(H.HINGED_JOINTS)] = hq
    cur = np.zeros(63, np.float32)
    # just across -pi: 0.15 rad away, not 2pi - 0.15
    cur[0] = -np.pi + 0.05
    t = np.asarray(H.pd_targets(cur, lq))
    np.testing.assert_allclose(t[0], -np.pi - 0.1, atol=1e-5)
    np.testing.assert_allclose(t[5], 0.3, atol=1e-5)
    vel = np.zeros(63, np.float32)
    vel[5], vel[6] = 2.0, -40.0
    t2 = np.asarray(H.pd_targets(cur, lq, 0.05, vel))
    np.testing.assert_allclose(t2[5], 0.3 + 0.05 + H.PD_LEAD * 2.0, atol=1e-5)
    np.testing.assert_allclose(t2[6], t[6] + 0.05 - H.PD_LEAD_MAX, atol=1e-5)
    # kp (ctrl - q) - kv qd == kp (q_ref - q) + kv (qd_ref - qd) with kv / kp = PD_LEAD
    np.testing.assert_allclose(H.PD_GAINS[1:, 1] / H.PD_GAINS[1:, 0], H.PD_LEAD)


def test_gimbal_lock_gives_continuous_targets_and_velocities():
    """A knee bending smoothly through 90 deg about its y hinge (with a little x/z): the Euler
    decomposition jumps to the other branch at y = -pi/2, but the PD targets (nearest branch to
    the current qpos) and the library's hinge velocities stay continuous; residual and lead act
    in the reference's branch (y sign flipped on a flipped joint)."""
    knee = 3 * list(H.HINGED_JOINTS).index(S.JOINT_NAMES.index("R_knee"))
    T = 21
    ang = np.zeros((T, 63), np.float32)
    ang[:, knee:knee + 3] = np.stack([np.full(T, 0.2), np.linspace(-1.3, -1.85, T),
                                      np.full(T, 0.3)], -1)   # crosses y = -pi/2 at frame ~10
    lq = np.zeros((T, 22, 4), np.float32)
    lq[..., 0] = 1.0
    lq[:, list(H.HINGED_JOINTS)] = np.asarray(H.hinge_angles_to_quats(ang.reshape(T, 21, 3)))
    canon = np.asarray(H.hinge_targets(lq))
    assert np.abs(np.diff(canon[:, knee], axis=0)).max() > 2.5         # the decomposition flips
    cur = ang[0].copy()
    # a body following the reference
    for t in range(T):
        ctrl = np.asarray(H.pd_targets(cur, lq[t]))
        np.testing.assert_allclose(ctrl[knee:knee + 3], ang[t, knee:knee + 3], atol=1e-4)
        cur = ctrl
    vel = np.asarray(H.hinge_velocities(canon, 30.0))
    # ~0.8 rad/s, no 90 rad/s spike
    assert np.abs(vel).max() < 30.0 * 0.03
    # past the lock the canonical branch is the flipped one: residual / lead y acts with sign -1
    late = ang[-1].copy()
    r = np.zeros(63, np.float32)
    r[knee + 1] = 0.05
    ctrl = np.asarray(H.pd_targets(late, lq[-1], r))
    np.testing.assert_allclose(ctrl[knee + 1], late[knee + 1] - 0.05, atol=1e-4)
    np.testing.assert_allclose(H.hinge_angles_to_quats(ctrl[knee:knee + 3]),
                               H.hinge_angles_to_quats(jnp.array(canon[-1, knee:knee + 3]
                                                                 + np.array([0, 0.05, 0]))),
                               atol=1e-4)


def test_sole_points_are_the_foot_box_bottoms(model):
    """sole_points are the bottom corners of the foot geoms: in the rest pose standing on the
    floor (default_qpos) MuJoCo puts them all on z = 0."""
    d = mujoco.MjData(model)
    d.qpos[:] = H.default_qpos(model)
    mujoco.mj_kinematics(model, d)
    pts = H.sole_points(1.0)
    for k, j in enumerate(H.FOOT_JOINTS):
        b = H.BODY_OF_JOINT[j]
        world = d.xpos[b] + pts[k] @ d.xmat[b].reshape(3, 3).T
        np.testing.assert_allclose(world[:, 2], 0.0, atol=1e-5)
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{S.JOINT_NAMES[j]}_geom")
        np.testing.assert_allclose(world.mean(0)[:2], d.geom_xpos[g][:2], atol=1e-5)

"""The representation contract: recover(canonicalise(w)) == w, invariances, layout, batching."""

from __future__ import annotations

import importlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from humanx_jax import representation as rep
from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.config import RepresentationConfig
from humanx_jax.data import ik
from humanx_jax.data.ops import foot_contacts

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"
CANON = RepresentationConfig()
GLOBAL = RepresentationConfig(canonical=False)
TOL = 1e-4  # metres, the contract

_canon = jax.jit(rep.canonicalise, static_argnames="cfg")
_recover = jax.jit(rep.recover, static_argnames="cfg")
_recover_joints = jax.jit(rep.recover_joints, static_argnames="cfg")
_recover_root = jax.jit(rep.recover_root, static_argnames="cfg")


def _np_quat_mul(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw],
                    -1)


def _np_quat_rotate(q, v):
    u, w = q[..., 1:], q[..., :1]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _np_fk(q, root, off):
    """NumPy forward kinematics (float64), the same maths as skeleton.forward_kinematics."""
    pos, glob = [root], [q[:, 0]]
    for j in range(1, 22):
        p = S.PARENTS[j]
        pos.append(pos[p] + _np_quat_rotate(glob[p], np.broadcast_to(off[j], root.shape)))
        glob.append(_np_quat_mul(glob[p], q[:, j]))
    return np.stack(pos, 1)


def smooth_motion(T: int, seed: int, speed: float = 1.0, scale: float = 1.0):
    """A random smooth FK motion walking around: joints (T,22,3), local rotations (T,22,4)."""
    r = np.random.default_rng(seed)
    t = (np.arange(T) / 30.0)[:, None, None]
    aa = 0.5 * np.sin(2 * np.pi * (r.uniform(0.2, 1.5, (1, 22, 3)) * t
                                   + r.uniform(0, 1, (1, 22, 3))))
    aa[:, 0, :2] *= 0.2
    aa[:, 0, 2] = r.uniform(-np.pi, np.pi) + r.uniform(-1.5, 1.5) * t[:, 0, 0]
    ang = np.linalg.norm(aa, axis=-1, keepdims=True)
    q = np.concatenate([np.cos(ang / 2), aa / np.maximum(ang, 1e-12) * np.sin(ang / 2)], -1)
    tt = t[:, 0, 0]
    root = np.stack([r.uniform(-4, 4) + speed * tt + 0.2 * np.sin(2 * tt),
                     r.uniform(-4, 4) + speed * 0.5 * np.cos(1.3 * tt),
                     0.9 * scale + 0.03 * np.sin(5 * tt)], -1)
    pos = _np_fk(q, root, S.rest_offsets(scale).astype(np.float64))
    return pos.astype(np.float32), q.astype(np.float32)


def _pair(T=60, seed=0):
    """Reactor and actor (an interaction: the actor starts 1-2 m from the reactor)."""
    r, rq = smooth_motion(T, seed)
    a, _ = smooth_motion(T, seed + 1000, speed=-0.7, scale=0.95)
    ang = np.random.default_rng(seed).uniform(-np.pi, np.pi)
    dist = 1.0 + (seed % 5) * 0.25
    shift = r[0, 0] - a[0, 0] + dist * np.array([np.cos(ang), np.sin(ang), 0.0])
    shift[2] = 0.0
    return r, (a + shift).astype(np.float32), rq


def _scene_transform64(x, shift, yaw):
    """Rotate about Z and translate in float64, then round once to float32."""
    x = np.asarray(x, np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * x[..., 0] - s * x[..., 1] + shift[0],
                     s * x[..., 0] + c * x[..., 1] + shift[1], x[..., 2]], -1).astype(np.float32)


def _roundtrip_err(r, a, rot=None, cfg=CANON):
    z, tr = _canon(r, a, rot, cfg=cfg)
    r2, a2, _ = _recover(z, tr, cfg=cfg)
    return float(np.abs(np.asarray(r2) - r).max()), float(np.abs(np.asarray(a2) - a).max()), z


def test_layout_constants_cover_z_in_order():
    groups = rep.LAYOUT.groups()
    assert list(groups) == ["root_height", "root_yaw_vel", "root_vel", "local_pos", "local_vel",
                            "rot6d", "foot_contact", "actor_root", "actor_rot", "actor_root_vel",
                            "actor_pos", "actor_vel", "actor_contact", "field"]
    sizes = [s.stop - s.start for s in groups.values()]
    assert sizes == [1, 1, 2, 63, 66, 126, 4, 3, 2, 3, 66, 66, 4, 36]
    starts = [s.start for s in groups.values()]
    assert starts == list(np.cumsum([0] + sizes[:-1]))
    assert (rep.REACTOR_DIM, rep.ACTOR_DIM, rep.FIELD_DIM, rep.FEATURE_DIM) == (263, 144, 36, 443)
    assert rep.LAYOUT.reactor == slice(0, 263) and rep.LAYOUT.actor == slice(263, 407)
    assert rep.LAYOUT.field == slice(407, 443)


@pytest.mark.parametrize("cfg", [CANON, GLOBAL], ids=["canonical", "non-canonical"])
def test_roundtrip_random_smooth_motions(cfg):
    pairs = [_pair(60, s) for s in range(4)]
    rb = np.stack([p[0] for p in pairs])
    ab = np.stack([p[1] for p in pairs])
    er, ea, z = _roundtrip_err(rb, ab, cfg=cfg)
    assert z.shape == (4, 60, 443)
    assert np.isfinite(np.asarray(z)).all()
    assert er < TOL and ea < TOL, (er, ea)


def test_given_rotations_roundtrip_and_fk():
    r, a, rq = _pair(60, 3)
    z, tr = _canon(r, a, rq, cfg=CANON)
    r2, _, rot2 = _recover(z, tr, cfg=CANON)
    m_in = np.asarray(R.quat_to_matrix(rq[:, 1:]))
    m_out = np.asarray(R.quat_to_matrix(rot2[:, 1:]))
    assert np.abs(m_in - m_out).max() < 1e-5
    # IK-derived rotations: recover gives back the IK rotations of the world joints (whose FK
    # reproduces the joints, tests/test_ik.py): joints 1..21 from 6D (local, so the same in
    # every frame of reference), the root re-derived from the recovered world joints.
    z, tr = _canon(r, a, None, cfg=CANON)
    r2, _, rot2 = _recover(z, tr, cfg=CANON)
    m_root = np.asarray(R.quat_to_matrix(jax.jit(ik.root_rotation)(r)))
    assert np.abs(np.asarray(R.quat_to_matrix(rot2[:, 0])) - m_root).max() < 1e-4


def test_canonical_frame0_reactor_at_origin_facing_x():
    r, a, _ = _pair(60, 4)
    z, tr = _canon(r, a, None, cfg=CANON)
    rc, ac = _recover_joints(z, None, cfg=CANON)  # canonical frame
    rc, ac = np.asarray(rc), np.asarray(ac)
    assert np.abs(rc[0, 0, :2]).max() < 1e-5
    assert abs(float(S.heading_yaw(rc[0]))) < 1e-5
    assert np.asarray(z)[0, rep.LAYOUT.root_vel].tolist() == pytest.approx([0, 0], abs=1e-6)
    assert abs(float(z[0, rep.LAYOUT.root_yaw_vel][0])) < 1e-6
    # transform is the reactor's frame-0 pelvis xy and heading
    np.testing.assert_allclose(np.asarray(tr.origin_xy), r[0, 0, :2], atol=1e-6)
    assert abs(float(rep.wrap_angle(tr.yaw - S.heading_yaw(r[0])))) < 1e-6
    # actor gets the same transform
    np.testing.assert_allclose(np.asarray(rep.to_world(ac, tr)), a, atol=TOL)


def test_invariance_to_scene_rotation_and_translation():
    r, a, rq = _pair(60, 5)
    rot6d = rep.LAYOUT.rot6d
    z0, _ = _canon(r, a, rq, cfg=CANON)
    zi0, _ = _canon(r, a, None, cfg=CANON)
    # (yaw, shift, tolerance): float32 rounding of positions ~10-15 m from the origin moves
    # headings by ~4e-6 rad, i.e. ~1.5e-5 m at the actor 3.5 m away, hence the looser far case.
    cases = [(0.7, (3.0, -2.0), 1e-5), (np.pi, (0.0, 0.0), 1e-5), (-2.9, (-1.5, 2.5), 1e-5),
             (-2.9, (-10.0, 5.0), 3e-5)]
    for yaw, shift, tol in cases:
        rr, aa = _scene_transform64(r, shift, yaw), _scene_transform64(a, shift, yaw)
        z1, tr1 = _canon(rr, aa, rq, cfg=CANON)  # local rotations of joints 1..21 are unchanged
        assert np.abs(np.asarray(z1) - np.asarray(z0)).max() < tol
        assert np.abs(np.asarray(_recover(z1, tr1, cfg=CANON)[0]) - rr).max() < TOL
        # IK-derived rotations: the same, but the direction of the shortest bone
        # (spine2->spine3, 6 cm) moves with the rounding too (~1e-5 rad far from the origin).
        zi1, _ = _canon(rr, aa, None, cfg=CANON)
        d = np.abs(np.asarray(zi1) - np.asarray(zi0))
        assert np.delete(d, np.arange(rot6d.start, rot6d.stop), axis=1).max() < tol
        assert d[:, rot6d].max() < 5 * tol
    # The non-canonical ablation is NOT invariant (global coordinates), but still round-trips.
    rb, ab = np.stack([r, rr, r, rr]), np.stack([a, aa, a, aa])
    zg, trg = _canon(rb, ab, None, cfg=GLOBAL)
    assert float(np.abs(np.asarray(trg.origin_xy)).max()) == 0.0
    assert float(np.abs(np.asarray(trg.yaw)).max()) == 0.0
    assert np.abs(np.asarray(zg[1]) - np.asarray(zg[0])).max() > 0.1
    assert np.abs(np.asarray(_recover(zg, trg, cfg=GLOBAL)[0]) - rb).max() < TOL


def test_feature_semantics():
    r, a, _ = _pair(60, 6)
    z, _ = _canon(r, a, None, cfg=CANON)
    z = np.asarray(z)
    L = rep.LAYOUT
    np.testing.assert_allclose(z[:, L.root_height][:, 0], r[:, 0, 2], atol=1e-6)
    np.testing.assert_allclose(z[:, L.foot_contact], np.asarray(foot_contacts(r)), atol=0)
    np.testing.assert_allclose(z[:, L.actor_contact], np.asarray(foot_contacts(a)), atol=0)
    for g in rep.BINARY_GROUPS:
        assert set(np.unique(z[:, getattr(L, g)])) <= {0.0, 1.0}
    # velocities are 0 at t=0 and backward differences after
    assert np.abs(z[0, L.local_vel]).max() == 0 and np.abs(z[0, L.actor_vel]).max() == 0
    speed = np.linalg.norm(z[1:, L.local_vel].reshape(-1, 22, 3), axis=-1)
    np.testing.assert_allclose(speed, np.linalg.norm(np.diff(r, axis=0), axis=-1), atol=1e-5)
    # relative actor rotation is a unit (cos, sin) pair; yaw velocity is wrapped
    np.testing.assert_allclose(np.linalg.norm(z[:, L.actor_rot], axis=-1), 1.0, atol=1e-5)
    assert np.abs(z[:, L.root_yaw_vel]).max() <= np.pi
    # relative root = actor pelvis in the reactor heading frame: distance preserved
    d = np.linalg.norm(a[:, 0, :2] - r[:, 0, :2], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(z[:, L.actor_root][:, :2], axis=-1), d, atol=1e-5)


def test_contact_field_marks_close_joints():
    r, a, _ = _pair(10, 7)
    a = a.copy()
    a[:, 20] = r[:, 21] + np.array([0.05, 0.0, 0.0], np.float32)  # actor L_wrist at reactor R_wrist
    f = np.asarray(jax.jit(rep.contact_field)(r, a, 0.2)).reshape(10, 6, 6)
    ri, ai = S.CONTACT_JOINTS.index(21), S.CONTACT_JOINTS.index(20)
    assert (f[:, ri, ai] == 1).all()
    d = np.linalg.norm(r[:, list(S.CONTACT_JOINTS)][:, :, None]
                       - a[:, list(S.CONTACT_JOINTS)][:, None], axis=-1)
    np.testing.assert_array_equal(f, (d < 0.2).astype(np.float32))


def test_jit_vmap_batch_matches_single():
    pairs = [_pair(60, s) for s in range(4)]
    rb = np.stack([p[0] for p in pairs])
    ab = np.stack([p[1] for p in pairs])
    zb, trb = jax.jit(jax.vmap(lambda x, y: rep.canonicalise(x, y)))(rb, ab)
    zl, trl = _canon(rb, ab, None, cfg=CANON)  # leading batch axis without vmap
    assert zb.shape == (4, 60, 443) and trb.origin_xy.shape == (4, 2) and trb.yaw.shape == (4,)
    assert np.abs(np.asarray(zb) - np.asarray(zl)).max() < 1e-5
    for i, (r, a, _) in enumerate(pairs):
        zi, tri = _canon(r, a, None, cfg=CANON)
        assert np.abs(np.asarray(zb[i]) - np.asarray(zi)).max() < 1e-5
        assert abs(float(trb.yaw[i] - tri.yaw)) < 1e-6
    r2, a2, rot2 = jax.jit(jax.vmap(rep.recover))(zb, trb)
    assert np.abs(np.asarray(r2) - rb).max() < TOL and np.abs(np.asarray(a2) - ab).max() < TOL
    r3, a3, _ = _recover(zb, trb, cfg=CANON)
    assert np.abs(np.asarray(r3) - np.asarray(r2)).max() < 1e-5


def test_history_features_depend_only_on_history():
    r, a, _ = _pair(60, 8)
    r2, a2, _ = _pair(60, 13)
    h = 20
    # Same first h frames, a different future (continuous at the seam is not needed).
    rf = np.concatenate([r[:h], r2[h:] - r2[h:h + 1] + r[h - 1:h]], axis=0)
    af = np.concatenate([a[:h], a2[h:]], axis=0)
    z1, tr1 = _canon(r, a, None, cfg=CANON)
    z2, tr2 = _canon(rf, af, None, cfg=CANON)
    assert np.abs(np.asarray(z1)[:h] - np.asarray(z2)[:h]).max() == 0.0
    assert np.abs(np.asarray(z1)[h:] - np.asarray(z2)[h:]).max() > 0.1
    assert float(tr1.yaw) == float(tr2.yaw)


def test_sliding_windows_reassemble_the_sequence():
    T, win, stride = 190, 60, 40  # 4 windows (h+k = 60, stride k = 40)
    r, a, _ = _pair(T, 9)
    starts = np.arange(0, T - win + 1, stride)
    rw = np.stack([r[s:s + win] for s in starts])
    aw = np.stack([a[s:s + win] for s in starts])
    assert rw.shape == (4, 60, 22, 3)
    z, tr = _canon(rw, aw, None, cfg=CANON)
    r2, a2, _ = _recover(z, tr, cfg=CANON)
    out_r = np.full_like(r, np.nan)
    out_a = np.full_like(a, np.nan)
    for i, s in enumerate(starts):  # each window placed by its own transform
        out_r[s:s + win] = np.asarray(r2[i])
        out_a[s:s + win] = np.asarray(a2[i])
    n = starts[-1] + win
    assert np.abs(out_r[:n] - r[:n]).max() < TOL
    assert np.abs(out_a[:n] - a[:n]).max() < TOL


def test_recover_from_continues_a_history():
    r, a, _ = _pair(60, 10)
    z, tr = _canon(r, a, None, cfg=CANON)
    xy, yaw = _recover_root(z, None, cfg=CANON)  # canonical frame
    h = 20
    rf, af, _ = jax.jit(rep.recover_from)(z[h:], xy[h], yaw[h], tr)
    assert np.abs(np.asarray(rf) - r[h:]).max() < TOL
    assert np.abs(np.asarray(af) - a[h:]).max() < TOL
    # world root trajectory for the planner
    xyw, yaww = _recover_root(z, tr, cfg=CANON)
    np.testing.assert_allclose(np.asarray(xyw), r[:, 0, :2], atol=TOL)
    dyaw = np.asarray(rep.wrap_angle(yaww - S.heading_yaw(r)))
    assert np.abs(dyaw).max() < 1e-4


def test_foot_velocity_world_is_differentiable():
    r, a, _ = _pair(60, 11)
    z, tr = _canon(r, a, None, cfg=CANON)
    fr, fa = jax.jit(rep.foot_velocity_world)(z, tr)
    assert fr.shape == (60, 4, 3) and fa.shape == (60, 4, 3)
    idx = list(S.FOOT_JOINTS)
    np.testing.assert_allclose(np.asarray(fr)[1:], np.diff(r[:, idx], axis=0) * 30.0, atol=5e-3)
    np.testing.assert_allclose(np.asarray(fa)[1:], np.diff(a[:, idx], axis=0) * 30.0, atol=5e-3)
    g = jax.jit(jax.grad(lambda zz: jnp.sum(rep.foot_velocity_world(zz)[0] ** 2)))(z)
    assert (g.shape == z.shape and np.isfinite(np.asarray(g)).all()
            and np.abs(np.asarray(g)).max() > 0)


def test_bad_shapes_raise():
    r, a, _ = _pair(10, 12)
    with pytest.raises(ValueError, match="canonicalise"):
        rep.canonicalise(r, a[:5])
    with pytest.raises(ValueError, match="reactor_rot"):
        rep.canonicalise(r, a, np.zeros((10, 22, 3), np.float32))


def _windows_from(r_clip, a_clip, win=60, n=4):
    T = min(len(r_clip), len(a_clip))
    starts = np.linspace(0, T - win, n).astype(int)
    return (np.stack([r_clip[s:s + win] for s in starts]),
            np.stack([a_clip[s:s + win] for s in starts]))


def test_roundtrip_real_cmu_captures():
    if not CMU.exists():
        pytest.skip(f"{CMU} not present")
    try:
        bvh = importlib.import_module("humanx_jax.data.bvh")
    except ImportError:
        pytest.skip("humanx_jax.data.bvh not written yet")
    m1 = bvh.load_bvh(CMU / "iclone" / "002_05.bvh")
    m2 = bvh.load_bvh(CMU / "iclone" / "005_02.bvh")
    pairs = [(m1.joints, m2.joints),                    # two different files
             (m2.joints, m2.joints[45:])]               # two offsets of one file
    for rj, aj in pairs:
        rw, aw = _windows_from(np.asarray(rj, np.float32), np.asarray(aj, np.float32))
        for cfg in (CANON, GLOBAL):
            z, tr = _canon(rw, aw, None, cfg=cfg)
            assert np.isfinite(np.asarray(z)).all()
            r2, a2, _ = _recover(z, tr, cfg=cfg)
            assert np.abs(np.asarray(r2) - rw).max() < TOL
            assert np.abs(np.asarray(a2) - aw).max() < TOL


def test_roundtrip_synthetic_clips():
    try:
        synth = importlib.import_module("humanx_jax.data.synth")
    except ImportError:
        pytest.skip("humanx_jax.data.synth not written yet")
    kinds = list(getattr(synth, "KINDS", ()))[:2]
    if not kinds:
        pytest.skip("humanx_jax.data.synth has no KINDS")
    for i, kind in enumerate(kinds):
        clip = synth.generate_clip(kind, i)
        rw, aw = _windows_from(clip.reactor.joints, clip.actor.joints, n=3)
        rot = None
        if clip.reactor.rotations is not None:
            T = min(len(clip.reactor.joints), len(clip.actor.joints))
            starts = np.linspace(0, T - 60, 3).astype(int)
            rot = np.stack([clip.reactor.rotations[s:s + 60] for s in starts])
        z, tr = _canon(rw, aw, rot, cfg=CANON)
        assert np.isfinite(np.asarray(z)).all(), kind
        r2, a2, _ = _recover(z, tr, cfg=CANON)
        assert np.abs(np.asarray(r2) - rw).max() < TOL, kind
        assert np.abs(np.asarray(a2) - aw).max() < TOL, kind


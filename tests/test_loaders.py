"""Dataset loaders (InterHuman, Inter-X) and the load_any dispatcher, on fake datasets written
by tests/fixtures.py from known motions, plus every malformed-input error."""

from __future__ import annotations

import pickle
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fixtures as F  # noqa: E402

from humanx_jax import skeleton  # noqa: E402
from humanx_jax.data import interhuman as ih  # noqa: E402
from humanx_jax.data import interx as ix  # noqa: E402
from humanx_jax.data import loaders  # noqa: E402
from humanx_jax.motion import Interaction, Motion, MotionFormatError, save_npz  # noqa: E402

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"


@pytest.fixture(scope="module")
def fake_ih(tmp_path_factory):
    return F.write_interhuman(tmp_path_factory.mktemp("interhuman"), frames=40)


@pytest.fixture(scope="module")
def fake_ix(tmp_path_factory):
    return F.write_interx(tmp_path_factory.mktemp("interx"), frames=97)


def quat_close(a, b, tol=1e-5):
    """Same rotations up to the quaternion sign. a, b: (..., 4)."""
    return float(np.max(1.0 - np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1)))) < tol


def spine2_between(joints):
    """The skeleton loader's spine2: between spine1 and spine3 at the rest ratio."""
    e = np.array(joints, copy=True)
    e[:, 6] = e[:, 3] + ix.SPINE2_RATIO * (e[:, 9] - e[:, 3])
    return e


def left_dot(joints):
    """(L_hip - R_hip) . (up x toe direction), median over frames: > 0 when left is left."""
    j = np.asarray(joints)
    fwd = (j[:, 10] - j[:, 7]) + (j[:, 11] - j[:, 8])
    left = np.stack([-fwd[:, 1], fwd[:, 0], 0 * fwd[:, 0]], -1)
    return float(np.median(np.sum((j[:, 1] - j[:, 2]) * left, -1)))


# ---------------------------------------------------------------------------------------------
# InterHuman
# ---------------------------------------------------------------------------------------------

def test_interhuman_clip_positions_rotations_text(fake_ih):
    it = ih.load_interhuman_clip(fake_ih.root, "1", align_floor=False)
    p1, p2 = fake_ih.people["1"]
    assert isinstance(it, Interaction) and it.name == "1" and it.fps == 30.0
    assert it.actor.joints.shape == (40, 22, 3) and it.actor.rotations.shape == (40, 22, 4)
    np.testing.assert_allclose(it.actor.joints, p1.joints, atol=1e-6)
    np.testing.assert_allclose(it.reactor.joints, p2.joints, atol=1e-6)
    # joints 1..21 from the 6D columns, the root derived from hips + spine: all as generated.
    assert quat_close(it.actor.rotations, p1.local)
    assert quat_close(it.reactor.rotations, p2.local)
    assert it.text == fake_ih.texts["1"] and len(it.text) == 3
    assert it.actor.text == it.text


def test_interhuman_swap_and_floor(fake_ih):
    it = ih.load_interhuman_clip(fake_ih.root, "1", swap=True)
    p1, p2 = fake_ih.people["1"]
    dz = it.actor.joints - p2.joints
    # One vertical shift for both people, nothing horizontal.
    assert np.abs(dz[..., :2]).max() < 1e-6
    assert np.ptp(dz[..., 2]) < 1e-5
    np.testing.assert_allclose(it.reactor.joints - p1.joints, dz, atol=1e-5)
    lowest = min(it.actor.joints[:10, list(skeleton.FOOT_JOINTS), 2].min(),
                 it.reactor.joints[:10, list(skeleton.FOOT_JOINTS), 2].min())
    assert abs(lowest) < 1e-5


def test_root_orientation_from_joints_inverts_fk(fake_ih):
    p1, _ = fake_ih.people["2"]
    q = np.asarray(ih.root_orientation_from_joints(p1.joints))
    assert q.shape == (40, 4) and quat_close(q, p1.local[:, 0])
    rest = np.asarray(ih.root_orientation_from_joints(skeleton.REST_POSITIONS))
    np.testing.assert_allclose(np.abs(rest), [1, 0, 0, 0], atol=1e-6)


def test_interhuman_splits_ignore_list_and_iteration(fake_ih):
    assert fake_ih.ignore == ["2"]
    assert ih.interhuman_split(fake_ih.root, "train") == ["1"]
    assert ih.interhuman_split(fake_ih.root, "val") == []
    assert ih.interhuman_split(fake_ih.root, "test") == ["1"]
    assert ih.interhuman_split(fake_ih.root, "all") == ["1"]
    clips = list(ih.iter_interhuman(fake_ih.root, "train"))
    assert [c.name for c in clips] == ["1"] and clips[0].num_frames == 40
    with pytest.raises(ValueError, match="split"):
        ih.interhuman_split(fake_ih.root, "dev")
    with pytest.raises(FileNotFoundError, match="train.txt"):
        ih.interhuman_split(fake_ih.root / "nowhere", "train")


def test_interhuman_fps_override_resamples(fake_ih):
    it = ih.load_interhuman_clip(fake_ih.root, "1", fps=60.0, align_floor=False)
    p1, _ = fake_ih.people["1"]
    assert it.num_frames == (40 - 1) * 30 // 60 + 1 == 20 and it.fps == 30.0
    np.testing.assert_allclose(it.actor.joints, p1.joints[::2], atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Inter-X
# ---------------------------------------------------------------------------------------------

def test_interx_clips_and_splits(fake_ix):
    assert ix.interx_clips(fake_ix.root) == sorted(fake_ix.clips)
    assert ix.interx_clips(fake_ix.root, "train") == [fake_ix.clips[0]]
    assert ix.interx_h5_clips(fake_ix.h5_path) == sorted(fake_ix.clips)


@pytest.mark.parametrize("i", [0, 1])
def test_interx_skeleton_roles_axes_fps(fake_ix, i):
    clip = fake_ix.clips[i]
    it = ix.load_interx_skeleton(fake_ix.root, clip, align_floor=False)
    p1, p2 = fake_ix.people[clip]
    assert it.num_frames == (97 - 1) // 4 + 1 == 25 and it.fps == 30.0
    assert it.actor.rotations is None
    actor, reactor = (p1, p2) if fake_ix.order[clip] == 0 else (p2, p1)
    # Y-up 120 fps optical skeleton -> Z-up 30 fps project joints (clip 1 stores right first).
    np.testing.assert_allclose(it.actor.joints, spine2_between(actor.joints[::4]), atol=1e-5)
    np.testing.assert_allclose(it.reactor.joints, spine2_between(reactor.joints[::4]), atol=1e-5)
    for m in (it.actor, it.reactor):
        assert (m.joints[:, 15, 2] > m.joints[:, 0, 2] + 0.4).all()   # head above pelvis
        assert left_dot(m.joints) > 0.0                                # left is left
    assert it.text == fake_ix.texts[clip]


def test_interx_skeleton_floor_and_smpl_layout(fake_ix, tmp_path):
    clip = fake_ix.clips[0]
    it = ix.load_interx_skeleton(fake_ix.root, clip)
    feet = list(skeleton.FOOT_JOINTS)
    lowest = min(it.actor.joints[:10, feet, 2].min(), it.reactor.joints[:10, feet, 2].min())
    assert abs(lowest) < 1e-5
    # layout="smpl": the first 22 of the 64 are the SMPL joints, in centimetres here.
    p1, _ = fake_ix.people[clip]
    pts = np.zeros((97, 64, 3), np.float32)
    pts[:, :22] = F.to_y_up(p1.joints) * 100.0
    f = tmp_path / "P1.npy"
    np.save(f, pts)
    m = ix.load_interx_skeleton_person(f, layout="smpl", align_floor=False)
    assert m.fps == 30.0 and m.num_frames == 25
    np.testing.assert_allclose(m.joints, p1.joints[::4], atol=1e-5)


def test_interx_h5_roles_rotations_texts(fake_ix):
    for clip in fake_ix.clips:
        it = ix.load_interx_h5(fake_ix.h5_path, clip, texts=fake_ix.root / "texts",
                               order=fake_ix.root / "annots" / "interaction_order.pkl",
                               align_floor=False)
        p1, p2 = fake_ix.people[clip]
        actor, reactor = (p1, p2) if fake_ix.order[clip] == 0 else (p2, p1)
        assert it.num_frames == 25 and it.fps == 30.0
        # FK on the rest skeleton reproduces the generating motion (same rest bones here).
        np.testing.assert_allclose(it.actor.joints, actor.joints[::4], atol=1e-5)
        np.testing.assert_allclose(it.reactor.joints, reactor.joints[::4], atol=1e-5)
        assert quat_close(it.actor.rotations, actor.local[::4])
        assert quat_close(it.reactor.rotations, reactor.local[::4])
        assert it.text == fake_ix.texts[clip]


def test_interx_h5_order_forms(fake_ix):
    clip = fake_ix.clips[0]  # order 0: P1 acts
    p1, p2 = fake_ix.people[clip]
    by_int = ix.load_interx_h5(fake_ix.h5_path, clip, order=1, align_floor=False)
    np.testing.assert_allclose(by_int.actor.joints, p2.joints[::4], atol=1e-5)
    by_dict = ix.load_interx_h5(fake_ix.h5_path, clip, order={clip: 0}, texts=["a push"],
                                align_floor=False)
    np.testing.assert_allclose(by_dict.actor.joints, p1.joints[::4], atol=1e-5)
    assert by_dict.text == ("a push",)
    with pytest.warns(UserWarning, match="P1 as the actor"):
        default = ix.load_interx_h5(fake_ix.h5_path, clip, align_floor=False)
    np.testing.assert_allclose(default.actor.joints, p1.joints[::4], atol=1e-5)
    assert default.text == ()


def test_smplx_to_quats_identity_and_axes():
    q = np.asarray(ix.smplx_to_quats(np.zeros((1, 3)), np.zeros((1, 21, 3))))
    # SMPL-X's zero pose is the rest pose: identity joints; the root only turns the world.
    assert quat_close(q[:, 1:], np.tile([1.0, 0, 0, 0], (1, 21, 1)))
    j, _ = skeleton.forward_kinematics(q, np.zeros((1, 3)), skeleton.rest_offsets())
    j = np.asarray(j)[0]
    assert j[15, 2] > j[0, 2] + 0.5                          # head up (+Z)
    # SMPL's zero pose faces +Z (Y up), which is -Y after (x,y,z)->(x,-z,y).
    fwd = np.asarray(skeleton.heading_direction(j))
    np.testing.assert_allclose(fwd, [0.0, -1.0, 0.0], atol=1e-5)


def test_smplx_error_says_how_to_get_the_model(fake_ix, tmp_path):
    clip = fake_ix.clips[0]
    with pytest.raises(ix.SMPLXUnavailable) as e:
        ix.load_interx_smplx(fake_ix.root, clip)
    msg = str(e.value)
    for s in ("P1.npz", "pip install smplx", "smpl-x.is.tue.mpg.de", "--smplx-model"):
        assert s in msg, s
    with pytest.raises(ix.SMPLXUnavailable, match="SMPLX_NEUTRAL"):
        ix.load_interx_smplx(fake_ix.root, clip, smplx_model=tmp_path)
    assert isinstance(e.value, FileNotFoundError)  # the CLI reports it as one clear line


def test_smplx_params_are_read_and_validated(fake_ix, tmp_path):
    clip = fake_ix.clips[0]
    par = ix.read_smplx_params(fake_ix.root / "motions" / clip / "P1.npz")
    ref = F.smplx_params(fake_ix.people[clip][0])
    np.testing.assert_allclose(par["pose_body"], ref["pose_body"].reshape(-1, 21, 3), atol=1e-6)
    assert par["gender"] == "neutral" and par["betas"].shape == (10,)
    q = np.asarray(ix.smplx_to_quats(par["root_orient"], par["pose_body"]))
    assert quat_close(q, fake_ix.people[clip][0].local, tol=1e-4)
    bad = tmp_path / "P1.npz"
    np.savez(bad, root_orient=np.zeros((5, 3)), pose_body=np.zeros((5, 63)))
    with pytest.raises(MotionFormatError, match=r"P1\.npz.*trans"):
        ix.load_interx_smplx_person(bad)
    np.savez(bad, root_orient=np.zeros((5, 3)), pose_body=np.zeros((5, 60)), trans=np.zeros((5, 3)))
    with pytest.raises(MotionFormatError, match=r"P1\.npz.*pose_body"):
        ix.read_smplx_params(bad)


# ---------------------------------------------------------------------------------------------
# load_any / load_actor
# ---------------------------------------------------------------------------------------------

def test_guess_format(fake_ih, fake_ix, tmp_path):
    g = loaders.guess_format
    clip = fake_ix.clips[0]
    assert g(fake_ih.root / "motions_processed" / "person1" / "1.npy") == "interhuman"
    assert g(fake_ih.root) == "interhuman"
    assert g(fake_ix.root / "skeletons" / clip / "P1.npy") == "interx-skeleton"
    assert g(fake_ix.root / "skeletons" / clip) == "interx-skeleton"
    assert g(fake_ix.root / "motions" / clip / "P2.npz") == "interx-smplx"
    assert g(fake_ix.h5_path) == "interx-h5"
    save_npz(tmp_path / "m.npz", Motion(np.zeros((3, 22, 3))))
    assert g(tmp_path / "m.npz") == "npz"
    bvh = tmp_path / "x.BVH"
    bvh.touch()
    assert g(bvh) == "bvh"


def test_load_any_interhuman_pair_and_single(fake_ih):
    f = fake_ih.root / "motions_processed" / "person2" / "1.npy"
    p1, p2 = fake_ih.people["1"]
    it = loaders.load_any(f, align_floor=False)
    assert isinstance(it, Interaction)
    np.testing.assert_allclose(it.actor.joints, p1.joints, atol=1e-6)  # person1 acts by default
    one = loaders.load_any(f, pair=False, align_floor=False)
    assert isinstance(one, Motion) and one.fps == 30.0
    np.testing.assert_allclose(one.joints, p2.joints, atol=1e-6)
    by_root = loaders.load_any(fake_ih.root, clip="1", swap=True, align_floor=False)
    np.testing.assert_allclose(by_root.actor.joints, p2.joints, atol=1e-6)
    actor = loaders.load_actor(f, swap=True, align_floor=False)
    assert isinstance(actor, Motion) and actor.text == fake_ih.texts["1"]
    np.testing.assert_allclose(actor.joints, p2.joints, atol=1e-6)


def test_load_any_interx_forms(fake_ix):
    clip = fake_ix.clips[1]  # P2 acts
    p1, p2 = fake_ix.people[clip]
    sk = fake_ix.root / "skeletons" / clip / "P1.npy"
    it = loaders.load_any(sk, align_floor=False)
    assert isinstance(it, Interaction) and it.num_frames == 25
    np.testing.assert_allclose(it.actor.joints, spine2_between(p2.joints[::4]), atol=1e-5)
    one = loaders.load_any(sk, pair=False, align_floor=False)
    assert isinstance(one, Motion) and one.num_frames == 25
    np.testing.assert_allclose(one.joints, spine2_between(p1.joints[::4]), atol=1e-5)
    folder = loaders.load_any(sk.parent, align_floor=False)
    np.testing.assert_allclose(folder.actor.joints, it.actor.joints)
    # CLI-style pass-through: None means "not given", smplx_model is ignored here.
    cli = loaders.load_any(sk, format="interx-skeleton", fps=None, smplx_model="/nowhere",
                           clip=None, order=None, align_floor=False)
    np.testing.assert_allclose(cli.actor.joints, it.actor.joints)
    # fps override: the 120 fps file read as 60 fps gives twice the 30 fps frames.
    slow = loaders.load_any(sk, fps=60.0, pair=False, align_floor=False)
    assert slow.num_frames == (97 - 1) // 2 + 1
    h5 = loaders.load_any(fake_ix.h5_path, clip=clip, order=fake_ix.order, align_floor=False)
    np.testing.assert_allclose(h5.actor.joints, p2.joints[::4], atol=1e-5)
    with pytest.raises(ValueError, match="clip="):
        loaders.load_any(fake_ix.h5_path)
    with pytest.raises(ix.SMPLXUnavailable, match="pip install smplx"):
        loaders.load_any(fake_ix.root / "motions" / clip / "P1.npz")
    actor = loaders.load_actor(sk, align_floor=False)
    np.testing.assert_allclose(actor.joints, it.actor.joints)
    assert actor.text == fake_ix.texts[clip]


def test_load_any_project_npz_and_fps(tmp_path, fake_ih):
    p1, p2 = fake_ih.people["1"]
    f = save_npz(tmp_path / "one.npz", Motion(p1.joints, fps=30.0, rotations=p1.local,
                                              text=("hi",), name="one"))
    m = loaders.load_any(f)
    assert isinstance(m, Motion) and m.text == ("hi",)
    np.testing.assert_allclose(m.joints, p1.joints)
    fast = loaders.load_any(f, fps=60.0)   # the file's frames were really at 60 fps
    assert fast.fps == 30.0 and fast.num_frames == 20
    np.testing.assert_allclose(fast.joints, p1.joints[::2], atol=1e-6)
    pair = save_npz(tmp_path / "two.npz", Interaction(Motion(p1.joints), Motion(p2.joints),
                                                      text=("x",), name="two"))
    it = loaders.load_any(pair, format="npz")
    assert isinstance(it, Interaction) and it.text == ("x",)
    on_floor = loaders.load_any(pair, align_floor=True)
    dz = on_floor.reactor.joints - p2.joints
    assert np.ptp(dz[..., 2]) < 1e-5 and np.abs(dz[..., :2]).max() == 0.0
    np.testing.assert_allclose(on_floor.actor.joints - p1.joints, dz, atol=1e-5)
    np.testing.assert_allclose(loaders.load_actor(pair).joints, p1.joints)
    np.testing.assert_allclose(loaders.load_actor(pair, role="reactor").joints, p2.joints)
    with pytest.raises(ValueError, match="unknown format"):
        loaders.load_any(pair, format="fbx")


@pytest.mark.skipif(not (CMU / "iclone" / "002_01.bvh").is_file(), reason="no CMU data")
def test_load_any_bvh_real_file():
    m = loaders.load_any(CMU / "iclone" / "002_01.bvh")
    assert isinstance(m, Motion) and m.fps == 30.0 and m.joints.shape[1:] == (22, 3)
    assert (m.joints[:, 15, 2] > m.joints[:, 0, 2]).all()
    a = loaders.load_actor(CMU / "amc2bvh" / "18_01.bvh", format="bvh", fps=120.0)
    hdr = loaders.load_any(CMU / "amc2bvh" / "18_01.bvh")   # header says 30 fps
    assert a.num_frames < hdr.num_frames


# ---------------------------------------------------------------------------------------------
# Malformed input: MotionFormatError naming the file (and the frame)
# ---------------------------------------------------------------------------------------------

def _copy_interhuman(fake_ih, dst: Path, clip="1") -> Path:
    for p in ("person1", "person2"):
        d = dst / "motions_processed" / p
        d.mkdir(parents=True, exist_ok=True)
        (d / f"{clip}.npy").write_bytes(
            (fake_ih.root / "motions_processed" / p / f"{clip}.npy").read_bytes())
    return dst


def test_malformed_interhuman(fake_ih, tmp_path):
    root = _copy_interhuman(fake_ih, tmp_path / "ih")
    f1 = root / "motions_processed" / "person1" / "1.npy"
    good = np.load(f1)
    np.save(f1, good[:, :491])
    with pytest.raises(MotionFormatError, match=r"person1/1\.npy.*\(40, 491\)"):
        ih.load_interhuman_clip(root, "1")
    with pytest.raises(MotionFormatError, match=r"1\.npy.*neither"):
        loaders.load_any(f1)
    # Short NaN gap: filled with a warning, exact for this smooth-ish motion up to interpolation.
    a = good.copy()
    a[10:13, 0:66] = np.nan
    np.save(f1, a)
    with pytest.warns(UserWarning, match="filled 3 frame"):
        it = ih.load_interhuman_clip(root, "1", align_floor=False)
    assert np.isfinite(it.actor.joints).all()
    np.testing.assert_allclose(it.actor.joints[:10], good[:10, :66].reshape(10, 22, 3), atol=1e-6)
    # Long NaN gap in positions: error naming file and first frame.
    a = good.copy()
    a[20:30, 3:6] = np.nan
    np.save(f1, a)
    with pytest.raises(MotionFormatError, match=r"person1/1\.npy.*frame 20"):
        ih.load_interhuman_clip(root, "1")
    # Long NaN gap in the 6D rotations.
    a = good.copy()
    a[5:15, 200] = np.inf
    np.save(f1, a)
    with pytest.raises(MotionFormatError, match=r"person1/1\.npy.*6D.*frame 5"):
        ih.load_interhuman_clip(root, "1")
    # A zero 6D column cannot be a rotation.
    a = good.copy()
    a[7, 186:189] = 0.0
    np.save(f1, a)
    with pytest.raises(MotionFormatError, match=r"1\.npy.*frame 7, joint 1"):
        ih.load_interhuman_clip(root, "1")
    # Partners of different length.
    np.save(f1, good[:30])
    with pytest.raises(MotionFormatError, match=r"30 frames.*person2/1\.npy has 40"):
        ih.load_interhuman_clip(root, "1")
    # Not an .npy at all.
    f1.write_text("hello")
    with pytest.raises(MotionFormatError, match=r"1\.npy.*not a readable"):
        ih.load_interhuman_clip(root, "1")
    with pytest.raises(FileNotFoundError, match=r"person1/9\.npy"):
        ih.load_interhuman_clip(root, "9")


def test_malformed_interx(fake_ix, tmp_path):
    import h5py

    clip = fake_ix.clips[0]
    sk = tmp_path / "skeletons" / clip
    sk.mkdir(parents=True)
    good = np.load(fake_ix.root / "skeletons" / clip / "P1.npy")
    np.save(sk / "P1.npy", good[:, :63])
    np.save(sk / "P2.npy", good)
    with pytest.raises(MotionFormatError, match=r"P1\.npy.*\(97, 63, 3\)"):
        ix.load_interx_skeleton(tmp_path, clip, order=0)
    bad = good.copy()
    bad[40:50, 3] = np.nan                     # a foot joint, 10 frames
    np.save(sk / "P1.npy", bad)
    with pytest.raises(MotionFormatError, match=r"P1\.npy.*frame 40"):
        ix.load_interx_skeleton(tmp_path, clip, order=0)
    bad = good.copy()
    bad[:, 20:30] = np.nan                     # fingers: not used, no error, no warning
    np.save(sk / "P1.npy", bad)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ix.load_interx_skeleton(tmp_path, clip, order=0)
    np.save(sk / "P1.npy", good * 5.0)         # 8.5 m: not a human size in any unit
    with pytest.raises(MotionFormatError, match=r"P1\.npy.*unit="):
        ix.load_interx_skeleton(tmp_path, clip, order=0)
    # interaction order: missing clip, not a dict.
    np.save(sk / "P1.npy", good)
    (tmp_path / "annots").mkdir()
    pkl = tmp_path / "annots" / "interaction_order.pkl"
    pkl.write_bytes(pickle.dumps({"other": 1}))
    with pytest.raises(MotionFormatError, match=rf"interaction_order\.pkl.*{clip}"):
        ix.load_interx_skeleton(tmp_path, clip)
    pkl.write_bytes(pickle.dumps([0, 1]))
    with pytest.raises(MotionFormatError, match=r"interaction_order\.pkl.*dict"):
        ix.load_interx_skeleton(tmp_path, clip)
    # h5: wrong shape, missing clip, NaN.
    h5 = tmp_path / "bad.h5"
    with h5py.File(h5, "w") as f:
        f.create_dataset("A", data=np.zeros((10, 55, 6), np.float32))
        nan = np.zeros((10, 56, 6), np.float32)
        nan[2:9, 0, 0] = np.nan
        f.create_dataset("B", data=nan)
    with pytest.raises(MotionFormatError, match=r"bad\.h5\[A\].*\(10, 55, 6\)"):
        ix.load_interx_h5(h5, "A", order=0)
    with pytest.raises(MotionFormatError, match=r"bad\.h5.*no clip 'C'"):
        ix.load_interx_h5(h5, "C", order=0)
    with pytest.raises(MotionFormatError, match=r"bad\.h5\[B\].*person 1.*frame 2"):
        ix.load_interx_h5(h5, "B", order=0)
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    with pytest.raises(MotionFormatError, match=r"junk\.h5.*not a readable"):
        ix.load_interx_h5(junk, "A")


def test_malformed_any(tmp_path):
    f = tmp_path / "weird.npy"
    np.save(f, np.zeros((5, 22, 3)))
    with pytest.raises(MotionFormatError, match=r"weird\.npy.*\(5, 22, 3\)"):
        loaders.load_any(f)
    f = tmp_path / "weird.npz"
    np.savez(f, foo=np.zeros(3))
    with pytest.raises(MotionFormatError, match=r"weird\.npz.*\['foo'\]"):
        loaders.load_any(f)
    f = tmp_path / "weird.fbx"
    f.write_text("x")
    with pytest.raises(MotionFormatError, match=r"weird\.fbx.*extension"):
        loaders.load_any(f)
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        loaders.load_any(tmp_path / "missing.npz")
    j = np.zeros((20, 22, 3), np.float32)
    j[3:12] = np.nan
    save_npz(tmp_path / "nan.npz", Motion(j))
    with pytest.raises(MotionFormatError, match=r"nan\.npz.*frame 3"):
        loaders.load_any(tmp_path / "nan.npz")

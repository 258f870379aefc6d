"""Known-answer tests for eval.metrics (hand-made inputs with closed-form results)."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
import scipy.linalg
from scipy import special

from eval import metrics as M
from humanx_jax.data.ops import foot_skating
from humanx_jax.skeleton import FOOT_JOINTS, standing_pose


def _rng(seed=0):
    return np.random.default_rng(seed)


# ------------------------------------------------------------------ reaction quality


def test_fid_identical_sets_is_zero_and_shift_gives_squared_distance():
    x = _rng(0).normal(size=(500, 16)).astype(np.float32)
    assert float(M.fid(x, x)) == pytest.approx(0.0, abs=1e-3)
    c = np.linspace(-1.0, 1.0, 16).astype(np.float32)
    assert float(M.fid(x, x + c)) == pytest.approx(float(np.sum(c ** 2)), rel=1e-3)


def test_fid_scaled_set_and_scipy_reference():
    x = _rng(1).normal(size=(400, 8)) * np.linspace(0.5, 2.0, 8)
    # x vs 2x: tr(S) + tr(4S) - 2 tr(2S) = tr(S); the means (near 0) add |mu|^2.
    s = np.cov(x, rowvar=False)
    mu = x.mean(0)
    want = np.trace(s) + np.sum(mu ** 2)
    assert (float(M.fid(x.astype(np.float32), 2 * x.astype(np.float32)))
            == pytest.approx(want, rel=1e-3))
    # Against the classic scipy.linalg.sqrtm formula on a correlated pair.
    y = _rng(2).normal(size=(300, 8)) @ _rng(3).normal(size=(8, 8)) + 0.3
    s2, mu2 = np.cov(y, rowvar=False), y.mean(0)
    ref = np.sum((mu - mu2) ** 2) + np.trace(s) + np.trace(s2) - 2 * np.trace(
        scipy.linalg.sqrtm(s @ s2).real)
    assert float(M.fid(x.astype(np.float32), y.astype(np.float32))) == pytest.approx(ref, rel=1e-3)


def test_diversity_gaussian_known_mean_distance():
    d = 64
    x = _rng(4).normal(size=(2000, d)).astype(np.float32)
    # |x - y| for independent N(0, I_d) vectors is sqrt(2) * chi_d:
    # mean 2 Gamma((d+1)/2) / Gamma(d/2).
    want = 2.0 * math.exp(special.gammaln((d + 1) / 2) - special.gammaln(d / 2))
    got = float(M.diversity(x, pairs=200, seed=0))
    assert got == pytest.approx(want, rel=0.03)
    assert float(M.diversity(x, pairs=200, seed=0)) == got          # deterministic in seed
    assert float(M.diversity(3 * x + 5, pairs=200, seed=0)) == pytest.approx(3 * got, rel=1e-5)
    assert float(M.diversity(np.ones((300, 4)), pairs=200)) == 0.0
    with pytest.raises(ValueError, match="pairs=200"):
        M.diversity(x[:100], pairs=200)


def test_mm_dist_matched_offset():
    m = _rng(5).normal(size=(50, 4)).astype(np.float32)
    off = np.array([0.0, 3.0, 0.0, 4.0], np.float32)
    assert float(M.mm_dist(m, m + off)) == pytest.approx(5.0, rel=1e-6)
    with pytest.raises(ValueError, match="mm_dist"):
        M.mm_dist(m, m[:10])


def test_r_precision_hand_made_ranks():
    # 1-D features: motion i at i, text i at i + 0.6; text i is nearer to motion i+1 (0.4) than
    # to its own motion (0.6) except for the last one of a batch -> top1 = 1/32, top2 = 1.
    n = 32 * 3 + 7   # the 7 extra rows are dropped
    idx = np.arange(n) % 32
    m = idx[:, None].astype(np.float32)
    t = m + 0.6
    for query in ("text", "motion"):
        top = np.asarray(M.r_precision(m, t, batch=32, top=(1, 2, 3), query=query))
        np.testing.assert_allclose(top, [1 / 32, 1.0, 1.0], atol=1e-6)
    # Perfect retrieval and chance level.
    x = _rng(6).normal(size=(640, 8)).astype(np.float32)
    np.testing.assert_allclose(np.asarray(M.r_precision(x, x)), [1.0, 1.0, 1.0])
    y = _rng(7).normal(size=(32 * 300, 8)).astype(np.float32)
    z = _rng(8).normal(size=(32 * 300, 8)).astype(np.float32)
    np.testing.assert_allclose(np.asarray(M.r_precision(y, z)), np.array([1, 2, 3]) / 32, atol=0.01)
    with pytest.raises(ValueError, match="batch=32"):
        M.r_precision(x[:20], x[:20])


# ------------------------------------------------------------------ physics


def _feet_at(heights):
    """(T, 22, 3) with every joint high up and the foot joints at per-frame ``heights`` (T, 4)."""
    h = np.asarray(heights, np.float32)
    j = np.zeros((len(h), 22, 3), np.float32)
    j[..., 2] = 1.0
    j[:, list(FOOT_JOINTS), 2] = h
    return j


def test_penetration_and_floating_known_answers():
    low = np.array([-0.01, 0.0, 0.02, 0.1], np.float32)          # lowest foot joint per frame
    heights = np.stack([low + 0.05, low, low + 0.1, low + 0.2], axis=1)
    j = _feet_at(heights)
    j[1, 20, 2] = -0.5        # a wrist below the floor is not a foot joint: ignored (documented)
    assert float(M.penetration(j)) == pytest.approx((10 + 0 + 0 + 0) / 4, rel=1e-5)
    assert float(M.floating(j)) == pytest.approx((0 + 0 + 15 + 95) / 4, rel=1e-5)
    assert float(M.floating(j, tol=0.0)) == pytest.approx((0 + 0 + 20 + 100) / 4, rel=1e-5)
    batch = np.stack([j, j + np.array([0, 0, 1.0], np.float32)])  # second one 1 m up
    np.testing.assert_allclose(np.asarray(M.penetration(batch)), [2.5, 0.0], atol=1e-4)
    np.testing.assert_allclose(np.asarray(M.floating(batch)), [27.5, 27.5 + 995.0], rtol=1e-5)
    # The standing pose has its sole on the floor: foot joints at 24 mm -> 19 mm floating.
    pose = np.repeat(standing_pose()[None], 3, axis=0)
    assert float(M.penetration(pose)) == 0.0
    assert float(M.floating(pose)) == pytest.approx(19.0, abs=0.5)


def test_skating_sliding_foot_in_mm():
    T = 30
    heights = np.full((T, 4), 0.02, np.float32)
    j = _feet_at(heights)
    assert float(M.skating(j)) == pytest.approx(0.0, abs=1e-6)
    # Every foot joint slides 1 cm per frame (0.3 m/s: still "in contact"): 10 mm per contact frame.
    j[:, list(FOOT_JOINTS), 0] = 0.01 * np.arange(T, dtype=np.float32)[:, None]
    assert float(M.skating(j)) == pytest.approx(10.0, rel=1e-4)
    assert float(M.skating(j)) == pytest.approx(1000 * float(foot_skating(j)), rel=1e-6)
    # Faster than 0.5 m/s is a step, not a contact: nothing counted.
    j[:, list(FOOT_JOINTS), 0] *= 3
    assert float(M.skating(j)) == 0.0


# ------------------------------------------------------------------ interpenetration


def _sphere(c):
    return np.array([[c, c]], np.float32)   # (1, 2, 3): a zero-length capsule


@pytest.mark.parametrize("d", [0.0, 0.05, 0.1, 0.15])
def test_sphere_lens_volume_within_5_percent(d):
    r = 0.1
    exact = math.pi * (4 * r + d) * (2 * r - d) ** 2 / 12 * 1e6   # cm^3
    got = float(M.capsule_overlap_volume(_sphere([0, 0, 0]), [r], _sphere([d, 0, 0]), [r]))
    assert got == pytest.approx(exact, rel=0.05)


def test_collinear_capsules_overlap_and_separation():
    r = 0.05
    a = np.array([[[0, 0, 0], [0.2, 0, 0]]], np.float32)
    b = a + np.array([0.1, 0, 0], np.float32)
    # Overlap = cylinder of length 0.1 plus two half-balls (one cap of each inside the other).
    exact = (math.pi * r * r * 0.1 + 4 / 3 * math.pi * r ** 3) * 1e6
    got = float(M.capsule_overlap_volume(a, [r], b, [r]))
    assert got == pytest.approx(exact, rel=0.05)
    assert float(M.capsule_overlap_volume(a, [r], a + np.array([0, 0.11, 0], np.float32),
                                          [r])) == 0.0


def test_interpenetration_volume_bodies():
    p = standing_pose()
    far = p + np.array([2.0, 0, 0], np.float32)
    near = p + np.array([0.15, 0, 0], np.float32)
    frames_a = np.stack([p, p, p])
    frames_b = np.stack([far, near, p])
    iv = np.asarray(jax.jit(M.interpenetration_volume)(frames_a, frames_b))
    assert iv.shape == (3,)
    assert iv[0] == 0.0
    # The whole capsule body with itself: an adult body volume (tens of litres).
    assert 40_000 < iv[2] < 80_000
    assert 0 < iv[1] < iv[2]
    # Symmetric in the two people.
    assert float(M.interpenetration_volume(near, p)) == pytest.approx(iv[1], rel=1e-5)
    with pytest.raises(ValueError, match="radii"):
        M.interpenetration_volume(p, p, radii=np.ones(5))


# ------------------------------------------------------------------ cross distance


def test_cross_distance_features_known_answer():
    T = 2
    a = np.zeros((T, 22, 3), np.float32)
    b = np.zeros((T, 22, 3), np.float32)
    b[0] = [3.0, 4.0, 0.0]        # frame 0: 5 m apart
    b[1] = [0.0, 0.0, 1.0]        # frame 1: 1 m apart
    f = np.asarray(M.cross_distance_features(a, b))
    assert f.shape == (100,)
    np.testing.assert_allclose(f, 3.0, rtol=1e-6)
    # Row-major: rows are a's key joints. Move a's head (key joint 5) 1 m up in both frames.
    head = M.CROSS_DISTANCE_JOINTS.index(15)
    a[:, 15, 2] = 1.0
    f = np.asarray(M.cross_distance_features(a, b)).reshape(10, 10)
    np.testing.assert_allclose(f[head], (math.sqrt(9 + 16 + 1) + 0.0) / 2, rtol=1e-6)
    np.testing.assert_allclose(np.delete(f, head, axis=0), 3.0, rtol=1e-6)
    batch = np.stack([a, a])
    assert M.cross_distance_features(batch, np.stack([b, b])).shape == (2, 100)


def test_fid_cd_and_div_cd():
    gt = _rng(9).normal(size=(400, 100)).astype(np.float32) * 2.0 + 1.0
    assert float(M.fid_cd(gt, gt)) == pytest.approx(0.0, abs=1e-2)
    # Shift by k ground-truth standard deviations on every dim -> FID = 100 k^2.
    std = gt.std(0)
    assert float(M.fid_cd(gt + 0.5 * std, gt)) == pytest.approx(100 * 0.25, rel=1e-3)
    # Div_cd: two generated samples, 1 gt-std apart on every dim -> distance sqrt(100) = 10.
    stats = (np.zeros(100, np.float32), np.full(100, 2.0, np.float32))
    gen = np.stack([np.zeros(100), np.full(100, 2.0)]).astype(np.float32)
    assert float(M.div_cd(gen, stats)) == pytest.approx(10.0, rel=1e-5)
    # Three collinear samples at 0, 1, 3 (units of std on one dim): pairs 1, 3, 2 -> mean 2.
    gen3 = np.zeros((3, 100), np.float32)
    gen3[:, 0] = [0.0, 2.0, 6.0]
    assert float(M.div_cd(gen3, stats)) == pytest.approx(2.0, rel=1e-5)


# ------------------------------------------------------------------ tracking


def test_tracking_errors_known_answers():
    T = 10
    target = np.repeat(standing_pose()[None], T, axis=0)
    shifted = target + np.array([0.003, 0.004, 0.0], np.float32)
    assert float(M.mpjpe(shifted, target)) == pytest.approx(5.0, rel=1e-4)
    assert float(M.mpjpe_local(shifted, target)) == pytest.approx(0.0, abs=1e-3)
    # Constant acceleration of 2 mm/frame^2 along x: second differences 2 mm, velocity error mean
    # of |v_t| = 2 mm * (t + 0.5) over t = 0..T-2 (x_t = t^2 mm).
    t = np.arange(T, dtype=np.float32)
    acc = target.copy()
    acc[..., 0] += (0.001 * t ** 2)[:, None]
    assert float(M.accel_error(acc, target)) == pytest.approx(2.0, rel=1e-3)
    assert float(M.accel_error(acc, target, fps=30)) == pytest.approx(2.0 * 900, rel=1e-3)
    want_vel = np.mean(0.001 * (2 * np.arange(T - 1) + 1)) * 1000
    assert float(M.velocity_error(acc, target)) == pytest.approx(want_vel, rel=1e-3)
    assert float(M.velocity_error(shifted, target)) == pytest.approx(0.0, abs=1e-3)
    # mpjpe_local: one joint off by 1 cm relative to the root -> 10 / 22 mm.
    loc = target.copy()
    loc[:, 20, 1] += 0.01
    assert float(M.mpjpe_local(loc, target)) == pytest.approx(10 / 22, rel=1e-3)
    with pytest.raises(ValueError, match="differ"):
        M.mpjpe(target, target[:5])


def test_success_half_metre_rule():
    T = 5
    target = np.repeat(standing_pose()[None], T, axis=0)
    ok = target + np.array([0.4, 0, 0], np.float32)
    bad = ok.copy()
    bad[3] += np.array([0.2, 0, 0], np.float32)       # one frame at 0.6 m mean error
    s = np.asarray(M.success(np.stack([ok, bad, target]), np.stack([target] * 3)))
    np.testing.assert_array_equal(s, [True, False, True])


# ------------------------------------------------------------------ repeats and jit


def test_mean_and_interval_student_t():
    v = np.arange(1, 21, dtype=np.float32)
    mean, half = M.mean_and_interval(v)
    s = math.sqrt(35.0)                               # sample std of 1..20
    assert float(mean) == pytest.approx(10.5)
    assert float(half) == pytest.approx(2.093024 * s / math.sqrt(20), rel=1e-4)
    mean, half = jax.jit(M.mean_and_interval)(np.full((3, 20), 4.0, np.float32))
    np.testing.assert_allclose(np.asarray(mean), 4.0)
    np.testing.assert_allclose(np.asarray(half), 0.0, atol=1e-6)
    with pytest.raises(ValueError, match="2 repeats"):
        M.mean_and_interval(np.ones(1))


def test_metrics_jit_and_vmap():
    x = _rng(10).normal(size=(256, 8)).astype(np.float32)
    y = x + 1.0
    f = jax.jit(M.fid)
    assert float(f(x, y)) == pytest.approx(8.0, rel=1e-3)
    div = jax.jit(M.diversity, static_argnames="pairs")
    assert (float(div(x, pairs=100, seed=3))
            == pytest.approx(float(M.diversity(x, 100, 3)), rel=1e-6))
    rp = jax.jit(M.r_precision, static_argnames=("batch", "top", "query"))
    np.testing.assert_allclose(np.asarray(rp(x, x, batch=32, top=(1, 5))), [1.0, 1.0])
    j = _rng(11).normal(size=(4, 6, 22, 3)).astype(np.float32)
    pen = jax.vmap(M.penetration)(j)
    np.testing.assert_allclose(np.asarray(pen), np.asarray(M.penetration(j)), rtol=1e-6)
    assert jax.jit(M.mpjpe)(j, j).shape == (4,)

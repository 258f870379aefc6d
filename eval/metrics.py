"""Evaluation metrics (paper: "Evaluation Metrics" and appendix "Details of Evaluation Metrics").

Every metric is a pure ``jax.numpy`` function: it runs under ``jit``/``vmap`` (shape and
integer arguments such as ``pairs``, ``batch``, ``top``, ``grid`` are static: pass them with
``static_argnames`` under ``jit``) and takes NumPy input too. World frame: Z up, metres, floor at
``z = 0``, 30 fps (see :mod:`humanx_jax.skeleton`).

Three groups, as in the paper, plus the tracker's metrics and the seed-repeat statistics:

* **Reaction quality** in an embedding space (features of the text-motion evaluator,
  :mod:`eval.evaluator`): :func:`fid`, :func:`diversity`, :func:`mm_dist`, :func:`r_precision`.
* **Physical plausibility**, in millimetres: :func:`penetration`, :func:`floating`,
  :func:`skating` (and :func:`penetration_of`, :func:`floating_of`, :func:`skating_of` of
  another body's lowest point and foot points: the robot's, ``eval/robot.py``). The "lowest
  body point" is the lowest *foot joint* (``skeleton.FOOT_JOINTS``: both ankles and both feet)
  -- the joints the project's floor convention puts on ``z = 0`` (``data.ops.align_floor``) --
  not a mesh vertex (the project has no body mesh).
* **Interaction quality**: :func:`interpenetration_volume` (cm^3, capsule bodies sampled on a
  grid; :func:`capsule_overlap_volume` for any two capsule bodies),
  :func:`cross_distance_features` (:func:`cross_distance_points` of any key points),
  :func:`fid_cd`, :func:`div_cd` (Duolando/Bailando style, z-scored by the ground truth's
  statistics).
* **Tracking** (PHC's definitions): :func:`mpjpe`, :func:`mpjpe_local`, :func:`accel_error`,
  :func:`velocity_error` (mm, mm/frame^2, mm/frame), :func:`success`.
* :func:`mean_and_interval` for the mean and 95% interval over repeated runs (20 seeds).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats as _scipy_stats

from humanx_jax.data.ops import foot_skating, point_skating
from humanx_jax.skeleton import (  # noqa: F401  (the capsule body, re-exported)
    BODY_RADII, CAPSULE_NAMES, CAPSULES, FOOT_JOINTS, FPS, HEAD_CENTRE, HEAD_RADIUS, JOINT_INDEX,
    NUM_JOINTS, PARENTS, body_capsules)

MM = 1000.0   # metres -> millimetres


def _check_last(name: str, x, ndim_min: int, tail: tuple):
    """Raise a ValueError naming the metric when ``x`` does not end in ``tail``."""
    shape = tuple(np.shape(x))
    if len(shape) < ndim_min or shape[len(shape) - len(tail):] != tail:
        want = "(..., " + ", ".join(str(t) for t in tail) + ")"
        raise ValueError(f"eval.metrics.{name}: expected an array of shape {want} with at least "
                         f"{ndim_min} axes, got {shape}")


def _check_feats(name: str, x, label: str = "features"):
    shape = tuple(np.shape(x))
    if len(shape) != 2:
        raise ValueError(f"eval.metrics.{name}: {label} must be (N, D), got {shape}")
    return shape


# ----------------------------------------------------------------------------------------------
# Reaction quality (embedding space)
# ----------------------------------------------------------------------------------------------

def gaussian_stats(feat):
    """Mean and covariance of a feature set. feat: (N, D), N >= 2.

    Returns ``(mu (D,), sigma (D, D))``; the covariance is the unbiased one (``ddof=1``, as
    ``np.cov`` in Guo et al.'s and Bailando's evaluation code).
    """
    n, _ = _check_feats("gaussian_stats", feat)
    if n < 2:
        raise ValueError(f"eval.metrics.gaussian_stats: need at least 2 samples, got {n}")
    x = jnp.asarray(feat)
    x = x.astype(jnp.promote_types(x.dtype, jnp.float32))
    mu = jnp.mean(x, axis=0)
    xc = x - mu
    return mu, xc.T @ xc / (n - 1)


def frechet_distance(mu_a, sigma_a, mu_b, sigma_b):
    """Frechet distance between two Gaussians N(mu_a, sigma_a) and N(mu_b, sigma_b).

    mu: (D,), sigma: (D, D) symmetric positive semi-definite.
    ``|mu_a - mu_b|^2 + tr(sigma_a) + tr(sigma_b) - 2 tr((sigma_a sigma_b)^(1/2))``. The trace of
    the matrix square root is computed by eigen-decomposition, jit-compatible and without the
    complex round-off of ``scipy.linalg.sqrtm``: with ``s = sigma_a^(1/2)`` (symmetric, from
    ``eigh``), ``sigma_a sigma_b`` is similar to the PSD matrix ``s sigma_b s``, so
    ``tr((sigma_a sigma_b)^(1/2)) = sum_i sqrt(lambda_i(s sigma_b s))`` (negative round-off
    eigenvalues clipped to 0). Returns a scalar (clipped at 0).
    """
    mu_a, mu_b = jnp.asarray(mu_a), jnp.asarray(mu_b)
    sigma_a, sigma_b = jnp.asarray(sigma_a), jnp.asarray(sigma_b)
    w, v = jnp.linalg.eigh(sigma_a)
    s = (v * jnp.sqrt(jnp.clip(w, 0.0))) @ v.T
    m = s @ sigma_b @ s
    m = 0.5 * (m + m.T)
    tr_sqrt = jnp.sum(jnp.sqrt(jnp.clip(jnp.linalg.eigvalsh(m), 0.0)))
    d = jnp.sum((mu_a - mu_b) ** 2) + jnp.trace(sigma_a) + jnp.trace(sigma_b) - 2.0 * tr_sqrt
    return jnp.maximum(d, 0.0)


def fid(feat_a, feat_b):
    """Frechet (Inception) Distance between two feature sets.

    feat_a: (N, D), feat_b: (M, D), N, M >= 2 (use hundreds of samples or more: the covariance of
    D = 256 features is rank-deficient below D samples, which biases FID upwards). Gaussians are
    fitted with :func:`gaussian_stats`; see :func:`frechet_distance`. Identical sets give ~0; two
    sets that differ only by a shift ``c`` give ``|c|^2``. Returns a scalar.
    """
    _, da = _check_feats("fid", feat_a, "feat_a")
    _, db = _check_feats("fid", feat_b, "feat_b")
    if da != db:
        raise ValueError(f"eval.metrics.fid: feature sizes differ ({da} vs {db})")
    return frechet_distance(*gaussian_stats(feat_a), *gaussian_stats(feat_b))


def _pair_indices(n: int, pairs: int, seed):
    key = jax.random.PRNGKey(seed)
    k1, k2 = jax.random.split(key)
    i = jax.random.choice(k1, n, (pairs,), replace=False)
    j = jax.random.choice(k2, n, (pairs,), replace=False)
    return i, j


def diversity(feat, pairs: int = 200, seed=0):
    """Diversity: mean distance between ``pairs`` random pairs of samples (paper, S_d = 200).

    feat: (N, D) with N >= ``pairs``. As in Guo et al., two index sets of ``pairs`` samples are
    drawn without replacement (independently of each other, from ``jax.random.PRNGKey(seed)``)
    and ``mean_i |feat[a_i] - feat[b_i]|`` is returned (scalar). ``pairs`` is static under jit.
    """
    n, _ = _check_feats("diversity", feat)
    if n < pairs:
        raise ValueError(f"eval.metrics.diversity: need at least pairs={pairs} samples, got {n}")
    x = jnp.asarray(feat)
    i, j = _pair_indices(n, pairs, seed)
    return jnp.mean(jnp.linalg.norm(x[i] - x[j], axis=-1))


def mm_dist(motion_feat, text_feat):
    """Multimodal distance: mean Euclidean distance of matched motion/text embeddings.

    motion_feat, text_feat: (N, D), row i of each describes sample i. Returns a scalar.
    """
    sa = _check_feats("mm_dist", motion_feat, "motion_feat")
    sb = _check_feats("mm_dist", text_feat, "text_feat")
    if sa != sb:
        raise ValueError(f"eval.metrics.mm_dist: shapes differ ({sa} vs {sb})")
    return jnp.mean(jnp.linalg.norm(jnp.asarray(motion_feat) - jnp.asarray(text_feat), axis=-1))


def r_precision(motion_feat, text_feat, batch: int = 32, top=(1, 2, 3), query: str = "text"):
    """R-precision (Guo et al.): retrieval accuracy of the matching pair within batches.

    motion_feat, text_feat: (N, D) matched rows, N >= ``batch``. The samples are cut into
    ``N // batch`` consecutive batches (the remainder is dropped, like Guo et al.'s
    ``drop_last`` loader: shuffle beforehand if the order is meaningful). Inside each batch the
    ``batch x batch`` Euclidean distance matrix is formed and, with ``query="text"`` (Guo et al.'s
    evaluation code), each text ranks the batch's motions; with ``query="motion"`` each motion
    ranks the texts. The true partner's rank is the number of candidates strictly closer than
    it (ties count in its favour); a hit at k means rank < k.
    Returns (len(top),) float32: the fraction of queries whose partner is within the top k for
    each k in ``top`` (chance is k / batch).
    """
    sa = _check_feats("r_precision", motion_feat, "motion_feat")
    sb = _check_feats("r_precision", text_feat, "text_feat")
    if sa != sb:
        raise ValueError(f"eval.metrics.r_precision: shapes differ ({sa} vs {sb})")
    if query not in ("text", "motion"):
        raise ValueError(f"eval.metrics.r_precision: query must be 'text' or 'motion', "
                         f"got {query!r}")
    n, d = sa
    nb = n // batch
    if nb < 1:
        raise ValueError(f"eval.metrics.r_precision: need at least batch={batch} samples, got {n}")
    m = jnp.asarray(motion_feat)[: nb * batch].reshape(nb, batch, d)
    t = jnp.asarray(text_feat)[: nb * batch].reshape(nb, batch, d)
    q, c = (t, m) if query == "text" else (m, t)
    # Squared distances |q|^2 + |c|^2 - 2 q.c (same ranking, no (nb, batch, batch, D) temporary).
    d2 = (jnp.sum(q * q, axis=-1)[:, :, None] + jnp.sum(c * c, axis=-1)[:, None, :]
          - 2.0 * jnp.einsum("bid,bjd->bij", q, c))                       # (nb, batch, batch)
    true = jnp.diagonal(d2, axis1=1, axis2=2)                             # (nb, batch)
    rank = jnp.sum(d2 < true[..., None], axis=-1)                          # (nb, batch)
    ks = jnp.asarray(top)
    return jnp.mean((rank[..., None] < ks).astype(jnp.float32), axis=(0, 1))


# ----------------------------------------------------------------------------------------------
# Physical plausibility (millimetres)
# ----------------------------------------------------------------------------------------------

def lowest_point(joints):
    """Height of the body's lowest point per frame: the lowest foot joint (both ankles and both
    feet, ``skeleton.FOOT_JOINTS``). joints: (..., T, 22, 3) -> (..., T) metres."""
    _check_last("lowest_point", joints, 3, (NUM_JOINTS, 3))
    return jnp.min(jnp.asarray(joints)[..., jnp.array(FOOT_JOINTS), 2], axis=-1)


def penetration(joints, floor: float = 0.0):
    """Ground penetration: mean over frames of how far the lowest point is below the floor.

    joints: (..., T, 22, 3) world positions (Z up, metres), floor at z = ``floor``. The lowest
    point is the lowest foot joint (:func:`lowest_point`); a frame with it above the floor
    contributes 0 (:func:`penetration_of`). Returns (...,) in millimetres.
    """
    return penetration_of(lowest_point(joints), floor)


def penetration_of(lowest, floor: float = 0.0):
    """:func:`penetration` of given lowest-point heights (any body, e.g. a robot's soles).
    lowest: (..., T) metres -> (...,) mm."""
    return jnp.mean(jnp.maximum(floor - jnp.asarray(lowest), 0.0), axis=-1) * MM


def floating(joints, tol: float = 0.005, floor: float = 0.0):
    """Floating: mean over frames of the lowest point's height above the floor beyond ``tol``.

    joints: (..., T, 22, 3). Per frame ``max(z_low - floor - tol, 0)`` with z_low the lowest
    foot joint (:func:`lowest_point`), tol = 5 mm by default; airborne frames of a real jump count
    too (as in PhysDiff-style evaluations; :func:`floating_of`). Returns (...,) in millimetres.
    """
    return floating_of(lowest_point(joints), tol, floor)


def floating_of(lowest, tol: float = 0.005, floor: float = 0.0):
    """:func:`floating` of given lowest-point heights (any body). lowest: (..., T) metres ->
    (...,) mm."""
    return jnp.mean(jnp.maximum(jnp.asarray(lowest) - floor - tol, 0.0), axis=-1) * MM


def skating(joints, fps: float = FPS, height=(0.12, 0.06), speed: float = 0.5):
    """Foot skating: mean horizontal slide per (frame, foot joint) in contact, in millimetres.

    joints: (..., T, 22, 3), T >= 2. The definition is :func:`humanx_jax.data.ops.foot_skating`
    (contact = foot joint below ``height`` (ankle, foot) metres and slower than ``speed`` m/s at
    ``fps``; slide = xy displacement from the previous frame), reported in mm. Returns (...,).
    """
    _check_last("skating", joints, 3, (NUM_JOINTS, 3))
    return foot_skating(joints, fps, height, speed) * MM


def skating_of(points, fps: float = FPS, height=(0.12, 0.06), speed: float = 0.5):
    """:func:`skating` of given foot points (any body, e.g. a robot's ankles and toes) in the
    order of ``skeleton.FOOT_JOINTS`` (L_ankle, L_foot, R_ankle, R_foot), with the same contact
    rule (``height`` for the ankle and the foot point). points: (..., T, 4, 3) -> (...,) mm."""
    return point_skating(points, fps, (height[0], height[1], height[0], height[1]), speed) * MM


# ----------------------------------------------------------------------------------------------
# Interaction quality: interpenetration volume (capsule bodies)
# ----------------------------------------------------------------------------------------------

# The capsule body (humanx_jax.skeleton: CAPSULES, BODY_RADII, body_capsules) is the one
# interpenetration_volume measures and envs.clearance keeps clear.


def _inside(points, seg, radii):
    """points (G, 3), seg (K, 2, 3), radii (K,) -> (G,) bool: inside any capsule."""
    p0, d = seg[:, 0], seg[:, 1] - seg[:, 0]                           # (K, 3)
    rel = points[:, None, :] - p0[None]                                # (G, K, 3)
    dd = jnp.sum(d * d, axis=-1)                                       # (K,)
    t = jnp.clip(jnp.sum(rel * d, axis=-1) / jnp.maximum(dd, 1e-12), 0.0, 1.0)
    dist2 = jnp.sum((rel - t[..., None] * d) ** 2, axis=-1)            # (G, K)
    return jnp.any(dist2 < radii ** 2, axis=-1)


def _capsule_overlap_one(seg_a, rad_a, seg_b, rad_b, grid):
    lo_a = jnp.min(seg_a, axis=-2) - rad_a[:, None]                    # (K, 3)
    hi_a = jnp.max(seg_a, axis=-2) + rad_a[:, None]
    lo_b = jnp.min(seg_b, axis=-2) - rad_b[:, None]                    # (L, 3)
    hi_b = jnp.max(seg_b, axis=-2) + rad_b[:, None]
    lo = jnp.maximum(lo_a[:, None], lo_b[None])                        # (K, L, 3)
    hi = jnp.minimum(hi_a[:, None], hi_b[None])
    valid = jnp.all(hi > lo, axis=-1)                                  # (K, L)
    any_valid = jnp.any(valid)
    box_lo = jnp.min(jnp.where(valid[..., None], lo, jnp.inf), axis=(0, 1))
    box_hi = jnp.max(jnp.where(valid[..., None], hi, -jnp.inf), axis=(0, 1))
    box_lo = jnp.where(any_valid, box_lo, 0.0)
    box_hi = jnp.where(any_valid, box_hi, 0.0)
    step = (box_hi - box_lo) / grid                                    # (3,)
    k = jnp.arange(grid, dtype=step.dtype) + 0.5
    axes = box_lo[:, None] + k[None, :] * step[:, None]                # (3, grid)
    gx, gy, gz = jnp.meshgrid(axes[0], axes[1], axes[2], indexing="ij")
    pts = jnp.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=-1)     # (grid^3, 3)
    both = _inside(pts, seg_a, rad_a) & _inside(pts, seg_b, rad_b)
    vol = jnp.sum(both) * jnp.prod(step)                               # m^3
    return jnp.where(any_valid, vol, 0.0) * 1e6                        # cm^3


def capsule_overlap_volume(seg_a, radii_a, seg_b, radii_b, grid: int = 32):
    """Volume of the intersection of two unions of capsules, in cm^3 (grid quadrature).

    seg_a: (..., K, 2, 3) capsule axis endpoints of body A (metres), radii_a: (K,) metres, or
    (..., K) per pose (broadcast against the leading axes, e.g. a body scaled per clip);
    seg_b: (..., L, 2, 3), radii_b: (L,) or (..., L). A capsule is the set of points within its
    radius of its segment (a sphere when both endpoints coincide). The volume of (union of A's
    capsules) ∩ (union of B's capsules) is estimated by the midpoint rule on a regular grid of
    ``grid^3`` cells tiling the box that bounds every intersection of an A-capsule's bounding
    box with a B-capsule's bounding box (outside that box the bodies cannot overlap): the step
    on each axis is that box's extent / ``grid``. ``grid`` is static (the function jits; poses are processed
    one at a time with ``lax.map``, memory ``grid^3 * (K + L)``). Bodies whose capsule boxes do
    not touch give exactly 0. Returns (...,) cm^3.
    """
    seg_a, seg_b = jnp.asarray(seg_a, jnp.float32), jnp.asarray(seg_b, jnp.float32)
    ra, rb = jnp.asarray(radii_a, jnp.float32), jnp.asarray(radii_b, jnp.float32)
    if seg_a.ndim < 3 or seg_a.shape[-2:] != (2, 3) or ra.ndim < 1 or \
            ra.shape[-1:] != seg_a.shape[-3:-2]:
        raise ValueError(f"eval.metrics.capsule_overlap_volume: seg_a must be (..., K, 2, 3) with "
                         f"radii_a (K,) or (..., K), got {seg_a.shape} and {ra.shape}")
    if seg_b.ndim < 3 or seg_b.shape[-2:] != (2, 3) or rb.ndim < 1 or \
            rb.shape[-1:] != seg_b.shape[-3:-2]:
        raise ValueError(f"eval.metrics.capsule_overlap_volume: seg_b must be (..., L, 2, 3) with "
                         f"radii_b (L,) or (..., L), got {seg_b.shape} and {rb.shape}")
    lead = jnp.broadcast_shapes(seg_a.shape[:-3], seg_b.shape[:-3], ra.shape[:-1],
                                rb.shape[:-1])

    def flat(x, tail: int):
        return jnp.broadcast_to(x, lead + x.shape[x.ndim - tail:]).reshape(
            (-1,) + x.shape[x.ndim - tail:])

    fn = lambda x: _capsule_overlap_one(x[0], x[1], x[2], x[3], int(grid))  # noqa: E731
    # lax.map: one pose at a time keeps memory at grid^3 * (K + L) however many poses there are.
    vol = jax.lax.map(fn, (flat(seg_a, 3), flat(ra, 1), flat(seg_b, 3), flat(rb, 1)))
    return vol.reshape(lead)


def iv_grid(resolution: float = 0.02, max_extent: float = 0.64) -> int:
    """Cells per axis of the interpenetration-volume grid (:func:`interpenetration_volume`):
    ``ceil(max_extent / resolution)``, at least 1."""
    return max(1, int(math.ceil(float(max_extent) / float(resolution) - 1e-9)))


def interpenetration_volume(joints_a, joints_b, radii=None, resolution: float = 0.02,
                            max_extent: float = 0.64):
    """Interpenetration volume (IV) of two people, per pose, in cm^3.

    joints_a, joints_b: (..., 22, 3) world joints (metres) of the two people (a time axis is just
    another leading axis: ``(..., T, 22, 3)`` gives (..., T); the paper reports the maximum over
    a clip's frames, ``interpenetration_volume(...).max(-1)``). Each body is the union of 22
    capsules (:func:`body_capsules`: one per bone parent -> child, plus a head sphere), radii
    ``radii`` (22,) metres in the order of :data:`CAPSULE_NAMES`, default :data:`BODY_RADII`
    (thigh 7 cm, shin 5, torso 11, upper arm 4.5, forearm 4, head sphere 10).

    Resolution: the overlap is integrated by :func:`capsule_overlap_volume` on a static grid of
    ``n = ceil(max_extent / resolution)`` cells per axis (32 by default) tiling the box where the
    bodies can overlap, so the grid step is at most ``resolution`` (2 cm) on every axis where that
    box is at most ``max_extent`` (64 cm) long, and ``extent / n`` beyond. ``resolution`` and
    ``max_extent`` are static under jit; cost per pose is ``n^3 * 44`` point-capsule distances.
    Accuracy (tests): two 10 cm spheres 5-15 cm apart within 3% of the exact lens volume.
    Returns (...,) cm^3 (exactly 0 for bodies apart).
    """
    _check_last("interpenetration_volume", joints_a, 2, (NUM_JOINTS, 3))
    _check_last("interpenetration_volume", joints_b, 2, (NUM_JOINTS, 3))
    r = BODY_RADII if radii is None else radii
    if np.shape(r) != (len(CAPSULE_NAMES),):
        raise ValueError(f"eval.metrics.interpenetration_volume: radii must be "
                         f"({len(CAPSULE_NAMES)},), got {np.shape(r)}")
    return capsule_overlap_volume(body_capsules(joints_a), r, body_capsules(joints_b), r,
                                  iv_grid(resolution, max_extent))


# ----------------------------------------------------------------------------------------------
# Interaction quality: cross-distance features (Duolando)
# ----------------------------------------------------------------------------------------------

# The 10 key joints (Duolando's cross-distance): pelvis, both ankles, both feet, head,
# both shoulders and both wrists. (The paper's appendix names knees instead of ankles; the issue
# takes precedence. Pass ``joints=`` for the other set.)
CROSS_DISTANCE_JOINTS: tuple[int, ...] = tuple(JOINT_INDEX[n] for n in (
    "pelvis", "L_ankle", "R_ankle", "L_foot", "R_foot", "head", "L_shoulder", "R_shoulder",
    "L_wrist", "R_wrist"))


def cross_distance_features(a, b, joints=CROSS_DISTANCE_JOINTS):
    """Cross-distance features: time-averaged distances between two people's key joints.

    a, b: (..., T, 22, 3) the two people (e.g. reactor, actor). Per frame the 10 x 10 matrix
    ``|a[joints[i]] - b[joints[j]]|`` (metres; rows a's joints, columns b's, row-major) is formed
    over :data:`CROSS_DISTANCE_JOINTS` (pelvis, ankles, feet, head, shoulders, wrists)
    and averaged over the T frames (:func:`cross_distance_points`). Returns (..., len(joints)^2)
    = (..., 100).
    """
    _check_last("cross_distance_features", a, 3, (NUM_JOINTS, 3))
    _check_last("cross_distance_features", b, 3, (NUM_JOINTS, 3))
    idx = jnp.asarray(joints)
    return cross_distance_points(jnp.asarray(a)[..., idx, :], jnp.asarray(b)[..., idx, :])


def cross_distance_points(pa, pb):
    """Cross-distance features of given key points (any body: a robot's points for the
    person's :data:`CROSS_DISTANCE_JOINTS`): per frame the P x Q distance matrix
    ``|pa[i] - pb[j]|`` (row-major), averaged over the T frames.
    pa: (..., T, P, 3), pb: (..., T, Q, 3) -> (..., P * Q)."""
    pa, pb = jnp.asarray(pa), jnp.asarray(pb)
    d = jnp.linalg.norm(pa[..., :, None, :] - pb[..., None, :, :], axis=-1)   # (..., T, P, Q)
    m = jnp.mean(d, axis=-3)
    return m.reshape(m.shape[:-2] + (pa.shape[-2] * pb.shape[-2],))


def feature_stats(feat, eps: float = 1e-10):
    """Per-dimension mean and standard deviation of a (N, D) feature set -> ((D,), (D,)); the
    std is the population one (as Bailando's ``normalize``) plus ``eps``."""
    _check_feats("feature_stats", feat)
    x = jnp.asarray(feat)
    return jnp.mean(x, axis=0), jnp.std(x, axis=0) + eps


def zscore(feat, stats):
    """(feat - mean) / std with ``stats = (mean (D,), std (D,))``; feat: (..., D)."""
    mean, std = stats
    return (jnp.asarray(feat) - mean) / std


def fid_cd(gen_feats, gt_feats):
    """FID_cd: FID of cross-distance features after z-scoring both sets by the ground truth's
    per-dimension statistics (Bailando/Duolando). gen_feats: (N, 100), gt_feats: (M, 100).
    Returns a scalar."""
    stats = feature_stats(gt_feats)
    return fid(zscore(gen_feats, stats), zscore(gt_feats, stats))


def div_cd(gen_feats, gt_stats):
    """Div_cd: mean distance over all pairs i < j of the z-scored generated features.

    gen_feats: (N, 100), N >= 2; gt_stats: ``feature_stats(gt_feats)`` (mean, std), so the
    generated set is measured in the ground truth's units (Bailando/Duolando's
    ``calculate_avg_distance`` after ``normalize``). The ground truth's own Div_cd is
    ``div_cd(gt_feats, feature_stats(gt_feats))``. Returns a scalar.
    """
    n, _ = _check_feats("div_cd", gen_feats, "gen_feats")
    if n < 2:
        raise ValueError(f"eval.metrics.div_cd: need at least 2 samples, got {n}")
    z = zscore(gen_feats, gt_stats)
    sq = jnp.sum(z * z, axis=-1)
    d2 = sq[:, None] + sq[None, :] - 2.0 * z @ z.T
    d = jnp.sqrt(jnp.maximum(d2, 0.0))
    iu = np.triu_indices(n, 1)
    return jnp.mean(d[iu])


# ----------------------------------------------------------------------------------------------
# Tracking (PHC's definitions)
# ----------------------------------------------------------------------------------------------

def _check_pair(name, pred, target):
    """pred, target: (..., T, K, 3) of equal shapes; K points (the 22 SMPL joints, or a
    robot's keypoints: the tracking errors below do not depend on the skeleton)."""
    shape = tuple(np.shape(pred))
    if len(shape) < 3 or shape[-1] != 3:
        raise ValueError(f"eval.metrics.{name}: expected an array of shape (..., T, K, 3), "
                         f"got {shape}")
    if np.shape(pred) != np.shape(target):
        raise ValueError(f"eval.metrics.{name}: pred {np.shape(pred)} and target "
                         f"{np.shape(target)} differ")
    return jnp.asarray(pred), jnp.asarray(target)


def mpjpe(pred, target):
    """Global mean per-joint position error. pred, target: (..., T, K, 3) metres.
    Mean over frames and joints of ``|pred - target|``. Returns (...,) mm."""
    p, t = _check_pair("mpjpe", pred, target)
    return jnp.mean(jnp.linalg.norm(p - t, axis=-1), axis=(-2, -1)) * MM


def mpjpe_local(pred, target):
    """Root-relative MPJPE: positions relative to the pelvis (point 0) of their own frame.
    pred, target: (..., T, K, 3) metres. Returns (...,) mm."""
    p, t = _check_pair("mpjpe_local", pred, target)
    p = p - p[..., :1, :]
    t = t - t[..., :1, :]
    return jnp.mean(jnp.linalg.norm(p - t, axis=-1), axis=(-2, -1)) * MM


def accel_error(pred, target, fps: float | None = None):
    """Acceleration error (PHC): mean over frames and joints of the norm of the difference of
    second differences ``x[t+1] - 2 x[t] + x[t-1]``.

    pred, target: (..., T, K, 3) metres, T >= 3. Returns (...,) in mm/frame^2 (PHC's unit) when
    ``fps`` is None, in mm/s^2 when ``fps`` is given.
    """
    p, t = _check_pair("accel_error", pred, target)
    if p.shape[-3] < 3:
        raise ValueError(f"eval.metrics.accel_error: need T >= 3 frames, got {p.shape[-3]}")
    acc = lambda x: x[..., 2:, :, :] - 2.0 * x[..., 1:-1, :, :] + x[..., :-2, :, :]  # noqa: E731
    e = jnp.mean(jnp.linalg.norm(acc(p) - acc(t), axis=-1), axis=(-2, -1)) * MM
    return e if fps is None else e * fps * fps


def velocity_error(pred, target, fps: float | None = None):
    """Velocity error (PHC): mean norm of the difference of first differences.

    pred, target: (..., T, K, 3) metres, T >= 2. Returns (...,) in mm/frame when ``fps`` is
    None, in mm/s when it is given.
    """
    p, t = _check_pair("velocity_error", pred, target)
    if p.shape[-3] < 2:
        raise ValueError(f"eval.metrics.velocity_error: need T >= 2 frames, got {p.shape[-3]}")
    vel = lambda x: x[..., 1:, :, :] - x[..., :-1, :, :]  # noqa: E731
    e = jnp.mean(jnp.linalg.norm(vel(p) - vel(t), axis=-1), axis=(-2, -1)) * MM
    return e if fps is None else e * fps


def success(pred, target, threshold: float = 0.5):
    """Tracking success (PHC): an episode fails if at any frame the mean joint distance between
    pred and target exceeds ``threshold`` metres (0.5 m).

    pred, target: (..., T, K, 3). Returns (...,) bool (average it for the success rate).
    """
    p, t = _check_pair("success", pred, target)
    per_frame = jnp.mean(jnp.linalg.norm(p - t, axis=-1), axis=-1)   # (..., T)
    return jnp.all(per_frame <= threshold, axis=-1)


# ----------------------------------------------------------------------------------------------
# Repeats
# ----------------------------------------------------------------------------------------------

def mean_and_interval(values, confidence: float = 0.95):
    """Mean and half-width of the ``confidence`` interval of the mean over repeats.

    values: (..., R) one number per repeat (e.g. 20 seeds), R >= 2, on the last axis. The
    half-width is Student's t: ``t_{(1+confidence)/2, R-1} * s / sqrt(R)`` with ``s`` the sample
    standard deviation (ddof = 1); for R = 20, t = 2.093 (1.96 is the large-R limit). The t
    quantile depends only on the static R and is computed on the host with SciPy, so this jits.
    Returns ``(mean (...,), half_width (...,))``.
    """
    r = np.shape(values)[-1] if np.ndim(values) else 0
    if r < 2:
        raise ValueError(f"eval.metrics.mean_and_interval: need at least 2 repeats on the last "
                         f"axis, got shape {np.shape(values)}")
    v = jnp.asarray(values)
    v = v.astype(jnp.promote_types(v.dtype, jnp.float32))
    tq = float(_scipy_stats.t.ppf(0.5 + confidence / 2.0, r - 1))
    return jnp.mean(v, axis=-1), tq * jnp.std(v, axis=-1, ddof=1) / math.sqrt(r)

"""Joint positions -> local joint rotations (HumanML3D-style inverse kinematics).

The rotations live in the rest-pose frame of :mod:`humanx_jax.skeleton` (identity everywhere is
the T-pose of ``REST_POSITIONS``; a canonical body faces +X, left +Y, up +Z) and are local:
joint 0 is the global root orientation, every other joint is relative to its parent's global
rotation -- exactly what :func:`humanx_jax.skeleton.forward_kinematics` consumes.

How each joint is solved (parents first, a static loop over the 22-joint tree; every operation is
vectorised over the leading axes, so it runs under ``jit``/``vmap`` with no loop over frames):

* **pelvis** (children L_hip, R_hip, spine1): a two-vector alignment. The primary vector is the
  hip axis ``L_hip - R_hip`` (matched exactly), the secondary the "up" vector from the hip midpoint
  to spine1 (matched in the plane it spans with the primary). Both vectors are rigid with the
  pelvis in forward kinematics, so the root is recovered exactly for FK-generated motion.
  (``skeleton.heading_direction`` also mixes in the shoulders, which move with the spine; they
  are not rigid with the pelvis, so they are not used for the root *rotation*. Heading for the
  representation still comes from ``skeleton.heading_yaw``.)
* **spine3** (children neck, L_collar, R_collar): the same, with the collar axis
  ``L_collar - R_collar`` as primary and collar midpoint -> neck as secondary.
* **single-child joints** (solved a tree level at a time, vectorised over the level's joints):
  the shortest-arc rotation (``rotations.quat_between``) taking the rest
  direction of the child's bone onto the observed direction, expressed in the parent's frame. This
  fixes no twist about the bone (twist is not observable from positions); it is zero twist
  relative to the parent.
* **leaf joints** (L_foot, R_foot, head, L_wrist, R_wrist): identity.

FK of the result with ``skeleton.offsets_from_joints(joints)`` reproduces the input positions
exactly when the input's multi-child joints keep the rest geometry (any FK-generated motion);
on real captures the residual comes only from the pelvis / spine3 children not matching the rest
pose's bone directions (see tests/test_ik.py for measured numbers).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax import rotations as R
from humanx_jax.skeleton import NUM_JOINTS, PARENTS, REST_POSITIONS

CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS))
LEAVES: tuple[int, ...] = tuple(j for j in range(NUM_JOINTS) if not CHILDREN[j])

# (primary a, secondary b) vectors of the two multi-child joints, each as (plus, minus) pairs of
# joint-index tuples whose mean is taken: vector = mean(plus) - mean(minus).
_PELVIS_VECTORS = (((1,), (2,)), ((3,), (1, 2)))     # hips axis; hip midpoint -> spine1
_SPINE3_VECTORS = (((13,), (14,)), ((12,), (13, 14)))  # collar axis; collar midpoint -> neck


def _vec(joints, spec):
    plus, minus = spec
    a = sum(joints[..., i, :] for i in plus) / len(plus)
    b = sum(joints[..., i, :] for i in minus) / len(minus)
    return a - b


def _frame(a, b):
    """Orthonormal frame (columns e1, e2, e3) with e1 along a, e2 in the (a, b) plane.

    a, b: (..., 3) -> (..., 3, 3).
    """
    e1 = a / jnp.maximum(jnp.linalg.norm(a, axis=-1, keepdims=True), 1e-8)
    b = b - jnp.sum(b * e1, axis=-1, keepdims=True) * e1
    e2 = b / jnp.maximum(jnp.linalg.norm(b, axis=-1, keepdims=True), 1e-8)
    e3 = jnp.cross(e1, e2)
    return jnp.stack([e1, e2, e3], axis=-1)


def two_vector_rotation(a_from, b_from, a_to, b_to):
    """Rotation taking direction a_from exactly onto a_to and b_from into the (a_to, b_to) plane.

    All (..., 3) (broadcastable) -> quaternion (..., 4).
    """
    f_from = _frame(a_from, b_from)
    f_to = _frame(a_to, b_to)
    return R.matrix_to_quat(f_to @ jnp.swapaxes(f_from, -1, -2))


def _rest_vec(spec):
    return jnp.asarray(_vec(jnp.asarray(REST_POSITIONS), spec))


def root_rotation(joints):
    """Global root (pelvis) orientation from positions. joints: (..., 22, 3) -> (..., 4).

    Two-vector alignment of the hip axis and the hip-midpoint -> spine1 vector with the rest pose.
    """
    j = jnp.asarray(joints, jnp.float32)
    return two_vector_rotation(_rest_vec(_PELVIS_VECTORS[0]), _rest_vec(_PELVIS_VECTORS[1]),
                               _vec(j, _PELVIS_VECTORS[0]), _vec(j, _PELVIS_VECTORS[1]))


def _depth(j: int) -> int:
    return 0 if PARENTS[j] < 0 else 1 + _depth(PARENTS[j])


# Joints grouped by tree depth: each level is solved in one vectorised step (8 levels instead of
# 21 sequential joints -> a smaller graph, faster compiles).
LEVELS: tuple[tuple[int, ...], ...] = tuple(
    tuple(j for j in range(1, NUM_JOINTS) if _depth(j) == d)
    for d in range(1, 1 + max(_depth(j) for j in range(NUM_JOINTS))))


def rotations_from_positions(joints):
    """Local joint rotations whose forward kinematics reproduces ``joints``.

    joints: (..., 22, 3) positions (any leading axes, e.g. (T, 22, 3) or (B, T, 22, 3)), Z up.
    Returns (..., 22, 4) float32 ``(w, x, y, z)`` quaternions: joint 0 global, others relative to
    the parent's global rotation, in the rest-pose frame of :mod:`humanx_jax.skeleton`.
    Pure ``jax.numpy``; jit- and vmap-compatible.
    """
    j = jnp.asarray(joints, jnp.float32)
    if j.shape[-2:] != (NUM_JOINTS, 3):
        raise ValueError(f"rotations_from_positions: joints must be (..., 22, 3), got {j.shape}")
    rest = np.asarray(REST_POSITIONS, np.float32)
    batch = j.shape[:-2]
    local: list = [None] * NUM_JOINTS
    glob: list = [None] * NUM_JOINTS
    local[0] = glob[0] = root_rotation(j)
    for level in LEVELS:  # parents are always on the previous level
        single = [k for k in level if len(CHILDREN[k]) == 1]
        if single:
            kids = [CHILDREN[k][0] for k in single]
            g_p = jnp.stack([glob[PARENTS[k]] for k in single], axis=-2)      # (..., n, 4)
            obs = j[..., np.array(kids), :] - j[..., np.array(single), :]      # (..., n, 3)
            rest_dir = jnp.broadcast_to(jnp.asarray(rest[kids] - rest[single]), obs.shape)
            loc = R.quat_between(rest_dir, R.quat_rotate(R.quat_conj(g_p), obs))
            g = R.quat_mul(g_p, loc)
            for i, k in enumerate(single):
                local[k], glob[k] = loc[..., i, :], g[..., i, :]
        for k in level:
            if len(CHILDREN[k]) == 0:
                local[k] = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0, 0.0], jnp.float32),
                                            (*batch, 4))
                glob[k] = glob[PARENTS[k]]
            elif len(CHILDREN[k]) > 1:
                if k != 9:
                    raise AssertionError(f"unexpected multi-child joint {k}")
                g = two_vector_rotation(_rest_vec(_SPINE3_VECTORS[0]),
                                        _rest_vec(_SPINE3_VECTORS[1]),
                                        _vec(j, _SPINE3_VECTORS[0]), _vec(j, _SPINE3_VECTORS[1]))
                local[k] = R.quat_normalize(R.quat_mul(R.quat_conj(glob[PARENTS[k]]), g))
                glob[k] = g
    return jnp.stack(local, axis=-2)


def measure_offsets(joints, local_quats) -> np.ndarray:
    """The data's own rest-frame bone offsets, measured through its rotations.

    joints: (T, 22, 3) positions; local_quats: (T, 22, 4) local rotations of the same frames
    (e.g. from :func:`rotations_from_positions`). Returns (22, 3) float32: for each joint the mean
    over frames of its offset from the parent expressed in the parent's global frame (row 0: the
    mean pelvis position). Forward kinematics with these offsets reproduces captures whose rig
    differs from ``skeleton.REST_POSITIONS`` (wider hips, other collar placement) far better than
    ``skeleton.offsets_from_joints``, which keeps the template's bone directions.
    """
    from humanx_jax.skeleton import forward_kinematics, rest_offsets

    j = jnp.asarray(joints, jnp.float32)
    _, glob = jax.jit(forward_kinematics)(jnp.asarray(local_quats, jnp.float32), j[:, 0],
                                          rest_offsets())
    out = np.zeros((NUM_JOINTS, 3), np.float32)
    out[0] = np.asarray(j[:, 0].mean(0))
    for c in range(1, NUM_JOINTS):
        p = PARENTS[c]
        out[c] = np.asarray(R.quat_rotate(R.quat_conj(glob[:, p]), j[:, c] - j[:, p]).mean(0))
    return out

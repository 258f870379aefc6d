"""The project's one rotation module (pure ``jax.numpy``; also accepts NumPy input).

Conventions, used everywhere in the project:

* quaternions are ``(..., 4)`` in ``(w, x, y, z)`` order, unit norm, and rotate vectors actively:
  ``v' = q v q*``;
* rotation matrices are ``(..., 3, 3)`` and act on column vectors: ``v' = R @ v``;
* axis-angle is ``(..., 3)``: unit axis times angle in radians;
* the continuous 6D form (Zhou et al. 2019) is ``(..., 6)``: the first two *columns* of ``R``,
  concatenated ``[R[:, 0], R[:, 1]]``;
* Euler angles are intrinsic rotations applied in the order the axis string names them
  (BVH semantics: channels ``Zrotation Yrotation Xrotation`` give ``R = Rz @ Ry @ Rx``).
"""

from __future__ import annotations

import jax.numpy as jnp

_EPS = 1e-8


def quat_normalize(q):
    """Unit quaternion. q: (..., 4)."""
    return q / jnp.maximum(jnp.linalg.norm(q, axis=-1, keepdims=True), _EPS)


def quat_identity(shape=()):
    """Identity quaternions of batch shape ``shape`` -> (*shape, 4)."""
    return jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0, 0.0], jnp.float32), (*shape, 4))


def quat_conj(q):
    """Conjugate (inverse of a unit quaternion). q: (..., 4)."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_mul(a, b):
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``). a, b: (..., 4)."""
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_rotate(q, v):
    """Rotate vectors. q: (..., 4), v: (..., 3) -> (..., 3)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_to_matrix(q):
    """q: (..., 4) -> (..., 3, 3)."""
    q = quat_normalize(q)
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat(m):
    """m: (..., 3, 3) -> (..., 4) with w >= 0. Branch-free (Shepperd's method via ``where``)."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    # Four candidate solutions; pick the numerically best per element.
    s0 = jnp.sqrt(jnp.maximum(1.0 + tr, _EPS)) * 2.0
    q0 = jnp.stack([0.25 * s0, (m[..., 2, 1] - m[..., 1, 2]) / s0,
                    (m[..., 0, 2] - m[..., 2, 0]) / s0, (m[..., 1, 0] - m[..., 0, 1]) / s0], -1)
    s1 = jnp.sqrt(jnp.maximum(1.0 + m00 - m11 - m22, _EPS)) * 2.0
    q1 = jnp.stack([(m[..., 2, 1] - m[..., 1, 2]) / s1, 0.25 * s1,
                    (m[..., 0, 1] + m[..., 1, 0]) / s1, (m[..., 0, 2] + m[..., 2, 0]) / s1], -1)
    s2 = jnp.sqrt(jnp.maximum(1.0 + m11 - m00 - m22, _EPS)) * 2.0
    q2 = jnp.stack([(m[..., 0, 2] - m[..., 2, 0]) / s2, (m[..., 0, 1] + m[..., 1, 0]) / s2,
                    0.25 * s2, (m[..., 1, 2] + m[..., 2, 1]) / s2], -1)
    s3 = jnp.sqrt(jnp.maximum(1.0 + m22 - m00 - m11, _EPS)) * 2.0
    q3 = jnp.stack([(m[..., 1, 0] - m[..., 0, 1]) / s3, (m[..., 0, 2] + m[..., 2, 0]) / s3,
                    (m[..., 1, 2] + m[..., 2, 1]) / s3, 0.25 * s3], -1)
    choice = jnp.argmax(jnp.stack([tr, m00, m11, m22], -1), axis=-1)[..., None]
    q = jnp.where(choice == 0, q0, jnp.where(choice == 1, q1, jnp.where(choice == 2, q2, q3)))
    q = quat_normalize(q)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def axis_angle_to_quat(aa):
    """aa: (..., 3) -> (..., 4). Stable near zero angle."""
    angle = jnp.linalg.norm(aa, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < 1e-6
    safe = jnp.where(small, 1.0, angle)
    scale = jnp.where(small, 0.5 - angle**2 / 48.0, jnp.sin(half) / safe)
    return jnp.concatenate([jnp.cos(half), aa * scale], axis=-1)


def quat_to_axis_angle(q):
    """q: (..., 4) -> (..., 3), angle in [0, pi]."""
    q = quat_normalize(q)
    q = q * jnp.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = jnp.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * jnp.arctan2(s, q[..., :1])
    small = s < 1e-7
    scale = jnp.where(small, 2.0, angle / jnp.where(small, 1.0, s))
    return v * scale


def axis_angle_to_matrix(aa):
    """aa: (..., 3) -> (..., 3, 3)."""
    return quat_to_matrix(axis_angle_to_quat(aa))


def matrix_to_axis_angle(m):
    """m: (..., 3, 3) -> (..., 3)."""
    return quat_to_axis_angle(matrix_to_quat(m))


def matrix_to_6d(m):
    """m: (..., 3, 3) -> (..., 6), the first two columns."""
    return jnp.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def sixd_to_matrix(d6):
    """d6: (..., 6) -> (..., 3, 3) by Gram-Schmidt (any 6-vector maps to a rotation)."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / jnp.maximum(jnp.linalg.norm(a1, axis=-1, keepdims=True), _EPS)
    a2 = a2 - jnp.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / jnp.maximum(jnp.linalg.norm(a2, axis=-1, keepdims=True), _EPS)
    b3 = jnp.cross(b1, b2)
    return jnp.stack([b1, b2, b3], axis=-1)


def quat_to_6d(q):
    """q: (..., 4) -> (..., 6)."""
    return matrix_to_6d(quat_to_matrix(q))


def sixd_to_quat(d6):
    """d6: (..., 6) -> (..., 4)."""
    return matrix_to_quat(sixd_to_matrix(d6))


def _axis_matrix(axis: str, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(angle), jnp.zeros_like(angle)
    if axis == "X":
        rows = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "Y":
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    elif axis == "Z":
        rows = [[c, -s, z], [s, c, z], [z, z, o]]
    else:
        raise ValueError(f"unknown rotation axis {axis!r}; expected X, Y or Z")
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def euler_to_matrix(angles, order: str):
    """Intrinsic Euler angles in radians. angles: (..., 3) in ``order`` (e.g. "ZYX") -> (..., 3, 3).

    ``R = R_{order[0]}(a0) @ R_{order[1]}(a1) @ R_{order[2]}(a2)``, which is how BVH channels
    compose.
    """
    order = order.upper()
    if len(order) != 3 or set(order) - set("XYZ"):
        raise ValueError(f"Euler order must be three of X/Y/Z, got {order!r}")
    m = _axis_matrix(order[0], angles[..., 0])
    m = m @ _axis_matrix(order[1], angles[..., 1])
    return m @ _axis_matrix(order[2], angles[..., 2])


def yaw_to_quat(yaw):
    """Rotation about +Z. yaw: (...,) radians -> (..., 4)."""
    half = 0.5 * yaw
    z = jnp.zeros_like(yaw)
    return jnp.stack([jnp.cos(half), z, z, jnp.sin(half)], axis=-1)


def yaw_to_matrix(yaw):
    """Rotation about +Z. yaw: (...,) radians -> (..., 3, 3)."""
    return _axis_matrix("Z", yaw)


def rotate_z(v, yaw):
    """Rotate vectors about +Z. v: (..., 3), yaw: broadcastable to v[..., 0] -> (..., 3)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    x, y = v[..., 0], v[..., 1]
    return jnp.stack([c * x - s * y, s * x + c * y, v[..., 2]], axis=-1)


def quat_between(a, b):
    """Shortest-arc rotation taking direction ``a`` onto ``b``. a, b: (..., 3) -> (..., 4).

    For opposite vectors it rotates by pi about an axis perpendicular to ``a``.
    """
    a = a / jnp.maximum(jnp.linalg.norm(a, axis=-1, keepdims=True), _EPS)
    b = b / jnp.maximum(jnp.linalg.norm(b, axis=-1, keepdims=True), _EPS)
    d = jnp.sum(a * b, axis=-1, keepdims=True)
    c = jnp.cross(a, b)
    q = jnp.concatenate([1.0 + d, c], axis=-1)
    # Opposite: pick any axis orthogonal to a.
    ortho = jnp.cross(a, jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0], a.dtype), a.shape))
    ortho2 = jnp.cross(a, jnp.broadcast_to(jnp.array([0.0, 1.0, 0.0], a.dtype), a.shape))
    ortho = jnp.where(jnp.linalg.norm(ortho, axis=-1, keepdims=True) < 1e-4, ortho2, ortho)
    q_opp = jnp.concatenate([jnp.zeros_like(d), ortho], axis=-1)
    return quat_normalize(jnp.where(d < -1.0 + 1e-6, q_opp, q))


def quat_slerp(a, b, t):
    """Spherical interpolation. a, b: (..., 4); t: broadcastable to (...,) in [0, 1]."""
    t = jnp.asarray(t)[..., None]
    d = jnp.sum(a * b, axis=-1, keepdims=True)
    b = jnp.where(d < 0, -b, b)
    d = jnp.abs(d)
    theta = jnp.arccos(jnp.clip(d, -1.0, 1.0))
    sin_t = jnp.sin(theta)
    lin = d > 0.9995
    wa = jnp.where(lin, 1.0 - t, jnp.sin((1.0 - t) * theta) / jnp.where(lin, 1.0, sin_t))
    wb = jnp.where(lin, t, jnp.sin(t * theta) / jnp.where(lin, 1.0, sin_t))
    return quat_normalize(wa * a + wb * b)


def quat_angle(a, b):
    """Geodesic angle between rotations, radians in [0, pi]. a, b: (..., 4) -> (...,)."""
    d = jnp.abs(jnp.sum(quat_normalize(a) * quat_normalize(b), axis=-1))
    return 2.0 * jnp.arccos(jnp.clip(d, 0.0, 1.0))

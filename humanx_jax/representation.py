"""Reactor-centric interaction representation (paper: "Reactor-centric Interaction Modeling").

A two-person window of T frames -- reactor and actor joints ``(T, 22, 3)`` in world (Z up,
metres, 30 fps) -- becomes ``z (T, 443) = concat(x (263), y (144), I (36))``.

**Canonicalisation.** The reference is the reactor at window frame 0: translate so its pelvis xy
is at the origin and rotate about +Z by ``-yaw0`` (``skeleton.heading_yaw``) so it faces +X. The
actor gets the same transform. ``transform = Transform(origin_xy, yaw)`` maps canonical -> world:
``world = Rz(yaw) @ canonical + (origin_xy, 0)``.

**Per-frame reference frame.** Every "local"/"relative" feature is expressed in a per-frame
reference frame ``(o_t, psi_t)``: with ``cfg.canonical=True`` it is the reactor's own heading
frame (``o_t`` = reactor pelvis xy, ``psi_t`` = reactor heading yaw at frame t, both in the
canonical frame); with ``cfg.canonical=False`` (the "non-canonical" ablation, InterGen-style
global coordinates) it is the fixed world frame (``o_t = 0, psi_t = 0``) and the transform is the
identity. Backward differences use ``t-1``; frame -1 is defined as the reference origin
(``p_{-1} = 0, yaw_{-1} = 0, psi_{-1} = 0``), so in canonical mode all frame-0 velocities are 0
(the reactor starts at the origin facing +X) while in non-canonical mode the frame-0 root
velocity / yaw velocity hold the absolute start state -- which keeps ``recover`` exact in both.

Reactor features x (263), per frame t, in this order (see :data:`LAYOUT`):

====================  ====  ==========================================================
``root_height``          1  pelvis z
``root_yaw_vel``         1  wrap(yaw_t - yaw_{t-1}) to (-pi, pi]; reactor heading yaw
``root_vel``             2  Rz(-psi_{t-1}) (p_t - p_{t-1}), p = pelvis xy
``local_pos``        21*3  Rz(-psi_t) (j_t - o_t) for joints 1..21 (z absolute)
``local_vel``        22*3  Rz(-psi_{t-1}) (j_t - j_{t-1}); 0 at t = 0
``rot6d``            21*6  local rotations of joints 1..21, ``rotations.quat_to_6d``
``foot_contact``         4  ``data.ops.foot_contacts`` (L_ankle, L_foot, R_ankle, R_foot)
====================  ====  ==========================================================

Actor features y (144), relative to the reactor's per-frame reference frame:

====================  ====  ==========================================================
``actor_root``           3  Rz(-psi_t) (a_pelvis_t - o_t) (z absolute)
``actor_rot``            2  cos, sin of (actor heading yaw_t - psi_t)
``actor_root_vel``       3  Rz(-psi_{t-1}) (a_pelvis_t - a_pelvis_{t-1}); 0 at t = 0
``actor_pos``        22*3  Rz(-psi_t) (a_t - o_t) (z absolute)
``actor_vel``        22*3  Rz(-psi_{t-1}) (a_t - a_{t-1}); 0 at t = 0
``actor_contact``        4  actor foot contacts
====================  ====  ==========================================================

Interaction field I (36): 6x6 binary field over ``skeleton.CONTACT_JOINTS`` (pelvis, head, L/R
ankle, L/R wrist), reactor joint = row, actor joint = column (row-major), 1 where the distance is
below ``cfg.contact_threshold``.

Velocities are per frame (metres per frame at 30 fps), not per second.

**Recovery.** ``recover`` integrates the root: ``yaw_t = sum_{s<=t} root_yaw_vel_s`` and
``p_t = p_{t-1} + Rz(psi_{t-1}) root_vel_t`` (so in canonical mode yaw_0 = 0, p_0 = 0), places the
reactor joints from ``local_pos`` and the actor from ``actor_pos``, and applies the transform.
The reactor's local rotations of joints 1..21 come from the 6D features; the root rotation is
not a feature: it is re-derived from the recovered joint positions with
``data.ik.root_rotation`` (so it carries the pelvis tilt the positions imply, and forward
kinematics of the recovered rotations reproduces the recovered joints for IK-derived rotations).
The recovered joint positions do not depend on the rotations.

Everything here is pure ``jax.numpy``: jit-, vmap- and grad-compatible, with any leading batch
axes (``(..., T, 22, 3)`` in, ``(..., T, 443)`` out). Pass ``cfg`` as a static argument under
``jit`` (it is a frozen dataclass).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp

from humanx_jax import rotations as R
from humanx_jax.config import RepresentationConfig
from humanx_jax.data import ik
from humanx_jax.data.ops import foot_contacts
from humanx_jax.skeleton import CONTACT_JOINTS, FOOT_JOINTS, FPS, NUM_JOINTS, heading_yaw


def _s(a: int, b: int):
    return dataclasses.field(default_factory=lambda: slice(a, b))


@dataclasses.dataclass(frozen=True)
class Layout:
    """Named slices of the 443-dim feature vector z (see the module docstring)."""

    # reactor x
    root_height: slice = _s(0, 1)
    root_yaw_vel: slice = _s(1, 2)
    root_vel: slice = _s(2, 4)
    local_pos: slice = _s(4, 67)
    local_vel: slice = _s(67, 133)
    rot6d: slice = _s(133, 259)
    foot_contact: slice = _s(259, 263)
    # actor y
    actor_root: slice = _s(263, 266)
    actor_rot: slice = _s(266, 268)
    actor_root_vel: slice = _s(268, 271)
    actor_pos: slice = _s(271, 337)
    actor_vel: slice = _s(337, 403)
    actor_contact: slice = _s(403, 407)
    # interaction field I
    field: slice = _s(407, 443)
    # the three blocks
    reactor: slice = _s(0, 263)
    actor: slice = _s(263, 407)

    def groups(self) -> dict[str, slice]:
        """The 14 feature groups in order (excluding the block slices ``reactor``/``actor``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in ("reactor", "actor")}


LAYOUT = Layout()
REACTOR_DIM = 263
ACTOR_DIM = 144
FIELD_DIM = 36
FEATURE_DIM = 443
# Groups whose features are binary labels (0/1).
BINARY_GROUPS: tuple[str, ...] = ("foot_contact", "actor_contact", "field")


class Transform(NamedTuple):
    """Canonical -> world map: ``world = Rz(yaw) @ p + (origin_xy, 0)``.

    origin_xy: (..., 2); yaw: (...,) radians. A pytree (works through jit/vmap).
    """

    origin_xy: jnp.ndarray
    yaw: jnp.ndarray


def identity_transform(batch_shape=()) -> Transform:
    """The identity transform of the given batch shape."""
    return Transform(jnp.zeros((*batch_shape, 2), jnp.float32), jnp.zeros(batch_shape, jnp.float32))


def canonical_transform(reactor_joints) -> Transform:
    """Reactor pelvis xy and heading yaw at window frame 0.

    reactor_joints: (..., T, 22, 3) world. Returns Transform(origin_xy (..., 2), yaw0 (...)),
    which maps the canonical frame to world.
    """
    j0 = jnp.asarray(reactor_joints, jnp.float32)[..., 0, :, :]
    return Transform(j0[..., 0, :2], heading_yaw(j0))


def _pad_points(origin_xy, yaw, points_ndim_extra: int):
    """Give (..., 2) / (...,) transform arrays ``points_ndim_extra`` trailing singleton axes."""
    o = jnp.asarray(origin_xy, jnp.float32)
    y = jnp.asarray(yaw, jnp.float32)
    for _ in range(points_ndim_extra):
        o = o[..., None, :]
        y = y[..., None]
    return o, y


def _xy0(origin_xy):
    return jnp.concatenate([origin_xy, jnp.zeros_like(origin_xy[..., :1])], axis=-1)


def apply_transform(points, origin_xy, yaw):
    """Canonical -> world: ``Rz(yaw) @ points + (origin_xy, 0)``.

    points: (..., 3); origin_xy broadcastable to (..., 2); yaw broadcastable to points[..., 0].
    """
    return R.rotate_z(jnp.asarray(points), yaw) + _xy0(jnp.asarray(origin_xy, jnp.float32))


def apply_inverse_transform(points, origin_xy, yaw):
    """World -> canonical: ``Rz(-yaw) @ (points - (origin_xy, 0))``. Shapes as apply_transform."""
    return R.rotate_z(jnp.asarray(points) - _xy0(jnp.asarray(origin_xy, jnp.float32)), -yaw)


def to_world(points, transform: Transform, extra: int = 2):
    """Apply a batched transform to points with ``extra`` axes after the batch axes.

    points: (..., *extra axes, 3), e.g. joints (..., T, 22, 3) with extra=2 (the default);
    transform: Transform with (..., 2) / (...,) arrays.
    """
    o, y = _pad_points(transform.origin_xy, transform.yaw, extra)
    return apply_transform(points, o, y)


def to_canonical(points, transform: Transform, extra: int = 2):
    """Inverse of :func:`to_world` (same shapes)."""
    o, y = _pad_points(transform.origin_xy, transform.yaw, extra)
    return apply_inverse_transform(points, o, y)


def wrap_angle(a):
    """Wrap radians to (-pi, pi]. a: any shape."""
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def _prev(x, axis: int):
    """x shifted one step along the time ``axis`` with zeros at t=0 (frame -1 := 0)."""
    x = jnp.moveaxis(x, axis, 0)
    out = jnp.concatenate([jnp.zeros_like(x[:1]), x[:-1]], axis=0)
    return jnp.moveaxis(out, 0, axis)


def _bdiff(x, axis: int):
    """Backward difference along ``axis`` with 0 at t=0."""
    x = jnp.moveaxis(x, axis, 0)
    d = jnp.concatenate([jnp.zeros_like(x[:1]), x[1:] - x[:-1]], axis=0)
    return jnp.moveaxis(d, 0, axis)


def contact_field(reactor_joints, actor_joints, threshold: float = 0.2):
    """Binary 6x6 interaction field. reactor_joints, actor_joints: (..., 22, 3).

    Returns (..., 36) float32: row = reactor joint, column = actor joint of CONTACT_JOINTS,
    1 where their distance is below ``threshold`` metres.
    """
    idx = jnp.array(CONTACT_JOINTS)
    r = reactor_joints[..., idx, :]
    a = actor_joints[..., idx, :]
    d = jnp.linalg.norm(r[..., :, None, :] - a[..., None, :, :], axis=-1)
    f = (d < threshold).astype(jnp.float32)
    return f.reshape(*f.shape[:-2], FIELD_DIM)


def features(reactor_c, actor_c, reactor_rot, cfg: RepresentationConfig = RepresentationConfig()):
    """Features z of joints already in the window's canonical frame.

    reactor_c, actor_c: (..., T, 22, 3); reactor_rot: (..., T, 22, 4) local rotations (joint 0 is
    ignored). Returns z (..., T, 443). Most callers want :func:`canonicalise`.
    """
    rc = jnp.asarray(reactor_c, jnp.float32)
    ac = jnp.asarray(actor_c, jnp.float32)
    T = rc.shape[-3]
    yaw = heading_yaw(rc)                              # (..., T)
    p = rc[..., 0, :2]                                 # (..., T, 2)
    if cfg.canonical:
        psi, o = yaw, p
    else:
        psi, o = jnp.zeros_like(yaw), jnp.zeros_like(p)
    psi_prev = _prev(psi, -1)
    o3 = _xy0(o)[..., None, :]                         # (..., T, 1, 3)

    def rel_pos(j):
        return R.rotate_z(j - o3, -psi[..., None])

    def rel_vel(j):
        return R.rotate_z(_bdiff(j, -3), -psi_prev[..., None])

    root_height = rc[..., 0, 2:3]
    root_yaw_vel = wrap_angle(yaw - _prev(yaw, -1))[..., None]
    dp = p - _prev(p, -2)
    root_vel = R.rotate_z(_xy0(dp), -psi_prev)[..., :2]
    local_pos = rel_pos(rc)[..., 1:, :]
    local_vel = rel_vel(rc)
    rot6d = R.quat_to_6d(jnp.asarray(reactor_rot, jnp.float32)[..., 1:, :])
    fc_r = foot_contacts(rc, fps=FPS, height=cfg.foot_height, speed=cfg.foot_speed)

    a_yaw = heading_yaw(ac)
    a_rel = rel_pos(ac)
    a_vel = rel_vel(ac)
    d_yaw = a_yaw - psi
    actor_rot = jnp.stack([jnp.cos(d_yaw), jnp.sin(d_yaw)], axis=-1)
    fc_a = foot_contacts(ac, fps=FPS, height=cfg.foot_height, speed=cfg.foot_speed)
    field = contact_field(rc, ac, cfg.contact_threshold)

    lead = rc.shape[:-2]
    parts = [
        root_height, root_yaw_vel, root_vel,
        local_pos.reshape(*lead, 63), local_vel.reshape(*lead, 66),
        rot6d.reshape(*lead, 126), fc_r,
        a_rel[..., 0, :], actor_rot, a_vel[..., 0, :],
        a_rel.reshape(*lead, 66), a_vel.reshape(*lead, 66), fc_a,
        field,
    ]
    z = jnp.concatenate(parts, axis=-1)
    assert z.shape[-1] == FEATURE_DIM and z.shape[-2] == T, z.shape
    return z


def canonicalise(reactor, actor, reactor_rot=None,
                 cfg: RepresentationConfig = RepresentationConfig()):
    """Reactor-centric features of a two-person window.

    reactor, actor: (..., T, 22, 3) world joints; reactor_rot: optional (..., T, 22, 4) local
    rotations (derived with ``data.ik.rotations_from_positions`` when None).
    Returns ``(z (..., T, 443), transform)`` with transform = Transform(origin_xy (..., 2),
    yaw (...)) mapping canonical -> world (identity when ``cfg.canonical`` is False).
    """
    reactor = jnp.asarray(reactor, jnp.float32)
    actor = jnp.asarray(actor, jnp.float32)
    if reactor.shape != actor.shape or reactor.shape[-2:] != (NUM_JOINTS, 3) or reactor.ndim < 3:
        raise ValueError(f"canonicalise: reactor and actor must both be (..., T, 22, 3); got "
                         f"{reactor.shape} and {actor.shape}")
    if reactor_rot is not None:
        reactor_rot = jnp.asarray(reactor_rot, jnp.float32)
        if reactor_rot.shape != reactor.shape[:-1] + (4,):
            raise ValueError(f"canonicalise: reactor_rot must be {reactor.shape[:-1] + (4,)}, "
                             f"got {reactor_rot.shape}")
    if cfg.canonical:
        tr = canonical_transform(reactor)
    else:
        tr = identity_transform(reactor.shape[:-3])
    rc = to_canonical(reactor, tr)
    ac = to_canonical(actor, tr)
    rot = ik.rotations_from_positions(rc) if reactor_rot is None else reactor_rot
    return features(rc, ac, rot, cfg), tr


def recover_root(z, transform: Transform | None = None, start_xy=None, start_yaw=None,
                 cfg: RepresentationConfig = RepresentationConfig()):
    """Reactor root trajectory from features.

    z: (..., T, 443). start_xy (..., 2) / start_yaw (...): optional root state at frame 0 in the
    canonical frame, replacing the one the features imply (which is (0, 0), 0 in canonical mode).
    Returns (root_xy (..., T, 2), yaw (..., T)) in world when ``transform`` is given (else in the
    canonical frame); yaw is the reactor heading yaw (not wrapped).
    """
    p, yaw = _integrate_root(z, start_xy, start_yaw, cfg)
    if transform is None:
        return p, yaw
    o, y = _pad_points(transform.origin_xy, transform.yaw, 1)
    pw = R.rotate_z(_xy0(p), y)[..., :2] + o
    return pw, yaw + y


def _integrate_root(z, start_xy, start_yaw, cfg):
    z = jnp.asarray(z)
    yaw_vel = z[..., :, LAYOUT.root_yaw_vel.start]
    if start_yaw is not None:
        yaw_vel = yaw_vel.at[..., 0].set(jnp.asarray(start_yaw, z.dtype))
    yaw = jnp.cumsum(yaw_vel, axis=-1)                 # (..., T)
    psi_prev = _prev(yaw, -1) if cfg.canonical else jnp.zeros_like(yaw)
    v = z[..., :, LAYOUT.root_vel]
    dp = R.rotate_z(_xy0(v), psi_prev)[..., :2]
    if start_xy is not None:
        dp = dp.at[..., 0, :].set(jnp.asarray(start_xy, z.dtype))
    return jnp.cumsum(dp, axis=-2), yaw


def recover_joints(z, transform: Transform | None = None, start_xy=None, start_yaw=None,
                   cfg: RepresentationConfig = RepresentationConfig()):
    """Reactor and actor joints from features (no rotations; cheaper, differentiable).

    z: (..., T, 443); transform: canonical -> world (None: stay in the canonical frame);
    start_xy / start_yaw: see :func:`recover_root`.
    Returns (reactor_joints (..., T, 22, 3), actor_joints (..., T, 22, 3)).
    """
    z = jnp.asarray(z)
    p, yaw = _integrate_root(z, start_xy, start_yaw, cfg)
    if cfg.canonical:
        psi, o = yaw, p
    else:
        psi, o = jnp.zeros_like(yaw), jnp.zeros_like(p)
    lead = z.shape[:-1]
    o3 = _xy0(o)[..., None, :]
    local = z[..., LAYOUT.local_pos].reshape(*lead, NUM_JOINTS - 1, 3)
    body = R.rotate_z(local, psi[..., None]) + o3
    pelvis = jnp.concatenate([p, z[..., LAYOUT.root_height]], axis=-1)[..., None, :]
    reactor = jnp.concatenate([pelvis, body], axis=-2)
    apos = z[..., LAYOUT.actor_pos].reshape(*lead, NUM_JOINTS, 3)
    actor = R.rotate_z(apos, psi[..., None]) + o3
    if transform is not None:
        reactor = to_world(reactor, transform)
        actor = to_world(actor, transform)
    return reactor, actor


def recover(z, transform: Transform | None = None, start_xy=None, start_yaw=None,
            cfg: RepresentationConfig = RepresentationConfig()):
    """Inverse of :func:`canonicalise`.

    z: (..., T, 443); transform: Transform (canonical -> world) as returned by canonicalise, or
    None to stay in the canonical frame; start_xy (..., 2) / start_yaw (...): optional canonical
    root state at frame 0 (to continue a history; default: what z implies).
    Returns (reactor_joints (..., T, 22, 3), actor_joints (..., T, 22, 3),
    reactor_rot (..., T, 22, 4)): local rotations, joints 1..21 from the 6D features, joint 0
    re-derived from the recovered positions (``data.ik.root_rotation``; not a feature).
    """
    reactor, actor = recover_joints(z, transform, start_xy, start_yaw, cfg)
    z = jnp.asarray(z)
    lead = z.shape[:-1]
    body = R.sixd_to_quat(z[..., LAYOUT.rot6d].reshape(*lead, NUM_JOINTS - 1, 6))
    root = ik.root_rotation(reactor)[..., None, :]
    return reactor, actor, jnp.concatenate([root, body], axis=-2)


def recover_from(z, start_xy, start_yaw, transform: Transform | None = None,
                 cfg: RepresentationConfig = RepresentationConfig()):
    """:func:`recover` starting the root integration at a given canonical root state.

    z: (..., T, 443); start_xy: (..., 2); start_yaw: (...,). Same returns as :func:`recover`.
    """
    return recover(z, transform, start_xy, start_yaw, cfg)


def foot_velocity_world(z, transform: Transform | None = None, fps: float = FPS,
                        cfg: RepresentationConfig = RepresentationConfig()):
    """Foot joint velocities from recovered joints (differentiable; for the foot-contact loss).

    z: (..., T, 443). Returns (reactor_foot_vel (..., T, 4, 3), actor_foot_vel (..., T, 4, 3)) in
    m/s for FOOT_JOINTS (L_ankle, L_foot, R_ankle, R_foot), backward differences, 0 at t=0; in
    world axes when ``transform`` is given, else canonical axes (speeds are the same either way).
    """
    reactor, actor = recover_joints(z, transform, cfg=cfg)
    idx = jnp.array(FOOT_JOINTS)
    return (_bdiff(reactor[..., idx, :], -3) * fps, _bdiff(actor[..., idx, :], -3) * fps)

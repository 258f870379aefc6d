"""Clearance from the actor: the tracker's reference moved out of a real actor it would walk into.

The actor-aware part of the tracker that needs no training. A plan is made for the actor the
planner predicted; when the real actor stands somewhere else (the paper's safety case: someone in
the reactor's way), following the plan walks through them. Each control step this module moves
the reference reactor on the ground, away from the real actor, by the least distance that keeps
its capsule body ``margin`` clear of the actor's, and the tracker follows the moved reference.

- **The body.** Both people are the capsule body of ``humanx_jax.skeleton`` (22 capsules: the
  bones and a head sphere, the one ``eval.metrics.interpenetration_volume`` measures), each
  capsule sampled at :data:`SAMPLES` points along its axis.
- **The least shift.** The shift is ``s * u`` with ``u`` the ground-plane direction from the
  actor's pelvis to the reference pelvis. For a reactor point ``p`` and an actor point ``a`` with
  radii summing (with the margin) to ``R``, ``|p + s u - a| < R`` holds on one interval of ``s``
  (a quadratic); ``s`` is the end of the last such interval (0 when no point pair overlaps at any
  ``s >= 0``): closed form, every pair at once, no iteration.
- **Only where the plan did not expect the actor.** The shift is scaled by the gate
  ``clip((w - gate_lo) / (gate_hi - gate_lo), 0, 1)`` of the paper's actor weight
  ``w = envs.tracking.actor_weight`` (with its pelvis-distance term): a real actor where the
  planner predicted one (a handshake, a hug) leaves the plan's contact alone.
- **Smooth.** The applied shift moves toward the needed one by at most ``speed / 30`` m per
  control step, and back toward a smaller one by at most ``release / 30`` (it starts at the
  needed one on a reset), so the reference never jumps. Only positions move: the reference's
  velocities stay the plan's (with the shift's velocity added the shipped policy fell more).

Pure functions of arrays; jit/vmap freely. ``envs.tracking.TrackingEnv`` (training and
``eval.tracking``) and ``humanx_jax.interaction.TrackerPhysics`` (``react``, ``serve``, ``eval``)
call :func:`needed_shift` / :func:`step_shift` the same way (``EnvConfig.clear_margin`` > 0).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from humanx_jax.skeleton import BODY_RADII, body_capsules

SAMPLES = 4                     # points per capsule (ends included)
_S = np.linspace(0.0, 1.0, SAMPLES, dtype=np.float32)
_RADII = np.repeat(BODY_RADII, SAMPLES)          # (22 * SAMPLES,)


def body_points(joints):
    """Sample points of the capsule body. joints: (..., 22, 3) -> (..., 22 * SAMPLES, 3)."""
    seg = body_capsules(joints)                                           # (..., 22, 2, 3)
    a, b = seg[..., 0, :], seg[..., 1, :]
    pts = a[..., :, None, :] + _S[:, None] * (b - a)[..., :, None, :]   # (..., 22, S, 3)
    return pts.reshape(pts.shape[:-3] + (-1, 3))


def away_direction(ref_joints, actor):
    """Unit ground-plane direction (3,) from the actor's pelvis to the reference pelvis; when
    they stand on one spot, the reference's backward direction. ref_joints, actor: (22, 3)."""
    d = (ref_joints[0] - actor[0]) * jnp.array([1.0, 1.0, 0.0])
    n = jnp.linalg.norm(d)
    # backward from the hips: the right-to-left hip vector (Z up) turned by +90 degrees
    side = (ref_joints[1] - ref_joints[2]) * jnp.array([1.0, 1.0, 0.0])
    back = jnp.array([-side[1], side[0], 0.0])
    back = back / jnp.maximum(jnp.linalg.norm(back), 1e-9)
    return jnp.where(n > 1e-3, d / jnp.maximum(n, 1e-9), back)


def needed_shift(ref_joints, actor, margin: float):
    """The least ground-plane shift (3,) of the reference body that clears the actor's by
    ``margin`` m (module docstring). ref_joints, actor: (22, 3) world joints. -> (3,)."""
    u = away_direction(ref_joints, actor)
    p, a = body_points(ref_joints), body_points(actor)                     # (P, 3)
    d = p[:, None, :] - a[None, :, :]                                        # (P, P, 3)
    r = jnp.asarray(_RADII)
    rr = (r[:, None] + r[None, :] + margin) ** 2
    b = d @ u                                                                 # (P, P)
    disc = b * b - (jnp.sum(d * d, -1) - rr)
    end = -b + jnp.sqrt(jnp.maximum(disc, 0.0))
    s = jnp.max(jnp.where(disc > 0.0, end, 0.0))
    return jnp.maximum(s, 0.0) * u


def gate(w, lo: float, hi: float):
    """Gate in [0, 1] of the actor weight w (): 0 at or below lo, 1 at or above hi."""
    return jnp.clip((w - lo) / max(hi - lo, 1e-6), 0.0, 1.0)


def step_shift(prev, target, max_step: float, max_release: float):
    """The applied shift moved toward ``target`` by at most ``max_step`` m, or ``max_release``
    m when the target is the shorter (the actor leaving: the reference comes back slowly, so a
    swinging arm does not rock the reactor back and forth). prev, target: (3,) -> (3,)."""
    d = target - prev
    n = jnp.linalg.norm(d)
    cap = jnp.where(jnp.linalg.norm(target) >= jnp.linalg.norm(prev), max_step, max_release)
    return prev + d * jnp.minimum(1.0, cap / jnp.maximum(n, 1e-9))

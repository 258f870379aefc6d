"""Motion operations shared by every loader and by the representation.

Array functions here are written with ``jax.numpy`` so they also run inside ``jit``; they take
NumPy input too.
"""

from __future__ import annotations

import jax.numpy as jnp

from humanx_jax.skeleton import FOOT_JOINTS


def foot_contacts(joints, fps: float = 30.0, height=(0.12, 0.06), speed: float = 0.5):
    """Binary foot contact labels from positions.

    joints: (..., T, 22, 3) world positions, Z up, floor at z=0.
    height: (ankle, foot) height thresholds in metres; speed: m/s threshold.
    A foot joint is in contact when it is below its height threshold and its speed (backward
    difference; frame 0 uses the forward one) is below ``speed``.
    Returns (..., T, 4) float32 for (L_ankle, L_foot, R_ankle, R_foot).
    """
    j = jnp.asarray(joints)[..., jnp.array(FOOT_JOINTS), :]
    vel = jnp.diff(j, axis=-3) * fps
    vel = jnp.concatenate([vel[..., :1, :, :], vel], axis=-3)
    spd = jnp.linalg.norm(vel, axis=-1)
    thr = jnp.array([height[0], height[1], height[0], height[1]], j.dtype)
    return ((j[..., 2] < thr) & (spd < speed)).astype(jnp.float32)

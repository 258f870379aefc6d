"""Small smooth two-person motions made by forward kinematics, for planner tests."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from humanx_jax import rotations as R
from humanx_jax import skeleton as S


def fk_motion(frames: int, seed: int, offset=(0.0, 0.0), speed=0.5, yaw0=0.0) -> np.ndarray:
    """(frames, 22, 3) smooth motion: sinusoidal joint rotations, a walking-speed root path."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    aa = 0.3 * np.sin(t[:, None, None] * rng.uniform(0.5, 2, (1, 22, 3))
                      + rng.uniform(0, 6, (1, 22, 3)))
    aa[:, 0] = 0.0
    aa[:, 0, 2] = yaw0 + 0.2 * t
    q = R.axis_angle_to_quat(jnp.asarray(aa, jnp.float32))
    root = np.stack([offset[0] + speed * t, offset[1] + 0.1 * np.sin(t), 0.95 + 0 * t], -1)
    p, _ = S.forward_kinematics(q, root.astype(np.float32), S.rest_offsets())
    return np.asarray(p)


def pair_batch(batch: int, frames: int, seed: int = 0):
    """(reactor, actor) each (batch, frames, 22, 3), the actor about 1 m in front."""
    r = np.stack([fk_motion(frames, seed + i) for i in range(batch)])
    a = np.stack([fk_motion(frames, seed + 100 + i, offset=(1.0, 0.2), yaw0=np.pi)
                  for i in range(batch)])
    return r, a

"""The planner's training objective
(paper eq. L = L_simple + 0.2 L_foot + 0.5 L_inter + 0.1 L_prefix).

All auxiliary terms are computed in physical units from denormalised features:

* ``L_simple``: mean squared error between predicted and true clean windows (normalised space).
* ``L_foot``: squared foot-joint velocity (m/s) of both people, masked by the ground-truth foot
  contact labels. Velocity features are world velocities expressed in a rotated frame, so their
  norm is the world speed (the paper's "transform to the global velocity").
  We mask with the ground-truth contacts rather than the predicted ones: a predicted mask lets the
  model zero the term by predicting "no contact".
* ``L_inter``: squared distance (m) between the 6 contact joints of the reactor and the actor
  (pelvis, head, ankles, wrists), masked by the ground-truth interaction field I, with both
  people's joints recovered in the window's canonical frame.
* ``L_prefix``: continuity at the junction between the clean history and the prediction: the
  displacement of every joint from the last history frame to the first predicted frame must equal
  the predicted joint velocity of that frame (squared metres per frame, both people). It is zero
  on real data and grows with any jump at the junction. (In m/s it would be 900 times larger and
  swamp L_simple at the start of training.)
"""

from __future__ import annotations

import jax.numpy as jnp

from humanx_jax import representation as rep
from humanx_jax import rotations as R
from humanx_jax.config import LossConfig, RepresentationConfig
from humanx_jax.skeleton import CONTACT_JOINTS, FOOT_JOINTS, FPS, NUM_JOINTS

L = rep.LAYOUT


def _joints(z, sl):
    return z[..., sl].reshape(*z.shape[:-1], NUM_JOINTS, 3)


def foot_loss(pred, target):
    """pred, target: (B, k, D) denormalised. -> scalar."""
    fidx = jnp.array(FOOT_JOINTS)
    vr = _joints(pred, L.local_vel)[..., fidx, :] * FPS
    va = _joints(pred, L.actor_vel)[..., fidx, :] * FPS
    cr = target[..., L.foot_contact]
    ca = target[..., L.actor_contact]
    return jnp.mean(jnp.sum((vr * cr[..., None]) ** 2, -1) + jnp.sum((va * ca[..., None]) ** 2, -1))


def inter_loss(pred, target, rcfg: RepresentationConfig):
    """pred, target: (B, k, D) denormalised. -> scalar."""
    r, a = rep.recover_joints(pred, cfg=rcfg)
    cidx = jnp.array(CONTACT_JOINTS)
    d = r[..., cidx, None, :] - a[..., None, cidx, :]          # (B, k, 6, 6, 3)
    field = target[..., L.field].reshape(*target.shape[:-1], 6, 6)
    return jnp.mean(jnp.sum(d**2, -1) * field)


def prefix_loss(history, pred, rcfg: RepresentationConfig):
    """history: (B, h, D), pred: (B, k, D) denormalised. -> scalar."""
    z = jnp.concatenate([history, pred], axis=1)
    h = history.shape[1]
    r, a = rep.recover_joints(z, cfg=rcfg)
    _, yaw = rep.recover_root(z, cfg=rcfg)
    psi = yaw[:, h - 1] if rcfg.canonical else jnp.zeros_like(yaw[:, h - 1])
    loss = 0.0
    for joints, sl in ((r, L.local_vel), (a, L.actor_vel)):
        disp = R.rotate_z(joints[:, h] - joints[:, h - 1], -psi[:, None])   # (B, 22, 3)
        vel = _joints(pred[:, 0], sl)                                      # (B, 22, 3)
        loss = loss + jnp.mean(jnp.sum((disp - vel) ** 2, -1))
    return loss


def planner_loss(pred_n, target_n, history_n, stats, lcfg: LossConfig,
                 rcfg: RepresentationConfig):
    """Total loss and its terms.

    pred_n, target_n: (B, k, D) normalised prediction and truth; history_n: (B, h, D) normalised
    clean history; stats: {"mean", "std"} (D,). Returns (total, {"simple", "foot", "inter",
    "prefix"}).
    """
    simple = jnp.mean((pred_n - target_n) ** 2)
    pred = pred_n * stats["std"] + stats["mean"]
    target = target_n * stats["std"] + stats["mean"]
    history = history_n * stats["std"] + stats["mean"]
    terms = {"simple": simple, "foot": foot_loss(pred, target),
             "inter": inter_loss(pred, target, rcfg), "prefix": prefix_loss(history, pred, rcfg)}
    total = simple + lcfg.foot * terms["foot"] + lcfg.inter * terms["inter"] + \
        lcfg.prefix * terms["prefix"]
    return total, terms

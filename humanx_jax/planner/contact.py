"""Interaction-field contact guidance: the planner's own contact prediction, made to happen.

The planner predicts, with every window, the interaction field I (``representation``: 6x6 contact
labels between the two people's pelvis, head, ankles and wrists). What it does not do reliably is
put its reactor's hands where the *real* actor's hands are: it meets the actor it predicts,
and over a 40-frame window that prediction drifts from the person by 0.2-0.7 m (the shipped
planner on the built-in contact clips; benchmarks/NOTES.md, session 29). This module is a
reconstruction-guidance step (in the spirit of spatial guidance for motion diffusion) that runs
inside the reverse chain: after each denoiser prediction x0 of the last ``diffusion.contact_steps``
noise levels (3 of 8 by default), ``diffusion.contact_iters`` gradient steps (10) move the
reactor's features so that its wrists come to where the actor's contact joints were last
observed, in the frames and pairs where the field the planner itself predicted says contact. The
denoiser's next step sees (and smooths) the guided window; the last level's guided prediction is
the plan.

* **Gate.** Only the reactor's wrist rows of the predicted field count, and only where the field
  is at least ``contact_gate``: a clip whose plan predicts no contact is left alone.
* **Target.** The actor's contact joints in the last history frame (what the camera saw), held
  over the window; the planner's predicted actor is not the target (its drift is the problem).
* **What moves.** The reactor's root velocity (it steps closer; scaled by
  ``diffusion.contact_root``, 0 holds the root so that only the arms reach), its local joint
  positions and its 6D rotations, through both the position features and forward kinematics of
  the rotations (so a tracker, which follows the rotations, reaches too). Never the actor
  features.

Off unless ``diffusion.contact_guidance`` (the step size) is above 0 (0.08 is the measured
setting; figures in benchmarks/NOTES.md, session 29). Pure and jit-able.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from humanx_jax import representation as rep
from humanx_jax import rotations as R
from humanx_jax import skeleton as S
from humanx_jax.config import Config
from humanx_jax.data import ik

_L = rep.LAYOUT
_CJ = S.CONTACT_JOINTS
_N = len(_CJ)
WRIST_ROWS = tuple(i for i, j in enumerate(_CJ) if j in (20, 21))   # rows 4, 5 of the field
MARGIN = 0.05    # m: wrists this close count as met (no pull inside it)
STEP_CLIP = 0.05  # largest change of one feature in one gradient step
ROOT_SCALE = 2.0  # root velocity step x k^2 / position step: a root velocity at frame s moves all
#                   later frames, so this moves the body about as far as a joint moves
ROT_SCALE = 4.0   # the 6D rotation features' step, relative to the positions' (they move the
#                   wrist by a bone length per unit, about a quarter of a position feature's)


def field_weights(fut, gate: float):
    """Gated wrist-row weights of a window's predicted field. fut: (B, k, D) denormalised
    features -> (B, k, 6, 6) in {0, 1}."""
    f = fut[..., _L.field].reshape(*fut.shape[:-1], _N, _N)
    rows = jnp.zeros((_N, _N), fut.dtype).at[jnp.array(WRIST_ROWS), :].set(1.0)
    return (f >= gate).astype(fut.dtype) * rows


def contact_loss(fut, hist, weights, target, cfg: Config):
    """Sum over frames and gated reactor joints of the squared distance, beyond MARGIN, to the
    nearest actor joint the field pairs it with (a hand meets one place, not the mean of two).

    fut: (B, k, D) denormalised window features; hist: (B, h, D) denormalised history features;
    weights: (B, k, 6, 6); target: (B, k, 6, 3) the actor's contact joints in the window's
    canonical frame. Both the recovered reactor joints and forward kinematics of its 6D
    rotations are pulled. -> scalar.
    """
    h = hist.shape[1]
    r, _ = rep.recover_joints(jnp.concatenate([hist, fut], 1), cfg=cfg.representation)
    r = r[:, h:]
    body = R.sixd_to_quat(fut[..., _L.rot6d].reshape(*fut.shape[:-1], S.NUM_JOINTS - 1, 6))
    root = jax.lax.stop_gradient(ik.root_rotation(r))[..., None, :]
    fk, _ = S.forward_kinematics(jnp.concatenate([root, body], -2), r[..., 0, :],
                                 jnp.asarray(S.rest_offsets(1.0)))
    idx = jnp.array(_CJ)
    active = jnp.any(weights > 0, axis=-1)                       # (B, k, 6) reactor rows
    loss = 0.0
    for p in (r[:, :, idx], fk[:, :, idx]):
        d = jnp.sqrt(jnp.sum((p[:, :, :, None] - target[:, :, None, :]) ** 2, -1) + 1e-12)
        nearest = jnp.min(jnp.where(weights > 0, d, 1e3), axis=-1)
        loss = loss + jnp.sum(jnp.where(active, jax.nn.relu(nearest - MARGIN) ** 2, 0.0))
    return loss


def guide(x0_n, hist_n, stats, cfg: Config):
    """One guidance pass over a denoiser prediction.

    x0_n: (B, k, D) normalised predicted window; hist_n: (B, h, D) normalised history;
    stats: {"mean", "std"} (D,). Returns the guided (B, k, D), normalised. With
    ``cfg.diffusion.contact_guidance`` = 0 it returns x0_n unchanged; so it does, per window, where
    the guided result would not be finite.
    """
    d = cfg.diffusion
    if d.contact_guidance <= 0:
        return x0_n
    mean, std = stats["mean"], stats["std"]
    hist = hist_n * std + mean
    fut = x0_n * std + mean
    h, k = hist.shape[1], fut.shape[1]
    w = jax.lax.stop_gradient(field_weights(fut, d.contact_gate))
    _, a = rep.recover_joints(hist, cfg=cfg.representation)
    target = jax.lax.stop_gradient(a[:, h - 1:h, jnp.array(_CJ)])
    target = jnp.broadcast_to(target, (target.shape[0], k, _N, 3))
    lr = (jnp.zeros(fut.shape[-1], fut.dtype).at[_L.local_pos].set(d.contact_guidance)
          .at[_L.rot6d].set(ROT_SCALE * d.contact_guidance)
          .at[_L.root_vel].set(d.contact_root * ROOT_SCALE * d.contact_guidance / k ** 2))
    grad = jax.grad(contact_loss)

    def step(_, f):
        return f - jnp.clip(lr * grad(f, hist, w, target, cfg), -STEP_CLIP, STEP_CLIP)

    fut = jax.lax.fori_loop(0, d.contact_iters, step, fut)
    out = (fut - mean) / std
    # A degenerate window (e.g. all-zero 6D features) has no rotation to differentiate: such a
    # window is passed on unguided rather than as NaN.
    ok = jnp.all(jnp.isfinite(out), axis=(-2, -1), keepdims=True)
    return jnp.where(ok, out, x0_n)

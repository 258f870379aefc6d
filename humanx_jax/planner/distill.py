"""A one- or few-step planner sampler distilled from the guided T-step planner (issue 27).

Method: **progressive distillation** (Salimans & Ho, 2022) with classifier-free guidance folded
into the first stage (as Meng et al., 2023 distil guided models). The student is the same
denoiser, initialised from the teacher; stage by stage it learns to take in one deterministic
(DDIM) step what its teacher takes in two, T -> T/2 -> ... -> ``student_steps`` (8 -> 4 -> 2 -> 1
for the paper's T = 8). Why this method here:

* The teacher predicts x0 on a discrete schedule of T = 8 levels, so every halving maps onto the
  integer levels the network already embeds (an N-step student visits levels T-1, T-1-T/N, ...):
  the teacher's weights are the right initialisation at once, with no change of parametrisation
  (a flow or average-velocity student, MeanFlow, would need one, and Jacobian-vector products),
  and no bootstrapped target network spread over only eight levels (consistency distillation).
* Each stage regresses two steps of the previous sampler onto one: a small, well-posed target,
  and every stage's student is itself a usable 4-, 2- or 1-step planner (checkpoints say which).
* Guidance goes in at the first stage: that teacher evaluates the conditional and unconditional
  branches (one batch of 2B) and combines them with ``w``; the student evaluates once, with the
  prompt or, for ``has_text = 0``, without it (where the guided teacher is the unconditional one).

Sampling is deterministic given the first noise (drawn as ``diffusion.sample`` draws it), so one
key gives one window. The teacher samples with DDPM's ancestral chain; the student follows the
teacher's deterministic DDIM chain on the same schedule and network (distillation needs a
deterministic map to regress), so its windows are not the teacher's DDPM windows for the same key.

Shapes: B batch, k future frames, h history frames, D features, E text embedding size.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from humanx_jax.planner.diffusion import DenoiseFn, Schedule, guided_x0, q_sample


def distill_stages(steps: int, student_steps: int) -> tuple[int, ...]:
    """Student step counts of the halving stages, e.g. (4, 2, 1) for steps=8, student_steps=1.

    ``steps / student_steps`` must be a power of two greater than one."""
    ratio = steps // max(student_steps, 1)
    if student_steps < 1 or steps % student_steps or ratio < 2 or ratio & (ratio - 1):
        raise ValueError(f"distillation halves the step count: diffusion.steps={steps} over "
                         f"diffusion.student_steps={student_steps} must be a power of two >= 2")
    out, n = [], steps // 2
    while n >= student_steps:
        out.append(n)
        n //= 2
    return tuple(out)


def alpha_bar(sched: Schedule, t):
    """Cumulative alpha at level t: (B,) int, -1 meaning the clean window (1.0). -> (B,)."""
    return jnp.where(t >= 0, sched.alphas_cumprod[jnp.maximum(t, 0)], 1.0)


def ddim_step(sched: Schedule, z_t, x0, t, s):
    """Deterministic DDIM update from level t to level s < t (s = -1: the clean window x0).

    z_t, x0: (B, k, D); t, s: (B,) int. -> z_s (B, k, D)."""
    a_t = alpha_bar(sched, t)[:, None, None]
    a_s = alpha_bar(sched, s)[:, None, None]
    eps = (z_t - jnp.sqrt(a_t) * x0) / jnp.sqrt(1.0 - a_t)
    return jnp.sqrt(a_s) * x0 + jnp.sqrt(1.0 - a_s) * eps


def sample_ddim(apply: DenoiseFn, params, sched: Schedule, history, text, has_text, rng,
                future: int, n_steps: int, unroll: bool = False, refine=None):
    """``n_steps`` deterministic steps from pure noise to a clean window, one ``apply`` each.

    apply(params, z_t (B, k, D), history, t (B,), text, text_mask (B,)) -> x0 (B, k, D);
    history: (B, h, D) normalised; text: (B, E); has_text: (B,) passed as the text mask.
    Level of step i: T-1 - i*T/n_steps (T = the schedule's length, divisible by ``n_steps``).
    refine: optional ``(x0, j) -> x0`` applied to each prediction, j the number of calls after
    this one (0: the last; as ``diffusion.sample``'s t, so "the last n levels" means the last n
    calls here).
    Returns (B, future, D). Pure; ``future``, ``n_steps`` and ``unroll`` static.
    """
    b, _, d = history.shape
    steps = sched.betas.shape[0]
    if steps % n_steps:
        raise ValueError(f"{n_steps} sampling steps do not divide the {steps}-step schedule")
    stride = steps // n_steps
    _, k0 = jax.random.split(rng)   # the first noise diffusion.sample draws for this key
    z = jax.random.normal(k0, (b, future, d), jnp.float32)

    def body(i, z):
        t = jnp.full((b,), steps - 1 - i * stride, jnp.int32)
        x0 = apply(params, z, history, t, text, has_text)
        if refine is not None:
            x0 = refine(x0, n_steps - 1 - i)
        return ddim_step(sched, z, x0, t, t - stride)

    return jax.lax.fori_loop(0, n_steps, body, z, unroll=n_steps if unroll else 1)


def teacher_x0(apply: DenoiseFn, params, z_t, history, t, text, has_text, guidance):
    """The teacher's x0: guided (both branches in one 2B batch) when ``guidance`` is a number,
    the plain network (a previous stage's student, guidance already in it) when None.
    Shapes as :func:`humanx_jax.planner.diffusion.guided_x0`."""
    if guidance is None:
        return apply(params, z_t, history, t, text, has_text)
    return guided_x0(apply, params, z_t, history, t, text, has_text, guidance)


def two_step_target(apply: DenoiseFn, teacher, sched: Schedule, z_t, history, t, stride,
                    text, has_text, guidance):
    """The x0 that makes one student DDIM step t -> t-stride land where two teacher steps
    t -> t-stride/2 -> t-stride land (Salimans & Ho, eq. 8, for an x0-predictor).

    z_t: (B, k, D); history: (B, h, D); t: (B,) int; stride: even int (Python or a traced
    int32 scalar). -> (B, k, D)."""
    half = stride // 2
    mid = t - half
    s = t - stride
    z_mid = ddim_step(sched, z_t, teacher_x0(apply, teacher, z_t, history, t, text, has_text,
                                             guidance), t, mid)
    z_s = ddim_step(sched, z_mid, teacher_x0(apply, teacher, z_mid, history, mid, text,
                                             has_text, guidance), mid, s)
    a_t = alpha_bar(sched, t)[:, None, None]
    a_s = alpha_bar(sched, s)[:, None, None]
    r = jnp.sqrt((1.0 - a_s) / (1.0 - a_t))   # 0 when s is the clean window: the target is z_s
    return (z_s - r * z_t) / (jnp.sqrt(a_s) - r * jnp.sqrt(a_t))


def distill_loss(apply: DenoiseFn, student, teacher, sched: Schedule, x0_data, history, text,
                 has_text, rng, student_steps: int, guidance):
    """Progressive-distillation loss of one stage: mean squared error in normalised x0 space
    between the student's one step and the teacher's two, at a level drawn uniformly among the
    student's ``student_steps`` levels, from the real window noised to that level.

    x0_data: (B, k, D) normalised clean windows; history: (B, h, D); text: (B, E); has_text:
    (B,) the text mask (prompt dropout already applied); student_steps: Python int or a traced
    int32 scalar (one compiled loss serves every stage); guidance: the teacher's w (static) or
    None. Returns a scalar; the teacher's target carries no gradient.
    """
    b = x0_data.shape[0]
    steps = sched.betas.shape[0]
    stride = steps // student_steps
    kj, kn = jax.random.split(rng)
    t = steps - 1 - stride * jax.random.randint(kj, (b,), 0, student_steps)
    z_t = q_sample(sched, x0_data, t, jax.random.normal(kn, x0_data.shape))
    target = jax.lax.stop_gradient(two_step_target(apply, teacher, sched, z_t, history, t, stride,
                                                   text, has_text, guidance))
    pred = apply(student, z_t, history, t, text, has_text)
    return jnp.mean(jnp.square(pred - target))


def folded_guidance(cfg_guidance: float, guidance) -> None:
    """Refuse a guidance weight other than the one distilled into the student (None: fine)."""
    if guidance is not None and float(guidance) != float(cfg_guidance):
        raise ValueError(f"this planner's sampler is distilled with guidance w={cfg_guidance} "
                         f"folded in; it cannot sample with w={guidance} (distil another)")

"""Online reaction sampling (paper Algorithm 1).

:class:`OnlinePlanner` keeps the interaction history (the real actor and the generated reactor)
and, every window, canonicalises the last h frames, samples the next k frames of both people with
guidance and recovers them to world coordinates. The text prompt may change at any window.

Warm-up (paper, Implementation Details): until h frames of the actor have arrived, the reactor is
the "masked prefix" — a default standing pose facing the actor — which is also what a tracker
follows during that time; the first plan starts from that history.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax.planner.model import Planner
from humanx_jax.skeleton import warmup_distance, warmup_pose  # noqa: F401 (re-exported)


class OnlinePlanner:
    """Stateful wrapper around the pure, jit-compiled :meth:`Planner.sample_window`.

    ``planner, params, stats`` come from ``train.planner.load_planner``; ``embed`` maps a prompt
    (or None) to a text embedding (e.g. ``TextEncoder.embed``).
    """

    def __init__(self, planner: Planner, params, stats, embed, seed: int = 0,
                 reactor_scale: float = 1.0):
        self.planner, self.params, self.stats, self.embed = planner, params, stats, embed
        self.seed = seed
        self.reactor_scale = reactor_scale
        self.h, self.k = planner.h, planner.k
        self._fn = jax.jit(planner.sample_window)
        self.reset()

    def reset(self):
        self.actor: list[np.ndarray] = []     # real actor frames received
        self.reactor: list[np.ndarray] = []   # reactor frames emitted (plan or warm-up pose)
        self.window = 0

    @property
    def warmup_distance(self) -> float:
        """Where the reactor waits (m in front of the actor): the checkpoint's value."""
        return warmup_distance(self.planner.cfg)

    def warmup_pose(self, actor_frame) -> np.ndarray:
        """Default standing reactor pose facing ``actor_frame`` (22, 3)."""
        return np.asarray(warmup_pose(actor_frame, self.reactor_scale, self.warmup_distance))

    def plan(self, prompt: str | None = None) -> dict:
        """Sample the next k frames from the current history.

        Returns dict(reactor (k, 22, 3), actor (k, 22, 3) the predicted actor,
        reactor_rot (k, 22, 4)) as NumPy arrays.
        """
        if len(self.actor) < self.h:
            raise RuntimeError(f"need {self.h} actor frames before planning, "
                               f"have {len(self.actor)}")
        a = np.stack(self.actor[-self.h:])[None]
        r = np.stack(self.reactor[-self.h:])[None]
        emb = self.embed(prompt)
        has = np.array([1.0 if prompt else 0.0], np.float32)
        rng = jax.random.fold_in(jax.random.PRNGKey(self.seed), self.window)
        out = self._fn(self.params, self.stats, jnp.asarray(r), jnp.asarray(a),
                       jnp.asarray(emb)[None], jnp.asarray(has), rng)
        self.window += 1
        return {k: np.asarray(v[0]) for k, v in out.items() if k != "z"}

    def react(self, actor, prompts=None, progress: bool = False) -> dict:
        """Run Algorithm 1 over a whole actor sequence (causally: each plan sees only the past).

        actor: (T, 22, 3) world joints at 30 fps. prompts: None, one prompt, or a function
        ``window_index -> prompt`` (a prompt may change at any window).
        Returns dict(reactor (T, 22, 3), predicted_actor (T, 22, 3) (real actor during warm-up),
        reactor_rot (T, 22, 4) (identity during warm-up), plan_starts list of frame indices).
        """
        from tqdm.auto import tqdm

        actor = np.asarray(actor, np.float32)
        T = actor.shape[0]
        if T < self.h + 1:
            raise ValueError(f"actor has {T} frames; the planner needs at least {self.h + 1}")
        if not np.isfinite(actor).all():
            raise ValueError("actor motion contains NaN or infinite values")
        prompt_fn = prompts if callable(prompts) else (lambda i: prompts)  # noqa: E731
        self.reset()
        wait = self.warmup_pose(actor[0])
        self.actor = list(actor[: self.h])
        self.reactor = [wait] * self.h
        pred_actor = list(actor[: self.h])
        rots = [np.tile(np.array([1.0, 0, 0, 0], np.float32), (22, 1))] * self.h
        starts = []
        n_windows = -(-(T - self.h) // self.k)
        for i in tqdm(range(n_windows), disable=not progress, desc="planning", unit="window"):
            n = self.h + i * self.k
            starts.append(n)
            out = self.plan(prompt_fn(i))
            take = min(self.k, T - n)
            self.reactor.extend(out["reactor"][:take])
            rots.extend(out["reactor_rot"][:take])
            pred_actor.extend(out["actor"][:take])
            self.actor.extend(actor[n:n + take])
        return {"reactor": np.stack(self.reactor[:T]), "predicted_actor": np.stack(pred_actor[:T]),
                "reactor_rot": np.stack(rots[:T]), "plan_starts": starts}

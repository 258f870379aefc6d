"""The live loop is the interaction step: the same actor and the same plans (the planner run at the
batch step's frames) through ``LiveLoop`` (``replan_jit`` + ``track_frame_jit``, frame by frame)
and through ``InteractionSystem.rollout`` (both halves inside one ``lax.scan``) give the same
reactor, kinematic and with the tracker + MJX. Planner: a tiny real one with perturbed weights
(the plans move); tracker: a real random Brax policy (small, not zero), real MJX."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from humanx_jax.live.loop import LiveLoop, LoopConfig
from humanx_jax.live.physics import LiveTracker
from humanx_jax.live.sources import ActorSample
from humanx_jax.planner.online import OnlinePlanner
from tests.physics_utils import OPT0, standing_pair, tiny_planner, tracker_params
from tests.planner_utils import fk_motion

EVERY = 3


class ListSource:
    """Actor source that hands out frame i at the i-th ``latest`` call."""

    def __init__(self, joints):
        self.joints, self.i = np.asarray(joints, np.float32), 0

    def latest(self, now):
        s = ActorSample(self.joints[self.i], arrival=now, seq=self.i, t=self.i / 30.0)
        self.i += 1
        return s


def _live(online, actor, tracker=None):
    """The live loop ticked by hand, planning synchronously when a plan is due."""
    live = LiveLoop(online, ListSource(actor), tracker=tracker,
                    config=LoopConfig(replan_every=EVERY), compiler_options=OPT0)
    frames, planned = [], []
    for t in range(len(actor)):
        if live.plan_due():
            assert live.plan_once()
            planned.append(t)
        frames.append(live.tick(1000.0 + t / 30.0))
    return live, np.stack([f["reactor"] for f in frames]), planned


def _batch(live, actor):
    key = jax.random.PRNGKey(0)       # the live loop's key (online.seed 0)
    out = live.system.rollout_jit(live.params, jnp.asarray(actor)[None],
                                  jnp.zeros((1, live.system.text_dim)), jnp.zeros(1),
                                  key[None])
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[0], out)


@pytest.fixture(scope="module")
def online():
    planner, params, stats = tiny_planner(history=4, future=8, perturb=0.02)
    zero = np.zeros(planner.cfg.denoiser.text_dim, np.float32)
    return OnlinePlanner(planner, params, stats, lambda prompt: zero, seed=0)


def test_live_kinematic_reactor_is_the_batch_reactor(online):
    actor = fk_motion(24, 3, offset=(1.0, 0.2), yaw0=np.pi)
    live, reactor, planned = _live(online, actor)
    want = _batch(live, actor)
    assert planned == np.nonzero(want["replanned"])[0].tolist() == [4, 7, 10, 13, 16, 19, 22]
    assert np.abs(want["plan"][5:] - want["plan"][4]).max() > 0.01     # the plans move
    np.testing.assert_allclose(reactor, want["reactor"], atol=1e-5)
    assert live.counts["plans"] == len(planned) and live.counts["stepper_nan"] == 0


def test_live_physics_reactor_is_the_batch_reactor(online):
    # a small random policy: a full-scale one throws the body about, and its contacts then grow
    # the rounding differences of the scanned and the per-frame programs (~1e-7) past 1e-5 m
    # within a few frames (measured: 9 cm one frame after a reset). The reset pose stands
    # 0.5 mm into the floor (interaction.PLACE_LIFT) so that rounding cannot decide whether a
    # sole touches it (at z = 0 exactly it did: 5 cm apart after a reset on an AMD EPYC); what
    # remains is rounding growth, 1e-6-1.2e-5 m over 16 frames.
    nets, tp = tracker_params(hidden=(32, 32), seed=1, output_scale=0.1)
    from humanx_jax.interaction import TrackerPhysics

    tracker = LiveTracker(TrackerPhysics(nets), tp, compiler_options=OPT0)
    _, actor, _ = standing_pair(16)
    actor = actor + np.asarray(fk_motion(16, 4) - fk_motion(16, 4)[:1], np.float32) * 0.3
    live, reactor, planned = _live(online, actor, tracker)
    want = _batch(live, actor)
    assert planned == np.nonzero(want["replanned"])[0].tolist()
    assert np.abs(want["reactor"] - want["plan"]).max() > 1e-3        # simulated, not the plan
    assert want["reset"].sum() >= 2                                    # resets are followed too
    np.testing.assert_allclose(reactor, want["reactor"], atol=1e-4)
    assert live.counts["physics_resets"] == int(want["reset"].sum())
    assert live.stats()["stepper"] == "physics"

"""The real-time loop: reactor frames at 30 Hz, the planner in its own thread, both halves of the
one interaction step (:mod:`humanx_jax.interaction`).

Two threads (plus the server's asyncio thread that feeds the actor source):

* the **frame loop** (:meth:`LiveLoop.tick`, 30 Hz on absolute deadlines): takes the newest actor
  frame from the source and calls the jit-compiled
  :meth:`InteractionSystem.track_frame <humanx_jax.interaction.InteractionSystem.track_frame>`
  with the current plan -- the same frame function that ``humanx react --physics`` and
  ``humanx eval`` run inside their ``lax.scan`` (:meth:`InteractionSystem.rollout`), with the
  tracker and MJX when a tracker is given (``serve --physics``), else the kinematic plan frame;
  then it emits the frame;
* the **planner thread**: every ``replan_every`` frames (and at once after a prompt change) it
  snapshots the interaction state (the last h frames of both people) and the current plan, runs
  the jit-compiled :meth:`InteractionSystem.replan` and hands the new plan over. The plan's frame
  0 is the frame right after its history, so while it computes the loop keeps following the
  previous plan (the plan horizon k=40 frames is the slack); when it arrives, ``track_frame``
  skips the frames already past (it takes plan frame ``t - plan.start``).

With the planner run at the batch step's frames (``plan_once`` before the tick of frame
h + i * replan_every) the live reactor is the batch rollout's (tests/test_live_interaction.py).
Before h actor frames exist the reactor is the warm-up pose (``skeleton.warmup_pose``).

With a robot (``serve --robot h1``; ``humanx_jax.robot.RobotReactor``) the frame function
also puts the tick's reactor frame on the robot (one warm-started IK step inside the same jit
call: ``InteractionSystem(robot=...)``) and the frame carries it in ``robot`` (PROTOCOL.md);
the reactor is then the kinematic plan (no human tracker).

Nothing in the loop can emit NaN: ``track_frame`` holds the last good reactor and replaces a
non-finite plan by a hold (``plan_nan`` in the statistics), and the loop replaces a non-finite
frame (a fault) by the last good reactor frame (``stepper_nan``).

The actor frames arrive already in the project frame: the source moves each one with its
``calibrator`` (``live.sources.Calibrator``: the floor and up direction, estimated from the stream
or given) before anything else; its estimate is in the statistics (``calibration``).

The two threads each run XLA computations on the CPU. With XLA's default, every kernel of both
splits over one shared intra-op thread pool, so a tick's small frame function waits behind the
planner's large kernels: ``humanx serve`` and ``humanx bench serve`` call
:func:`single_threaded_kernels` first, so that each computation keeps to its own thread (one
core each on a 2-core laptop; benchmarks/NOTES.md, issue 26: frame p99 40 -> 16 ms).
"""

from __future__ import annotations

import functools
import json
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from humanx_jax import skeleton as S
from humanx_jax.config import DEFAULT_REPLAN_EVERY
from humanx_jax.interaction import InteractionSystem
from humanx_jax.live.sources import ActorSample

KERNEL_THREAD_FLAG = "--xla_cpu_multi_thread_eigen=false"


def single_threaded_kernels() -> bool:
    """Add :data:`KERNEL_THREAD_FLAG` to ``XLA_FLAGS`` before JAX starts its CPU backend (module
    docstring); a setting of ``xla_cpu_multi_thread_eigen`` already in ``XLA_FLAGS`` is kept.
    -> whether the kernels are single-threaded: the flag is in ``XLA_FLAGS`` (False when the
    user chose otherwise or a backend had started before this call)."""
    import os

    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    if KERNEL_THREAD_FLAG in flags:
        return True
    if "xla_cpu_multi_thread_eigen" in flags or xla_bridge.backends_are_initialized():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {KERNEL_THREAD_FLAG}".strip()
    return True


@dataclass
class LoopConfig:
    fps: float = S.FPS
    replan_every: int = DEFAULT_REPLAN_EVERY   # frames between plan starts (0.33 s; paper: 2 s)
    stale_after: float = 0.5     # s without a new actor frame -> "actor_stale" in the stats
    max_catchup: float = 0.5     # s behind schedule -> resynchronise the clock (frames dropped)
    stats_window: int = 300      # frames in the rolling percentiles


def standing_at(xy, yaw: float) -> np.ndarray:
    """``skeleton.standing_pose(xy, yaw)``. -> (22, 3) float32."""
    return S.standing_pose(xy, yaw)


def warmup_pose(actor: np.ndarray, distance: float = S.WARMUP_DISTANCE) -> np.ndarray:
    """``skeleton.warmup_pose`` of ``actor`` (22, 3) as NumPy (22, 3) float32."""
    return np.asarray(S.warmup_pose(actor, 1.0, distance), np.float32)


@functools.lru_cache(maxsize=16)
def _system(planner, physics, replan_every: int, scale: float, options: tuple, robot=None):
    """One InteractionSystem (and so one set of compiled functions) per planner, tracker,
    replan interval and robot: loops built again on the same pieces (a test's fresh server)
    reuse it."""
    return InteractionSystem(planner, physics, replan_every=int(replan_every),
                             use_physics=physics is not None,
                             scale=None if physics is not None else scale,
                             compiler_options=dict(options) or None, robot=robot)


_FRAME_OUT = ("reactor", "plan_age", "plan_exhausted", "reset")
_ROBOT_OUT = ("robot_qpos", "robot_keypoints", "robot_actor", "robot_error", "robot_bad",
              "robot_scene_factor")


@dataclass
class _PlanInfo:
    arrival: float           # arrival time of the newest actor frame in the plan's history
    made: float              # perf_counter when it was handed over
    first_emitted: bool = False


def _pct(values, q) -> float | None:
    return float(np.percentile(np.asarray(values), q)) if len(values) else None


class LiveLoop:
    """The live interaction loop. ``online`` is an ``OnlinePlanner`` (planner, parameters,
    statistics, prompt embedder, seed); ``source`` an actor source (``latest(now) -> ActorSample
    | None``); ``tracker``: a ``live.physics.LiveTracker`` (the tracker + MJX; None: the
    kinematic plan is the reactor); ``on_frame(frame: dict, text: str)`` is called from the loop
    thread for every frame (``text`` is the frame as JSON); compiler_options: for ``jax.jit`` of
    the loop's functions (default: the tracker's); ``robot``: a ``humanx_jax.robot.RobotReactor``
    to put each reactor frame on (None: the human reactor only; not with a tracker)."""

    def __init__(self, online, source, tracker=None, prompt: str | None = None,
                 config: LoopConfig | None = None,
                 on_frame: Callable[[dict, str], None] | None = None,
                 compiler_options: dict | None = None, robot=None):
        if robot is not None and tracker is not None:
            raise ValueError(f"the {robot.name} robot follows the kinematic plan: no human "
                             "tracker with a robot")
        self.online, self.source = online, source
        self.tracker = tracker
        self.robot = robot
        self.cfg = config or LoopConfig()
        self.on_frame = on_frame
        self.h, self.k = online.h, online.k
        self.warmup_distance = online.warmup_distance   # the planner checkpoint's
        options = compiler_options or getattr(tracker, "compiler_options", None) or {}
        options = tuple(sorted(options.items()))
        self.system = _system(online.planner, None if tracker is None else tracker.physics,
                              self.cfg.replan_every, float(online.reactor_scale), options,
                              robot)
        self.params = self.system.params(online.params, online.stats,
                                         None if tracker is None else tracker.params)
        self.stepper_name = "kinematic" if tracker is None else "physics"
        self._track = self.system.track_frame_jit      # the 30 Hz frame function
        self._replan = self.system.replan_jit          # the planner thread's
        self._key = jax.random.PRNGKey(int(getattr(online, "seed", 0)))
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.prompt = prompt
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self):
        with self._lock:
            self.state = None          # InteractionState (None: no actor frame yet)
            self._t = 0                # its frame counter state.t, mirrored on the host
            self.plan = None           # the Plan the next frame follows
            self.n = 0                 # output frame number
            self.next_plan_at = 0      # interaction frame (state.t) of the next plan
            self._info: _PlanInfo | None = None
            self._arrival: float | None = None
            self._plan_age: int | None = None
            self.last_reactor = warmup_pose(standing_at((0.0, 0.0), 0.0), self.warmup_distance)
            self.last_seq = -1
            self._since: float | None = None   # samples older than this are ignored (restart)
            self.generation = getattr(self, "generation", 0) + 1
            w = self.cfg.stats_window
            self._work, self._interval = deque(maxlen=w), deque(maxlen=w)
            self._latency, self._plan_latency = deque(maxlen=w), deque(maxlen=64)
            self._plan_ms = deque(maxlen=64)
            self._last_emit: float | None = None
            self._last_sample: ActorSample | None = None
            self.counts = {"frames": 0, "late": 0, "dropped": 0, "plans": 0, "plan_exhausted": 0,
                           "plan_nan": 0, "stepper_nan": 0, "actor_repeats": 0, "plan_errors": 0,
                           "physics_resets": 0}
            if self.robot is not None:
                self.counts["robot_nan"] = 0
            self.last_robot: dict | None = None   # the last frame's robot object
            self.last_error: str | None = None

    def restart(self, since: float | None = None):
        """Start a new interaction (a new actor took over the stream): forget both people's
        histories, the plans and the warm-up pose, so the next actor frame starts a fresh
        warm-up in front of that actor; frame numbers, counters and statistics carry on.
        A plan still being computed for the old interaction is discarded (``generation``).

        ``since`` (a ``time.perf_counter()`` arrival time): actor samples that arrived before
        it belong to the old interaction and are not used, not even by a frame that read the
        source just before this call, so the old client's last frame cannot start the new
        warm-up; until a newer sample comes, frames carry no actor."""
        with self._lock:
            self.state = self.plan = self._info = None
            self._plan_age, self._t = None, 0
            self.next_plan_at = 0
            self.generation += 1
            self._since = since
            self.counts["restarts"] = self.counts.get("restarts", 0) + 1

    def set_prompt(self, text: str | None):
        """Change the text prompt; the next plan starts at once with it."""
        with self._lock:
            self.prompt = text or None
            self.next_plan_at = 0
        self._wake.set()

    def _text(self, prompt):
        emb = jnp.asarray(self.online.embed(prompt), jnp.float32)
        return emb, jnp.float32(1.0 if prompt else 0.0)

    # ---------------------------------------------------------------- planner
    def warm_up(self):
        """Compile the frame function and the planner (and embed the prompt) before serving:
        throw-away frames and one throw-away plan."""
        a = jnp.asarray(standing_at((0.0, 0.0), 0.0))
        st = self.system.init_jit(a, self._key)
        st, _ = self._track(self.params, st, st.plan, a)
        plan = self._replan(self.params, st, *self._text(self.prompt))
        st, out = self._track(self.params, st, plan, a)
        jax.block_until_ready(out)
        if self.prompt:
            self._text(None)

    def plan_due(self) -> bool:
        """Whether the next frame should follow a new plan (h frames seen, replan time)."""
        with self._lock:
            return (self.state is not None and self._t >= self.h
                    and self._t >= self.next_plan_at)

    def plan_once(self) -> bool:
        """Run one plan now if the history allows. -> whether a plan was handed over."""
        with self._lock:
            if self.state is None or self._t < self.h:
                return False
            snap = self.state.replace(plan=self.plan)   # the plan it replaces: hold, counter
            arrival, prompt, gen = self._arrival, self.prompt, self.generation
            self.next_plan_at = self._t + self.cfg.replan_every
        t0 = time.perf_counter()
        try:
            plan = jax.block_until_ready(self._replan(self.params, snap, *self._text(prompt)))
        except Exception as e:  # a planner fault must not kill the live loop
            with self._lock:
                self.counts["plan_errors"] += 1
                self.last_error = f"planner: {type(e).__name__}: {e}"
            return False
        ms = 1000 * (time.perf_counter() - t0)
        with self._lock:
            if gen != self.generation:
                return False
            if int(plan.bad) > int(snap.plan.bad):   # non-finite: replaced by a hold
                self.counts["plan_nan"] += 1
            self.plan = plan
            self._info = _PlanInfo(arrival, time.perf_counter())
            self.counts["plans"] += 1
            self._plan_ms.append(ms)
        return True

    def _planner_thread(self):
        while not self._stop.is_set():
            self._wake.wait(0.05)
            self._wake.clear()
            if self.plan_due() and not self._stop.is_set():
                self.plan_once()

    # ---------------------------------------------------------------- frame loop
    def _step(self, actor: np.ndarray) -> tuple[np.ndarray, int | None]:
        """One interaction frame through the compiled frame function (lock held).
        -> (reactor (22, 3), plan frame index or None in warm-up)."""
        a = jnp.asarray(actor, jnp.float32)
        if self.state is None:
            self.state = self.system.init_jit(a, self._key)
            self.plan, self._t = self.state.plan, 0
        try:
            state, out = self._track(self.params, self.state, self.plan, a)
            keys = _FRAME_OUT + (() if self.robot is None else _ROBOT_OUT)
            out = jax.device_get({k: out[k] for k in keys})   # what the loop reads
        except Exception as e:
            self.last_error = f"frame: {type(e).__name__}: {e}"
            return np.full((22, 3), np.nan, np.float32), None
        self.state, self._t = state, self._t + 1
        age = int(out["plan_age"])
        self._plan_age = None if age < 0 else age
        if bool(out["plan_exhausted"]):
            self.counts["plan_exhausted"] += 1
        if bool(out["reset"]):
            self.counts["physics_resets"] += 1
        if self.robot is not None:
            self._robot_frame(out)
        return np.asarray(out["reactor"], np.float32), None if age < 0 else min(age, self.k - 1)

    def _robot_frame(self, out: dict) -> None:
        """The frame function's robot outputs (host arrays) -> ``last_robot``, the frame's
        ``robot`` object (lock held): qpos (26,), keypoints (K, 3), actor (22, 3) in the
        robot's scene, error m, scene_factor."""
        if bool(out["robot_bad"]):
            self.counts["robot_nan"] += 1
        self.last_robot = {"qpos": np.asarray(out["robot_qpos"], np.float32),
                           "keypoints": np.asarray(out["robot_keypoints"], np.float32),
                           "actor": np.asarray(out["robot_actor"], np.float32),
                           "error": float(out["robot_error"]),
                           "scene_factor": float(out["robot_scene_factor"])}

    def tick(self, now: float | None = None) -> dict:
        """One frame: read the actor, step the reactor, record, emit. -> the frame dict."""
        t_work = time.perf_counter()
        now = t_work if now is None else now
        sample: ActorSample | None = self.source.latest(now)
        with self._lock:
            if sample is not None and self._since is not None and sample.arrival < self._since:
                sample = None                  # the previous interaction's (see restart)
            n = self.n
            if sample is None:
                actor, reactor, plan_i = None, self.last_reactor, None
            else:
                actor = sample.joints
                reactor, plan_i = self._step(actor)
                if reactor.shape != (22, 3) or not np.isfinite(reactor).all():
                    self.counts["stepper_nan"] += 1
                    reactor = self.last_reactor
                self._arrival = sample.arrival
                self.last_reactor = reactor
                self.n = n + 1
            emit = time.perf_counter()
            new_actor = sample is not None and sample.seq != self.last_seq
            latency = None
            if sample is not None:
                if new_actor:
                    latency = 1000 * (emit - sample.arrival)
                    self._latency.append(latency)
                    self.last_seq = sample.seq
                else:
                    self.counts["actor_repeats"] += 1
            p = self._info
            if p is not None and not p.first_emitted and p.arrival is not None:
                p.first_emitted = True
                self._plan_latency.append(1000 * (emit - p.arrival))
            if self._last_emit is not None:
                self._interval.append(1000 * (emit - self._last_emit))
            self._last_emit = emit
            self.counts["frames"] += 1
            self._last_sample = sample
            stats = self._stats_locked(now, sample)
            stats["latency_ms"] = latency
            stats["frame_ms_prev"] = self._work[-1] if self._work else None
            prompt = self.prompt
            robot = self.last_robot
        frame = {"type": "frame", "n": n, "actor": actor, "reactor": reactor,
                 "actor_t": None if sample is None else sample.t,
                 "plan_frame": plan_i, "prompt": prompt, "stats": stats}
        if self.robot is not None:
            frame["robot"] = robot
        text = frame_json(frame)
        if self.on_frame is not None:
            self.on_frame(frame, text)
        # frame time = the whole tick: source, frame function, bookkeeping, JSON, hand-off
        self._work.append(1000 * (time.perf_counter() - t_work))
        return frame

    def _stats_locked(self, now: float, sample) -> dict:
        age = None if sample is None else now - sample.arrival
        s = {
            "frame_ms_p50": _pct(self._work, 50), "frame_ms_p99": _pct(self._work, 99),
            "interval_ms_p50": _pct(self._interval, 50),
            "interval_ms_p99": _pct(self._interval, 99),
            "latency_ms_p50": _pct(self._latency, 50), "latency_ms_p99": _pct(self._latency, 99),
            "plan_latency_ms_p50": _pct(self._plan_latency, 50),
            "plan_ms_last": self._plan_ms[-1] if self._plan_ms else None,
            "plan_age_frames": self._plan_age,
            "actor_age_ms": None if age is None else 1000 * age,
            "actor_stale": age is None or age > self.cfg.stale_after,
            "stepper": self.stepper_name, **self.counts,
            **({} if self.robot is None else {"robot": self.robot.name}),
            "source": dict(getattr(self.source, "stats", {})),
        }
        cal = getattr(self.source, "calibrator", None)
        if cal is not None:   # the floor / up estimate the actor frames are moved by
            s["calibration"] = cal.snapshot()
        if self.last_error:
            s["last_error"] = self.last_error
        return s

    def stats(self) -> dict:
        with self._lock:
            return self._stats_locked(time.perf_counter(), self._last_sample)

    def _frame_thread(self):
        dt = 1.0 / self.cfg.fps
        t0 = time.perf_counter()
        i = 0
        while not self._stop.is_set():
            deadline = t0 + i * dt
            wait = deadline - time.perf_counter()
            if wait > 0:
                self._stop.wait(wait)
                if self._stop.is_set():
                    break
            late = time.perf_counter() - deadline
            if late > self.cfg.max_catchup:
                skip = int(late / dt)
                with self._lock:
                    self.counts["dropped"] += skip
                i += skip
                continue
            if late > dt:
                with self._lock:
                    self.counts["late"] += 1
            try:
                self.tick()
            except Exception as e:  # keep the loop alive; report it
                with self._lock:
                    self.last_error = f"tick: {type(e).__name__}: {e}"
            i += 1
            if self.plan_due():
                self._wake.set()

    # ---------------------------------------------------------------- lifecycle
    def start(self):
        self._stop.clear()
        self._threads = [threading.Thread(target=self._planner_thread, name="humanx-planner",
                                          daemon=True),
                         threading.Thread(target=self._frame_thread, name="humanx-frames",
                                          daemon=True)]
        for t in self._threads:
            t.start()

    def stop(self, timeout: float = 5.0):
        self._stop.set()
        self._wake.set()
        for t in self._threads:
            t.join(timeout)
        self._threads = []


def _round(x) -> list | None:
    return None if x is None else np.round(np.asarray(x, np.float64), 4).tolist()


def frame_json(frame: dict) -> str:
    """A frame dict (arrays (22, 3); a ``robot`` object of arrays) -> its JSON text
    (coordinates rounded to 0.1 mm)."""
    out = dict(frame)
    out["actor"], out["reactor"] = _round(frame["actor"]), _round(frame["reactor"])
    if frame.get("robot") is not None:   # arrays as lists, numbers rounded (PROTOCOL.md)
        out["robot"] = {k: _round(v) if np.ndim(v) else round(float(v), 5)
                        for k, v in frame["robot"].items()}
    stats = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in frame["stats"].items()}
    out["stats"] = stats
    return json.dumps(out, allow_nan=False)

"""The real-time loop: reactor frames at 30 Hz, the planner in its own thread.

Two threads (plus the server's asyncio thread that feeds the actor source):

* the **frame loop** (:meth:`LiveLoop.tick`, 30 Hz on absolute deadlines): takes the newest actor
  frame from the source, picks the reactor *target* from the current plan (the plan frame for
  this instant, cross-faded over ``blend_frames`` after a plan switch), hands it to the
  **reactor stepper**, appends both people to the history and emits a frame;
* the **planner thread**: every ``replan_every`` frames (and at once after a prompt change) it
  snapshots the last h frames of both people, runs :meth:`OnlinePlanner.plan` (the same
  jit-compiled ``Planner.sample_window`` as the batch path) and hands the new k-frame plan over.
  The plan's frame 0 is the frame right after its history, so while it computes the loop keeps
  playing the previous plan (the plan horizon k=40 frames is the slack); when it arrives, the
  frames already past are skipped.

The reactor stepper is pluggable (:class:`ReactorStepper`): :class:`KinematicStepper` plays the
plan frame by frame; a physics stepper (the MJX tracker's ``interaction_step``, added later) gets
the same ``(target, actor)`` per frame and returns the simulated reactor pose.

Nothing in the loop can emit NaN: a non-finite plan is discarded and a non-finite stepper output
is replaced by the last good reactor frame (both counted in the statistics).

The actor frames arrive already in the project frame: the source moves each one with its
``calibrator`` (``live.sources.Calibrator``: the floor and up direction, estimated from the stream
or given) before anything else; its estimate is in the statistics (``calibration``).
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from humanx_jax.config import DEFAULT_REPLAN_EVERY
from humanx_jax.live.sources import ActorSample
from humanx_jax.skeleton import FPS, WARMUP_DISTANCE, standing_pose


class ReactorStepper(Protocol):
    """Per-frame reactor source. ``reset(reactor)`` with the (22, 3) starting pose;
    ``step(target (22, 3), actor (22, 3)) -> (22, 3)`` the reactor pose of this frame."""
    name: str

    def reset(self, reactor: np.ndarray) -> None: ...

    def step(self, target: np.ndarray, actor: np.ndarray) -> np.ndarray: ...


class KinematicStepper:
    """Plays the current plan frame by frame (the target is the pose)."""
    name = "kinematic"

    def reset(self, reactor: np.ndarray) -> None:
        pass

    def step(self, target: np.ndarray, actor: np.ndarray) -> np.ndarray:
        return target


@dataclass
class LoopConfig:
    fps: float = FPS
    replan_every: int = DEFAULT_REPLAN_EVERY   # frames between plan starts (0.33 s; paper: 2 s)
    blend_frames: int = 6        # cross-fade length after a plan switch
    stale_after: float = 0.5     # s without a new actor frame -> "actor_stale" in the stats
    max_catchup: float = 0.5     # s behind schedule -> resynchronise the clock (frames dropped)
    stats_window: int = 300      # frames in the rolling percentiles


_STAND0 = standing_pose((0.0, 0.0), 0.0).astype(np.float64)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def heading_yaw_np(joints: np.ndarray) -> float:
    """NumPy twin of skeleton.heading_yaw for one frame (22, 3) (no JAX dispatch in the loop)."""
    across = (joints[1] - joints[2]) + (joints[16] - joints[17])
    return float(np.arctan2(-across[0], across[1]))


def standing_at(xy, yaw: float) -> np.ndarray:
    """skeleton.standing_pose(xy, yaw) in NumPy. -> (22, 3) float32."""
    root = np.array([xy[0], xy[1], _STAND0[0, 2]])
    return ((_STAND0 - _STAND0[0]) @ _rot_z(yaw).T + root).astype(np.float32)


def warmup_pose(actor: np.ndarray, distance: float = WARMUP_DISTANCE) -> np.ndarray:
    """The waiting reactor: standing ``distance`` m in front of ``actor`` (22, 3), facing it."""
    yaw = heading_yaw_np(actor)
    xy = actor[0, :2] + float(distance) * np.array([np.cos(yaw), np.sin(yaw)])
    return standing_at(xy, yaw + np.pi)


@dataclass
class Plan:
    n0: int                  # output frame index of the plan's frame 0
    reactor: np.ndarray      # (k, 22, 3)
    actor: np.ndarray        # (k, 22, 3) predicted actor
    arrival: float           # arrival time of the newest actor frame in its history
    made: float              # perf_counter when it was handed over
    first_emitted: bool = False


def _pct(values, q) -> float | None:
    return float(np.percentile(np.asarray(values), q)) if len(values) else None


class LiveLoop:
    """The live interaction loop. ``online`` is an ``OnlinePlanner``; ``source`` an actor source
    (``latest(now) -> ActorSample | None``); ``on_frame(frame: dict, text: str)`` is called from
    the loop thread for every frame (``text`` is the frame as JSON)."""

    def __init__(self, online, source, stepper: ReactorStepper | None = None,
                 prompt: str | None = None, config: LoopConfig | None = None,
                 on_frame: Callable[[dict, str], None] | None = None):
        self.online, self.source = online, source
        self.stepper = stepper or KinematicStepper()
        self.cfg = config or LoopConfig()
        self.on_frame = on_frame
        self.h, self.k = online.h, online.k
        self.warmup_distance = online.warmup_distance   # the planner checkpoint's
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.prompt = prompt
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self):
        with self._lock:
            hist = self.h + 2
            self.actor_hist: deque = deque(maxlen=hist)
            self.reactor_hist: deque = deque(maxlen=hist)
            self.arrival_hist: deque = deque(maxlen=hist)
            self.n = 0
            self.plan: Plan | None = None
            self.prev_plan: Plan | None = None
            self.switch_n = 0
            self.next_plan_at = 0
            self.warm: np.ndarray | None = None
            self.last_reactor = standing_at((self.warmup_distance, 0.0), np.pi)
            self.last_seq = -1
            self.generation = getattr(self, "generation", 0) + 1
            w = self.cfg.stats_window
            self._work, self._interval = deque(maxlen=w), deque(maxlen=w)
            self._latency, self._plan_latency = deque(maxlen=w), deque(maxlen=64)
            self._plan_ms = deque(maxlen=64)
            self._last_emit: float | None = None
            self._last_sample: ActorSample | None = None
            self.counts = {"frames": 0, "late": 0, "dropped": 0, "plans": 0, "plan_exhausted": 0,
                           "plan_nan": 0, "stepper_nan": 0, "actor_repeats": 0, "plan_errors": 0}
            self.last_error: str | None = None

    def restart(self):
        """Start a new interaction (a new actor took over the stream): forget both people's
        histories, the plans and the warm-up pose, so the next actor frame starts a fresh
        warm-up in front of that actor; frame numbers, counters and statistics carry on.
        A plan still being computed for the old interaction is discarded (``generation``)."""
        with self._lock:
            self.actor_hist.clear()
            self.reactor_hist.clear()
            self.arrival_hist.clear()
            self.plan = self.prev_plan = None
            self.switch_n = self.next_plan_at = self.n
            self.warm = None
            self.generation += 1
            self.counts["restarts"] = self.counts.get("restarts", 0) + 1

    def set_prompt(self, text: str | None):
        """Change the text prompt; the next plan starts at once with it."""
        with self._lock:
            self.prompt = text or None
            self.next_plan_at = 0
        self._wake.set()

    # ---------------------------------------------------------------- planner
    def warm_up(self):
        """Compile the planner (and embed the prompt) before serving: one throw-away plan."""
        a = standing_at((0.0, 0.0), 0.0)
        r = warmup_pose(a, self.warmup_distance)
        self.online.reset()
        self.online.actor, self.online.reactor = [a] * self.h, [r] * self.h
        self.online.plan(self.prompt)
        if self.prompt:
            self.online.plan(None)
        self.online.reset()

    def plan_once(self) -> bool:
        """Run one plan now if the history allows. -> whether a plan was handed over."""
        with self._lock:
            if len(self.actor_hist) < self.h:
                return False
            a = list(self.actor_hist)[-self.h:]
            r = list(self.reactor_hist)[-self.h:]
            arrival = self.arrival_hist[-1]
            n0, prompt, gen = self.n, self.prompt, self.generation
            self.next_plan_at = n0 + self.cfg.replan_every
        t0 = time.perf_counter()
        self.online.actor, self.online.reactor = a, r
        try:
            out = self.online.plan(prompt)
        except Exception as e:  # a planner fault must not kill the live loop
            with self._lock:
                self.counts["plan_errors"] += 1
                self.last_error = f"planner: {type(e).__name__}: {e}"
            return False
        ms = 1000 * (time.perf_counter() - t0)
        reactor = np.asarray(out["reactor"], np.float32)
        if not np.isfinite(reactor).all():
            with self._lock:
                self.counts["plan_nan"] += 1
            return False
        actor = np.asarray(out["actor"], np.float32)
        with self._lock:
            if gen != self.generation:
                return False
            self.prev_plan = self.plan
            self.plan = Plan(n0, reactor, actor, arrival, time.perf_counter())
            self.switch_n = self.n
            self.counts["plans"] += 1
            self._plan_ms.append(ms)
        return True

    def _planner_thread(self):
        while not self._stop.is_set():
            self._wake.wait(0.05)
            self._wake.clear()
            with self._lock:
                due = len(self.actor_hist) >= self.h and self.n >= self.next_plan_at
            if due and not self._stop.is_set():
                self.plan_once()

    # ---------------------------------------------------------------- frame loop
    def _target(self, n: int) -> tuple[np.ndarray, int | None]:
        p = self.plan
        if p is None:
            return self.warm, None
        i = n - p.n0
        if i >= self.k:
            self.counts["plan_exhausted"] += 1
        i = min(max(i, 0), self.k - 1)
        target = p.reactor[i]
        b = self.cfg.blend_frames
        since = n - self.switch_n
        if b > 0 and since < b:
            old = (self.warm if self.prev_plan is None else
                   self.prev_plan.reactor[min(max(n - self.prev_plan.n0, 0), self.k - 1)])
            w = (since + 1) / (b + 1)
            target = (1.0 - w) * old + w * target
        return target.astype(np.float32), i

    def tick(self, now: float | None = None) -> dict:
        """One frame: read the actor, step the reactor, record, emit. -> the frame dict."""
        t_work = time.perf_counter()
        now = t_work if now is None else now
        sample: ActorSample | None = self.source.latest(now)
        with self._lock:
            n = self.n
            if sample is None:
                actor, reactor, plan_i = None, self.last_reactor, None
            else:
                actor = sample.joints
                if self.warm is None:
                    self.warm = warmup_pose(actor, self.warmup_distance)
                    self.stepper.reset(self.warm)
                target, plan_i = self._target(n)
                try:
                    reactor = np.asarray(self.stepper.step(target, actor), np.float32)
                except Exception as e:
                    self.last_error = f"stepper: {type(e).__name__}: {e}"
                    reactor = np.full((22, 3), np.nan, np.float32)
                if reactor.shape != (22, 3) or not np.isfinite(reactor).all():
                    self.counts["stepper_nan"] += 1
                    reactor = self.last_reactor
                self.actor_hist.append(actor)
                self.reactor_hist.append(reactor)
                self.arrival_hist.append(sample.arrival)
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
            p = self.plan
            if p is not None and not p.first_emitted:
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
        frame = {"type": "frame", "n": n, "actor": actor, "reactor": reactor,
                 "actor_t": None if sample is None else sample.t,
                 "plan_frame": plan_i, "prompt": prompt, "stats": stats}
        text = frame_json(frame)
        if self.on_frame is not None:
            self.on_frame(frame, text)
        # frame time = the whole tick: source, stepper, bookkeeping, JSON, hand-off to clients
        self._work.append(1000 * (time.perf_counter() - t_work))
        return frame

    def _stats_locked(self, now: float, sample) -> dict:
        p = self.plan
        age = None if sample is None else now - sample.arrival
        s = {
            "frame_ms_p50": _pct(self._work, 50), "frame_ms_p99": _pct(self._work, 99),
            "interval_ms_p50": _pct(self._interval, 50),
            "interval_ms_p99": _pct(self._interval, 99),
            "latency_ms_p50": _pct(self._latency, 50), "latency_ms_p99": _pct(self._latency, 99),
            "plan_latency_ms_p50": _pct(self._plan_latency, 50),
            "plan_ms_last": self._plan_ms[-1] if self._plan_ms else None,
            "plan_age_frames": None if p is None else self.n - p.n0,
            "actor_age_ms": None if age is None else 1000 * age,
            "actor_stale": age is None or age > self.cfg.stale_after,
            "stepper": self.stepper.name, **self.counts,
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
            with self._lock:
                due = self.n >= self.next_plan_at
            if due:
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
    """A frame dict (arrays (22, 3)) -> its JSON text (coordinates rounded to 0.1 mm)."""
    out = dict(frame)
    out["actor"], out["reactor"] = _round(frame["actor"]), _round(frame["reactor"])
    stats = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in frame["stats"].items()}
    out["stats"] = stats
    return json.dumps(out, allow_nan=False)

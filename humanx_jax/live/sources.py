"""Actor sources for the live loop.

A source answers one question per 30 Hz tick: ``latest(now) -> ActorSample | None`` — the newest
actor frame available at wall time ``now`` (``time.perf_counter`` seconds), or None when there
is no actor (nobody connected yet). Three kinds:

* :class:`StreamSource` — frames pushed by WebSocket clients (newest timestamp wins; older or
  duplicated timestamps are dropped and counted; one client owns the stream at a time);
* :class:`FileSource` — a capture (T, 22, 3) replayed at real-time speed, looping;
* :func:`synthetic_source` — a FileSource over a built-in procedural clip (works with nothing
  attached).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from humanx_jax import calibration as C
from humanx_jax.live.protocol import FPS, ActorCompleter, ActorMessage


class Calibrator:
    """The floor and up direction of an actor source (thread-safe holder of a
    ``calibration.StreamState``). ``setting``: "auto" (estimated from the stream), "off" (the
    input is already the project frame) or a manual ``calibration.Calibration``.

    ``apply(joints (22, 3)) -> (22, 3)``: takes the frame into the estimate, then moves it into
    the project frame with the current calibration (NaN rows stay NaN). ``set(setting)`` starts
    over with a new setting ("auto" re-estimates); ``changes`` counts those.
    """

    def __init__(self, setting="auto"):
        self._lock = threading.Lock()
        self.setting = setting
        self.state = C.stream_start(setting)
        self.changes = 0

    def set(self, setting) -> None:
        state = C.stream_start(setting)
        with self._lock:
            self.setting, self.state = setting, state
            self.changes += 1

    def apply(self, joints: np.ndarray) -> np.ndarray:
        if self.state.mode == "off":
            return np.array(joints, np.float32)
        with self._lock:
            self.state = C.stream_observe(self.state, joints)
            cal = C.stream_calibration(self.state)
        return cal.apply(np.asarray(joints, np.float32))

    @property
    def calibration(self) -> C.Calibration:
        with self._lock:
            return C.stream_calibration(self.state)

    def snapshot(self, full: bool = False) -> dict:
        """The current estimate for the statistics: status, up, floor, cue, tilt_deg, level,
        frames (and with ``full`` the rotation and translation); mode, rejected, changes."""
        with self._lock:
            st = self.state
            d = C.stream_calibration(st).as_dict()
        if not full:
            d.pop("rotation")
            d.pop("translation")
        d.update(mode=st.mode, rejected=st.rejected, changes=self.changes)
        return d


@dataclass(frozen=True)
class ActorSample:
    """``joints`` (22, 3) complete and finite; ``arrival`` perf_counter time it was received;
    ``seq`` increases with every new frame (the loop sees repeats of one frame during a gap)."""
    joints: np.ndarray
    arrival: float
    seq: int
    t: float = 0.0


class FileSource:
    """Replays ``joints`` (T, 22, 3) Z-up metres at ``fps``, looping, from the first ``latest``;
    each new frame goes through the :class:`Calibrator` (``calibration``, default "off")."""

    def __init__(self, joints, fps: float = FPS, name: str = "file", text: str | None = None,
                 calibration="off"):
        j = np.asarray(joints, np.float32)
        if j.ndim != 3 or j.shape[1:] != (22, 3) or j.shape[0] < 1:
            raise ValueError(f"{name}: actor joints must be (T, 22, 3), got {j.shape}")
        if not np.isfinite(j).all():
            raise ValueError(f"{name}: actor joints contain NaN or infinite values")
        self.joints, self.fps, self.name, self.text = j, float(fps), name, text
        self.t0: float | None = None
        self.stats = {"received": 0}
        self.calibrator = Calibrator(calibration)
        self._last: tuple[int, np.ndarray] | None = None

    def set_calibration(self, setting) -> None:
        """A new calibration setting ("auto" re-estimates from the frames played next)."""
        self.calibrator.set(setting)
        self._last = None

    def latest(self, now: float) -> ActorSample:
        if self.t0 is None:
            self.t0 = now
        n = int((now - self.t0) * self.fps + 1e-6)
        self.stats["received"] = n + 1
        last = self._last
        if last is None or last[0] != n:   # a new frame: into the estimate, then moved
            last = self._last = (n, self.calibrator.apply(self.joints[n % len(self.joints)]))
        return ActorSample(last[1], self.t0 + n / self.fps, n, n / self.fps)

    def describe(self) -> str:
        return f"{self.name} ({len(self.joints)} frames at {self.fps:g} fps, looping)"


def synthetic_source(kind: str = "handshake", seed: int = 7, calibration="auto") -> FileSource:
    """The built-in example: the actor of a procedural two-person clip, looping."""
    from humanx_jax.data import synth

    clip = synth.generate_clip(kind, seed)
    return FileSource(clip.actor.joints, FPS, name=f"synthetic:{kind}:{seed}",
                      text=clip.text[0] if clip.text else None, calibration=calibration)


def file_source(path, fps: float | None = None, calibration="auto") -> FileSource:
    """A capture file (any format ``data.loaders.load_actor`` reads), replayed at 30 fps."""
    from humanx_jax.data.loaders import load_actor

    m = load_actor(path, fps=fps)
    return FileSource(m.joints, FPS, name=str(path), text=m.text[0] if m.text else None,
                      calibration=calibration)


@dataclass
class StreamSource:
    """Actor frames pushed by clients (thread-safe; pushed from the server's asyncio thread).

    Only the newest frame is kept (the loop is real-time: a burst of old frames is not replayed;
    the superseded ones are counted). Frames whose timestamp is not newer than the last accepted
    one are dropped as out-of-order / duplicates. One client (the ``owner``) feeds the stream; it
    is released when that client disconnects, and the next client starts a fresh timeline (and,
    with ``calibration`` "auto", a fresh floor estimate). Every accepted frame goes through the
    :class:`Calibrator` (into the project frame) before the missing joints are completed;
    ``calibration`` is "off" by default here, "auto" in ``humanx serve``.
    """
    stats: dict = field(default_factory=lambda: {
        "received": 0, "accepted": 0, "out_of_order": 0, "duplicates": 0, "superseded": 0,
        "incomplete": 0, "unusable": 0})
    calibration: object = "off"   # "auto" | "off" | a calibration.Calibration

    def __post_init__(self):
        self._lock = threading.Lock()
        self._sample: ActorSample | None = None
        self._consumed = True
        self._last_t: float | None = None
        self._seq = 0
        self.owner = None
        self.completer = ActorCompleter()
        self.text = None
        self.calibrator = Calibrator(self.calibration)

    def set_calibration(self, setting) -> None:
        """A new calibration setting; the completer forgets joints seen in the old frame."""
        with self._lock:
            self.calibrator.set(setting)
            self.completer.reset()

    def claim(self, client) -> bool:
        """Let ``client`` own the stream if nobody does. -> whether it owns it now."""
        with self._lock:
            if self.owner is None:
                self.owner = client
                self._last_t = None
                self.completer.reset()
                if self.calibrator.state.mode == "auto" and self.calibrator.state.seen:
                    self.calibrator.set("auto")   # a new actor, maybe a new camera
            return self.owner is client

    def release(self, client):
        with self._lock:
            if self.owner is client:
                self.owner = None
                self._last_t = None

    def push(self, msg: ActorMessage, arrival: float) -> str:
        """Offer a frame. -> "ok", "out_of_order", "duplicate" or "unusable"."""
        with self._lock:
            self.stats["received"] += 1
            if self._last_t is not None and msg.t <= self._last_t:
                key = "duplicates" if msg.t == self._last_t else "out_of_order"
                self.stats[key] += 1
                return key[:-1] if key == "duplicates" else key
            if (msg.confidence <= 0).any():
                self.stats["incomplete"] += 1
            joints = self.completer.complete(self.calibrator.apply(msg.joints), msg.confidence)
            if joints is None:
                self.stats["unusable"] += 1
                return "unusable"
            self._last_t = msg.t
            if not self._consumed:
                self.stats["superseded"] += 1
            self._seq += 1
            self._sample = ActorSample(joints, arrival, self._seq, msg.t)
            self._consumed = False
            self.stats["accepted"] += 1
            return "ok"

    def latest(self, now: float) -> ActorSample | None:
        with self._lock:
            self._consumed = True
            return self._sample

    def describe(self) -> str:
        return "WebSocket actor stream"

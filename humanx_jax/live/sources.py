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

from humanx_jax.live.protocol import FPS, ActorCompleter, ActorMessage


@dataclass(frozen=True)
class ActorSample:
    """``joints`` (22, 3) complete and finite; ``arrival`` perf_counter time it was received;
    ``seq`` increases with every new frame (the loop sees repeats of one frame during a gap)."""
    joints: np.ndarray
    arrival: float
    seq: int
    t: float = 0.0


class FileSource:
    """Replays ``joints`` (T, 22, 3) Z-up metres at ``fps``, looping, from the first ``latest``."""

    def __init__(self, joints, fps: float = FPS, name: str = "file", text: str | None = None):
        j = np.asarray(joints, np.float32)
        if j.ndim != 3 or j.shape[1:] != (22, 3) or j.shape[0] < 1:
            raise ValueError(f"{name}: actor joints must be (T, 22, 3), got {j.shape}")
        if not np.isfinite(j).all():
            raise ValueError(f"{name}: actor joints contain NaN or infinite values")
        self.joints, self.fps, self.name, self.text = j, float(fps), name, text
        self.t0: float | None = None
        self.stats = {"received": 0}

    def latest(self, now: float) -> ActorSample:
        if self.t0 is None:
            self.t0 = now
        n = int((now - self.t0) * self.fps + 1e-6)
        self.stats["received"] = n + 1
        return ActorSample(self.joints[n % len(self.joints)], self.t0 + n / self.fps, n,
                           n / self.fps)

    def describe(self) -> str:
        return f"{self.name} ({len(self.joints)} frames at {self.fps:g} fps, looping)"


def synthetic_source(kind: str = "handshake", seed: int = 7) -> FileSource:
    """The built-in example: the actor of a procedural two-person clip, looping."""
    from humanx_jax.data import synth

    clip = synth.generate_clip(kind, seed)
    return FileSource(clip.actor.joints, FPS, name=f"synthetic:{kind}:{seed}",
                      text=clip.text[0] if clip.text else None)


def file_source(path, fps: float | None = None) -> FileSource:
    """A capture file (any format ``data.loaders.load_actor`` reads), replayed at 30 fps."""
    from humanx_jax.data.loaders import load_actor

    m = load_actor(path, fps=fps)
    return FileSource(m.joints, FPS, name=str(path), text=m.text[0] if m.text else None)


@dataclass
class StreamSource:
    """Actor frames pushed by clients (thread-safe; pushed from the server's asyncio thread).

    Only the newest frame is kept (the loop is real-time: a burst of old frames is not replayed;
    the superseded ones are counted). Frames whose timestamp is not newer than the last accepted
    one are dropped as out-of-order / duplicates. One client (the ``owner``) feeds the stream; it
    is released when that client disconnects, and the next client starts a fresh timeline.
    """
    stats: dict = field(default_factory=lambda: {
        "received": 0, "accepted": 0, "out_of_order": 0, "duplicates": 0, "superseded": 0,
        "incomplete": 0, "unusable": 0})

    def __post_init__(self):
        self._lock = threading.Lock()
        self._sample: ActorSample | None = None
        self._consumed = True
        self._last_t: float | None = None
        self._seq = 0
        self.owner = None
        self.completer = ActorCompleter()
        self.text = None

    def claim(self, client) -> bool:
        """Let ``client`` own the stream if nobody does. -> whether it owns it now."""
        with self._lock:
            if self.owner is None:
                self.owner = client
                self._last_t = None
                self.completer.reset()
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
            joints = self.completer.complete(msg.joints, msg.confidence)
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

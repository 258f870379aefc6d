"""``humanx serve``: the WebSocket actor stream + browser viewer on one port.

* ``ws://HOST:PORT/`` (any path, WebSocket upgrade): the protocol of PROTOCOL.md;
* ``http://HOST:PORT/``: the viewer page (static/index.html); ``/stats``: loop statistics (JSON).

The asyncio server runs in the calling thread (or, for tests and the benchmark, in a thread of
its own via :func:`start_in_thread`); the frame loop and the planner run in their own threads
(``loop.LiveLoop``). Frames go to each client through a bounded queue: a slow client loses its
oldest frames (counted), it never slows the loop or the other clients.
"""

from __future__ import annotations

import asyncio
import json
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from websockets.asyncio.server import serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Response

from humanx_jax.live.loop import LiveLoop
from humanx_jax.live.protocol import (HARD_MAX_MESSAGE_BYTES, ProtocolError, decode,
                                      error_message, hello_message, parse_actor,
                                      parse_calibrate, parse_prompt)
from humanx_jax.live.sources import StreamSource

STATIC = Path(__file__).resolve().parent / "static"
CLIENT_QUEUE = 60   # frames buffered per client (2 s)
MAX_CLIENTS = 16


@dataclass(eq=False)
class Client:
    ws: object
    queue: asyncio.Queue
    id: int
    dropped: int = 0
    errors: int = 0
    info: dict = field(default_factory=dict)


class LiveServer:
    """WebSocket + HTTP front of a :class:`LiveLoop`. ``stream`` is the loop's source when it is
    a :class:`StreamSource` (actor frames from clients), else None (actor messages refused)."""

    def __init__(self, loop: LiveLoop, host: str = "127.0.0.1", port: int = 0,
                 max_clients: int = MAX_CLIENTS, source_name: str = ""):
        self.live = loop
        self.stream = loop.source if isinstance(loop.source, StreamSource) else None
        self.host, self.port = host, port
        self.max_clients = max_clients
        self.source_name = source_name or loop.source.describe()
        self.clients: set[Client] = set()
        self._next_id = 0
        self._aloop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._closed: asyncio.Event | None = None
        self.counts = {"connections": 0, "refused": 0, "errors_sent": 0}
        loop.on_frame = self._on_frame

    # ---------------------------------------------------------------- frames out
    def _on_frame(self, frame: dict, text: str):
        aloop = self._aloop
        if aloop is not None and not aloop.is_closed():
            try:
                aloop.call_soon_threadsafe(self._broadcast, text)
            except RuntimeError:  # loop closing
                pass

    def _broadcast(self, text: str):
        for c in list(self.clients):
            if c.queue.full():
                c.queue.get_nowait()
                c.dropped += 1
            c.queue.put_nowait(text)

    async def _sender(self, c: Client):
        try:
            while True:
                text = await c.queue.get()
                await c.ws.send(text)
        except (ConnectionClosed, asyncio.CancelledError):
            pass

    async def _error(self, c: Client, code: str, message: str):
        c.errors += 1
        self.counts["errors_sent"] += 1
        try:
            await c.ws.send(error_message(code, message))
        except ConnectionClosed:
            pass

    # ---------------------------------------------------------------- HTTP
    def _http(self, connection, request):
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        path = request.path.split("?")[0]
        if path in ("/", "/index.html"):
            body, ctype = (STATIC / "index.html").read_bytes(), "text/html; charset=utf-8"
        elif path == "/stats":
            body = json.dumps(self.status(), allow_nan=False, default=str).encode()
            ctype = "application/json"
        else:
            body, ctype = b"not found\n", "text/plain"
            return Response(404, "Not Found", Headers([("Content-Type", ctype),
                                                       ("Content-Length", str(len(body)))]), body)
        return Response(200, "OK", Headers([("Content-Type", ctype), ("Cache-Control", "no-store"),
                                            ("Content-Length", str(len(body)))]), body)

    def status(self) -> dict:
        cal = getattr(self.live.source, "calibrator", None)
        return {"loop": self.live.stats(), "server": dict(self.counts, clients=len(self.clients)),
                "prompt": self.live.prompt, "source": self.source_name,
                "calibration": None if cal is None else cal.snapshot(full=True)}

    def calibrate(self, setting) -> dict:
        """Set the source's calibration ("auto" re-estimates, "off", or a Calibration) and start
        a new interaction (the histories were in the old frame). -> the new snapshot."""
        src = self.live.source
        if not hasattr(src, "set_calibration"):
            raise ProtocolError("no_calibration", f"{self.source_name} has no calibration")
        src.set_calibration(setting)
        # a streamed frame was moved by the old calibration when it arrived: not reused
        self.live.restart(since=time.perf_counter() if self.stream is not None else None)
        return src.calibrator.snapshot(full=True)

    # ---------------------------------------------------------------- WebSocket
    async def _handler(self, ws):
        if len(self.clients) >= self.max_clients:
            self.counts["refused"] += 1
            await ws.close(1013, f"server full ({self.max_clients} clients)")
            return
        self._next_id += 1
        c = Client(ws, asyncio.Queue(CLIENT_QUEUE), self._next_id)
        self.counts["connections"] += 1
        hello = hello_message()
        robot = None
        if self.live.robot is not None:
            from humanx_jax.live.robot import describe   # (envs.h1: only with a robot)

            robot = describe(self.live.robot)
        cal = getattr(self.live.source, "calibrator", None)
        hello.update(client_id=c.id, prompt=self.live.prompt, source=self.source_name,
                     accepts_actor=self.stream is not None, stepper=self.live.stepper_name,
                     robot=robot,
                     calibration=None if cal is None else cal.snapshot(full=True))
        await ws.send(json.dumps(hello))
        self.clients.add(c)
        sender = asyncio.ensure_future(self._sender(c))
        try:
            async for raw in ws:
                arrival = time.perf_counter()
                try:
                    await self._message(c, raw, arrival)
                except ProtocolError as e:
                    await self._error(c, e.code, str(e))
                except ConnectionClosed:
                    raise
                except Exception as e:  # never let one bad message take the server down
                    await self._error(c, "internal", f"{type(e).__name__}: {e}")
        except ConnectionClosed:
            pass
        finally:
            self.clients.discard(c)
            if self.stream is not None:
                self.stream.release(c)
            sender.cancel()

    async def _message(self, c: Client, raw, arrival: float):
        msg = decode(raw)
        kind = msg["type"]
        if kind == "ping":
            await c.ws.send(json.dumps({"type": "pong", "t": msg.get("t")}))
        elif kind == "prompt":
            text = parse_prompt(msg)
            self.live.set_prompt(text)
            out = json.dumps({"type": "prompt", "text": text, "by": c.id})
            for other in list(self.clients):
                try:
                    await other.ws.send(out)
                except ConnectionClosed:
                    pass
        elif kind == "calibrate":
            snap = self.calibrate(parse_calibrate(msg))
            out = json.dumps({"type": "calibration", "calibration": snap, "by": c.id},
                             allow_nan=False)
            for other in list(self.clients):
                try:
                    await other.ws.send(out)
                except ConnectionClosed:
                    pass
        elif kind == "actor":
            if self.stream is None:
                raise ProtocolError("no_stream", f"this server replays {self.source_name}; "
                                                 "actor frames are not accepted (start it "
                                                 "without --actor to stream)")
            owned = self.stream.owner is c
            if not self.stream.claim(c):
                raise ProtocolError("stream_busy", "another client is sending the actor stream; "
                                                   "frames from this client are ignored")
            if not owned:   # a new actor: a new interaction, not the last client's continued
                self.live.restart(since=arrival)
            result = self.stream.push(parse_actor(msg), arrival)
            if result == "out_of_order":
                raise ProtocolError("out_of_order", f"actor.t={msg['t']} is older than the last "
                                                    "accepted frame; dropped")
            if result == "duplicate":
                raise ProtocolError("duplicate",
                                    f"actor.t={msg['t']} was already received; dropped")
            if result == "unusable":
                raise ProtocolError("unusable", "actor frame has no usable joints (pelvis or "
                                                "both hips needed before the first good frame)")

    # ---------------------------------------------------------------- lifecycle
    async def start(self) -> int:
        """Start listening (in the running asyncio loop) and the live loop. -> the bound port."""
        self._aloop = asyncio.get_running_loop()
        self._closed = asyncio.Event()
        self._server = await serve(self._handler, self.host, self.port,
                                   process_request=self._http, max_size=HARD_MAX_MESSAGE_BYTES,
                                   ping_interval=20, ping_timeout=20, compression=None)
        self.port = self._server.sockets[0].getsockname()[1]
        self.live.start()
        return self.port

    async def serve_forever(self):
        await self.start()
        try:
            await self._closed.wait()
        finally:
            await self._shutdown()

    async def _shutdown(self):
        self.live.stop()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None

    def request_close(self):
        if self._aloop is not None and self._closed is not None:
            self._aloop.call_soon_threadsafe(self._closed.set)


class ServerThread:
    """A LiveServer running in a background thread with its own asyncio loop (tests, bench)."""

    def __init__(self, server: LiveServer):
        self.server = server
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="humanx-server", daemon=True)

    def _run(self):
        async def main():
            try:
                await self.server.start()
            except BaseException as e:
                self._error = e
                self._ready.set()
                return
            self._ready.set()
            try:
                await self.server._closed.wait()
            finally:
                await self.server._shutdown()

        asyncio.run(main())

    def start(self, timeout: float = 30.0) -> int:
        self._thread.start()
        if not self._ready.wait(timeout):
            raise TimeoutError("server did not start")
        if self._error is not None:
            raise self._error
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://{self.server.host}:{self.server.port}/"

    def close(self, timeout: float = 10.0):
        self.server.request_close()
        self._thread.join(timeout)


def start_in_thread(server: LiveServer) -> ServerThread:
    t = ServerThread(server)
    t.start()
    return t


# -------------------------------------------------------------------- CLI
def make_source(actor: str | None, fps: float | None = None, calibration="off"):
    """``None`` -> StreamSource; ``synthetic[:KIND[:SEED]]`` -> the built-in clip; else a file.
    calibration: "auto", "off" or a calibration.Calibration (``--calibration``)."""
    from humanx_jax.live import sources

    if actor is None:
        return StreamSource(calibration=calibration)
    if actor == "synthetic" or actor.startswith("synthetic:"):
        parts = actor.split(":")
        kind = parts[1] if len(parts) > 1 and parts[1] else "handshake"
        seed = int(parts[2]) if len(parts) > 2 else 7
        return sources.synthetic_source(kind, seed, calibration=calibration)
    if not Path(actor).exists():
        raise FileNotFoundError(f"--actor {actor}: no such file (use 'synthetic' or "
                                "'synthetic:KIND' for the built-in example)")
    return sources.file_source(actor, fps=fps, calibration=calibration)


def cmd_serve(args):
    """``humanx serve``: load the planner, warm it up, serve until Ctrl-C."""
    from humanx_jax.live.loop import LoopConfig, single_threaded_kernels

    single_threaded_kernels()
    from humanx_jax.config import contact_setting
    from humanx_jax.planner.checkpoint import load_online_planner

    host = args.host
    if host not in ("127.0.0.1", "localhost", "::1") and not args.allow_remote:
        raise ValueError(f"--host {host} exposes the server beyond this machine; "
                         "pass --allow-remote as well to do that")
    from humanx_jax.calibration import parse_setting

    calibration = parse_setting(getattr(args, "calibration", None) or "auto")
    source = make_source(args.actor, getattr(args, "fps", None), calibration)
    prompt = args.text if args.text is not None else getattr(source, "text", None)
    from humanx_jax.live.physics import tracker_for
    from humanx_jax.live.robot import robot_for

    robot = robot_for(getattr(args, "robot", None), getattr(args, "physics", None),
                      getattr(args, "tracker", None))
    online, _ = load_online_planner(args.checkpoint, args.seed,
                                    contact_setting(args))
    tracker = None if robot is not None else tracker_for(getattr(args, "physics", None),
                                                         getattr(args, "tracker", None))
    live = LiveLoop(online, source, tracker=tracker, prompt=prompt,
                    config=LoopConfig(replan_every=args.replan_every), robot=robot)
    print("compiling the planner and the frame function (once, ~10 s; ~1 min with physics) ...",
          flush=True)
    t0 = time.time()
    live.warm_up()
    print(f"ready in {time.time() - t0:.1f} s", flush=True)
    server = LiveServer(live, host, args.port)

    async def main():
        port = await server.start()
        aloop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):  # stop cleanly on Ctrl-C or kill
            try:
                aloop.add_signal_handler(sig, server._closed.set)
            except (NotImplementedError, RuntimeError):
                pass
        print(f"humanx serve: actor from {server.source_name}; prompt {prompt!r}", flush=True)
        cal = source.calibrator.snapshot()
        how = ("estimated from the stream (floor and up; `calibrate` message to reset)"
               if cal["mode"] == "auto" else "off (input taken as Z-up, floor at z = 0)"
               if cal["mode"] == "off" else f"given: up {cal['up']}, floor {cal['floor']} m")
        print(f"  calibration: {how}", flush=True)
        print(f"  viewer:    http://{host}:{port}/", flush=True)
        print(f"  WebSocket: ws://{host}:{port}/  (protocol: humanx_jax/live/PROTOCOL.md)",
              flush=True)
        try:
            await server._closed.wait()
        finally:
            await server._shutdown()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        live.stop()
    print("stopped", flush=True)
    return 0

"""``humanx bench serve``: the live server fed at 30 Hz from a capture, measured end to end.

The real server (``live.server.LiveServer`` on 127.0.0.1, a free port) with a WebSocket stream
source; a client thread sends the capture's frames on absolute 30 Hz deadlines (looping) and
reads the server's frames. Reported: the rate of emitted frames, frame time (the whole 30 Hz
tick) p50/p99, end-to-end latency (arrival of an actor frame at the server -> emission of the
reactor frame of the tick that consumed it; and the client's own send -> receive of that frame,
which adds both network hops and the JSON work), plan time and plan latency, frames dropped or
late in the loop, frame-number gaps seen by the client, and the process RSS sampled every
second (start / end / max). With ``--robot h1`` the loop also retargets every reactor frame onto
the H1 (``humanx_jax.robot.RobotReactor``; its IK step is inside the frame function) and the
robot's keypoint error (mean distance to the scaled reactor's keypoints) is reported.
"""

from __future__ import annotations

import json
import os
import threading
import time

import numpy as np

from humanx_jax.config import DEFAULT_REPLAN_EVERY


def rss_mb() -> float:
    """Resident set size of this process in MiB (Linux /proc)."""
    with open(f"/proc/{os.getpid()}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _pct(v, q):
    return float(np.percentile(np.asarray(v, np.float64), q)) if len(v) else float("nan")


def run_bench(joints, seconds: float = 300.0, prompt: str | None = None, checkpoint=None,
              replan_every: int = DEFAULT_REPLAN_EVERY, seed: int = 0, log=print,
              tracker=None, robot=None, online=None) -> dict:
    """Serve for ``seconds`` fed at 30 Hz with ``joints`` (T, 22, 3) (looping); ``tracker``: a
    ``live.physics.LiveTracker`` for the simulated reactor (None: the kinematic plan);
    ``robot``: a ``humanx_jax.robot.RobotReactor`` (None: the human reactor); ``online``: an
    ``OnlinePlanner`` already loaded (default: ``checkpoint``'s, loaded here). -> figures."""
    from websockets.sync.client import connect

    from humanx_jax.live.loop import LiveLoop, LoopConfig, single_threaded_kernels
    from humanx_jax.live.server import LiveServer, start_in_thread
    from humanx_jax.live.sources import StreamSource
    from humanx_jax.planner.checkpoint import load_online_planner

    single = single_threaded_kernels()   # as `humanx serve` does (before any JAX computation)
    joints = np.asarray(joints, np.float32)
    if online is None:
        online, _ = load_online_planner(checkpoint, seed)
    live = LiveLoop(online, StreamSource(), tracker=tracker, prompt=prompt,
                    config=LoopConfig(replan_every=replan_every), robot=robot)
    log("compiling the planner ...")
    live.warm_up()
    th = start_in_thread(LiveServer(live))
    msgs = [json.dumps({"type": "actor", "t": 0.0, "joints": np.round(j, 4).tolist()})
            for j in joints]
    sent: dict[float, float] = {}
    frame_ms, latency, client_latency, plan_ms, ns, robot_err = [], [], [], [], [], []
    rss = [(0.0, rss_mb())]
    stop = threading.Event()
    errors: list = []

    def reader(ws):
        try:
            while not stop.is_set():
                try:
                    m = json.loads(ws.recv(timeout=0.5))
                except TimeoutError:
                    continue
                now = time.perf_counter()
                if m["type"] == "error":
                    errors.append(m)
                    continue
                if m["type"] != "frame":
                    continue
                ns.append(m["n"])
                if m.get("robot"):
                    robot_err.append(m["robot"]["error"])
                s = m["stats"]
                if s.get("frame_ms_prev") is not None:
                    frame_ms.append(s["frame_ms_prev"])
                if s.get("latency_ms") is not None:
                    latency.append(s["latency_ms"])
                    t = m.get("actor_t")
                    if t in sent:
                        client_latency.append(1000 * (now - sent.pop(t)))
                if (s.get("plan_ms_last") is not None
                        and (not plan_ms or s["plans"] != plan_ms[-1][0])):
                    plan_ms.append((s["plans"], s["plan_ms_last"]))
        except Exception as e:  # connection closed at the end
            if not stop.is_set():
                errors.append({"code": "reader", "message": repr(e)})

    t_start = time.perf_counter()
    with connect(th.url, max_queue=None) as ws:
        json.loads(ws.recv(timeout=5))  # hello
        rt = threading.Thread(target=reader, args=(ws,), daemon=True)
        rt.start()
        n_total = int(seconds * 30)
        next_rss = 1.0
        for i in range(n_total):
            deadline = t_start + i / 30.0
            wait = deadline - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            t = round(i / 30.0, 6)
            text = msgs[i % len(msgs)].replace('"t": 0.0', f'"t": {t}', 1)
            sent[t] = time.perf_counter()
            ws.send(text)
            el = time.perf_counter() - t_start
            if el >= next_rss:
                rss.append((el, rss_mb()))
                next_rss += 1.0
                if int(el) % 30 == 0:
                    log(f"  {int(el)} s: {len(ns)} frames, RSS {rss[-1][1]:.0f} MiB")
        time.sleep(0.3)
        elapsed = time.perf_counter() - t_start
        stats = live.stats()
        stop.set()
        rt.join(2)
    th.close()
    rss.append((elapsed, rss_mb()))
    gaps = int(np.sum(np.diff(np.asarray(ns)) - 1)) if len(ns) > 1 else 0
    half = [r for t, r in rss if t >= elapsed / 2]
    return {
        "seconds": round(elapsed, 1), "frames": len(ns), "rate_hz": len(ns) / elapsed,
        "frame_ms_p50": _pct(frame_ms, 50), "frame_ms_p99": _pct(frame_ms, 99),
        "frame_ms_max": float(np.max(frame_ms)) if frame_ms else float("nan"),
        "latency_ms_p50": _pct(latency, 50), "latency_ms_p99": _pct(latency, 99),
        "client_latency_ms_p50": _pct(client_latency, 50),
        "client_latency_ms_p99": _pct(client_latency, 99),
        "plan_ms_p50": _pct([p for _, p in plan_ms], 50),
        "plan_ms_p99": _pct([p for _, p in plan_ms], 99),
        "plans": stats["plans"], "plan_latency_ms_p50": stats["plan_latency_ms_p50"],
        "loop_dropped": stats["dropped"], "loop_late": stats["late"],
        "plan_exhausted": stats["plan_exhausted"], "client_frame_gaps": gaps,
        "actor_superseded": stats["source"]["superseded"], "errors": len(errors),
        "rss_mb_start": rss[0][1], "rss_mb_end": rss[-1][1],
        "rss_mb_max": max(r for _, r in rss),
        "rss_mb_second_half_range": (max(half) - min(half)) if half else float("nan"),
        "single_threaded_kernels": single, "stepper": live.stepper_name,
        "robot": None if robot is None else robot.name,
        "robot_frames": len(robot_err),
        "robot_keypoint_error_mm_p50": 1000 * _pct(robot_err, 50),
        "robot_keypoint_error_mm_p99": 1000 * _pct(robot_err, 99),
        "robot_nan": stats.get("robot_nan", 0),
    }


def bench_serve(args):
    """CLI entry:
    ``humanx bench serve [--seconds S] [--actor FILE] [--fps F] [--text T] [--json]``."""
    from humanx_jax.live.loop import single_threaded_kernels
    from humanx_jax.live.server import make_source

    single_threaded_kernels()          # before the source's first JAX computation
    src = make_source(args.actor or "synthetic:handshake:7", getattr(args, "fps", None))
    prompt = args.text if getattr(args, "text", None) is not None else src.text
    print(f"bench serve: {args.seconds:g} s fed at 30 Hz from {src.describe()}; prompt {prompt!r}",
          flush=True)
    from humanx_jax.live.robot import robot_for

    robot = robot_for(getattr(args, "robot", None), getattr(args, "physics", False),
                      getattr(args, "tracker", None))
    tracker = None
    if getattr(args, "physics", False):
        from humanx_jax.live.physics import tracker_for

        tracker = tracker_for(True, getattr(args, "tracker", None))
    res = run_bench(src.joints, args.seconds, prompt, getattr(args, "checkpoint", None),
                    getattr(args, "replan_every", DEFAULT_REPLAN_EVERY),
                    log=lambda *a: print(*a, flush=True), tracker=tracker, robot=robot)
    if getattr(args, "json", False):
        print(json.dumps(res))
        return 0
    ok = (res["rate_hz"] > 29.5 and res["frame_ms_p99"] < 33 and res["latency_ms_p50"] < 50
          and res["loop_dropped"] == 0)
    print(f"sustained rate        {res['rate_hz']:.2f} Hz ({res['frames']} frames in "
          f"{res['seconds']} s)")
    print(f"frame time            p50 {res['frame_ms_p50']:.2f} ms, "
          f"p99 {res['frame_ms_p99']:.2f} ms, "
          f"max {res['frame_ms_max']:.1f} ms")
    print(f"end-to-end latency    p50 {res['latency_ms_p50']:.1f} ms, "
          f"p99 {res['latency_ms_p99']:.1f} ms "
          f"(actor frame arrival -> reactor frame emitted)")
    print(f"client round trip     p50 {res['client_latency_ms_p50']:.1f} ms, "
          f"p99 {res['client_latency_ms_p99']:.1f} ms (send -> frame received)")
    print(f"planner               {res['plans']} plans, p50 {res['plan_ms_p50']:.0f} ms, p99 "
          f"{res['plan_ms_p99']:.0f} ms; plan latency p50 "
          f"{res['plan_latency_ms_p50'] or float('nan'):.0f} ms")
    print(f"dropped / late        loop dropped {res['loop_dropped']}, late {res['loop_late']}, "
          f"client gaps {res['client_frame_gaps']}, plan exhausted {res['plan_exhausted']}, "
          f"errors {res['errors']}")
    print(f"memory (RSS)          start {res['rss_mb_start']:.0f} MiB, "
          f"end {res['rss_mb_end']:.0f} MiB, max {res['rss_mb_max']:.0f} MiB "
          f"(second-half range {res['rss_mb_second_half_range']:.1f} MiB)")
    if robot is not None:
        print(f"robot                 {res['robot']} (kinematic, one IK step per frame): "
              f"keypoint error p50 {res['robot_keypoint_error_mm_p50']:.1f} mm, "
              f"p99 {res['robot_keypoint_error_mm_p99']:.1f} mm over {res['robot_frames']} "
              f"frames, {res['robot_nan']} non-finite solves")
    print("targets (30 Hz, p99 < 33 ms, median latency < 50 ms, no drops): "
          + ("met" if ok else "NOT met"))
    return 0

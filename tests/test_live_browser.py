"""The live viewer in headless Chromium (skipped when chromium is not installed).

The real server replays the built-in example; Chromium (driven over its DevTools protocol with
the websockets client, no selenium) loads the page; the statistics must appear in the DOM and two
screenshots ~1 s apart must show both characters (actor blue, reactor red) and differ where they
are drawn."""

from __future__ import annotations

import base64
import io
import json
import shutil
import subprocess
import time
import urllib.request

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")


class CDP:
    """A minimal Chrome DevTools Protocol session over the page's WebSocket."""

    def __init__(self, url: str):
        from websockets.sync.client import connect

        self.ws = connect(url, max_size=64 * 1024 * 1024)
        self.i = 0

    def call(self, method: str, timeout: float = 20.0, **params):
        self.i += 1
        self.ws.send(json.dumps({"id": self.i, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while True:
            m = json.loads(self.ws.recv(timeout=max(end - time.monotonic(), 0.01)))
            if m.get("id") == self.i:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m["result"]

    def eval(self, expr: str):
        return self.call("Runtime.evaluate", expression=expr,
                         returnByValue=True)["result"].get("value")

    def close(self):
        self.ws.close()


def _masks(png: bytes):
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    blue = (np.abs(img - [0x5A, 0xA9, 0xFF]).sum(-1) < 40)   # actor
    red = (np.abs(img - [0xFF, 0x6B, 0x6B]).sum(-1) < 40)    # reactor
    return img, blue, red


@pytest.fixture(scope="module")
def served():
    from humanx_jax.live.loop import LiveLoop
    from humanx_jax.live.server import LiveServer, make_source, start_in_thread
    from humanx_jax.planner.checkpoint import load_online_planner

    online, _ = load_online_planner()
    src = make_source("synthetic:handshake:7")
    live = LiveLoop(online, src, prompt=src.text)
    live.warm_up()
    th = start_in_thread(LiveServer(live))
    yield th, src.text
    th.close()


def test_viewer_shows_both_people_moving_and_stats(served, tmp_path):
    pytest.importorskip("PIL")
    th, prompt = served
    url = f"http://127.0.0.1:{th.server.port}/"
    proc = subprocess.Popen(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-extensions", "--window-size=1200,700", f"--user-data-dir={tmp_path}",
         "--remote-debugging-port=0", "--remote-allow-origins=*", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cdp = None
    try:
        port_file = tmp_path / "DevToolsActivePort"
        end = time.monotonic() + 30
        while not (port_file.exists() and port_file.read_text().strip()):
            assert time.monotonic() < end, "chromium did not start"
            assert proc.poll() is None, "chromium exited"
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list",
                                                    timeout=10).read())
        page = next(t for t in targets if t["type"] == "page")
        cdp = CDP(page["webSocketDebuggerUrl"])
        cdp.call("Page.enable")
        cdp.call("Page.navigate", url=url)
        end = time.monotonic() + 30
        text = ""
        while "latency" not in text or "frame 0 " in text or "–" in text.split("latency")[1][:20]:
            assert time.monotonic() < end, f"stats never appeared on the page: {text!r}"
            time.sleep(0.2)
            text = cdp.eval("document.getElementById('stats').textContent") or ""
        assert "end-to-end latency" in text and "plan age" in text and "frame time" in text
        assert cdp.eval("document.getElementById('prompt').textContent") == prompt
        assert cdp.eval("document.getElementById('conn').textContent") == "connected"
        shot1 = base64.b64decode(cdp.call("Page.captureScreenshot", format="png")["data"])
        time.sleep(1.0)
        shot2 = base64.b64decode(cdp.call("Page.captureScreenshot", format="png")["data"])
        (tmp_path / "shot1.png").write_bytes(shot1)
        (tmp_path / "shot2.png").write_bytes(shot2)
        img1, b1, r1 = _masks(shot1)
        img2, b2, r2 = _masks(shot2)
        for b, r in ((b1, r1), (b2, r2)):
            assert b.sum() > 200 and r.sum() > 200, "both characters must be drawn"
        assert (b1 ^ b2).sum() > 50, "the actor did not move between the screenshots"
        assert (r1 ^ r2).sum() > 50, "the reactor did not move between the screenshots"
        assert (np.abs(img1 - img2).sum(-1) > 30).sum() > 200
    finally:
        if cdp is not None:
            cdp.close()
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)

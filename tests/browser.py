"""A real browser for the HTML report: Debian's headless Chromium, driven over the
Chrome DevTools Protocol (a WebSocket; ``websockets`` is already a test
dependency), with no network (a dead proxy: anything fetched from outside the
file fails and is recorded). It loads a page, gathers console errors, uncaught
exceptions and outside requests, waits until every Bokeh plot has drawn, checks
each plot's canvas holds a drawing, and takes a screenshot.

Used by tests/test_html.py and bench/report_html.py.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import websockets

# Every canvas under every shadow root (Bokeh draws each plot in one), and whether
# it holds anything but a blank background: a sample of its pixels, not all white.
PROBE = r"""
(() => {
  if (typeof Bokeh === "undefined") return {bokeh: false};
  const docs = Bokeh.documents || [];
  const idle = docs.length > 0 && docs.every((d) => d.is_idle);
  const blank = (c) => {
    if (!(c.width > 0 && c.height > 0)) return true;
    const ctx = c.getContext("2d");
    if (!ctx) return true;
    const {data} = ctx.getImageData(0, 0, c.width, c.height);
    for (let i = 0; i < data.length; i += 4 * 7) {
      const ink = data[i] < 240 || data[i + 1] < 240 || data[i + 2] < 240;
      if (data[i + 3] > 0 && ink) return false;
    }
    return true;
  };
  // A plot draws on the layered canvases of its bk-Canvas element's shadow root
  // (a legend's glyphs have small canvases of their own): it has rendered when
  // one of its layers holds a drawing.
  const plots = [];
  const walk = (root) => {
    for (const el of root.querySelectorAll("*")) {
      if (!el.shadowRoot) continue;
      if (el.classList.contains("bk-Canvas")) {
        plots.push([...el.shadowRoot.querySelectorAll("canvas")].some((c) => !blank(c)));
      }
      walk(el.shadowRoot);
    }
  };
  walk(document);
  return {bokeh: true, idle, plots: plots.length, drawn: plots.filter(Boolean).length};
})()
"""


@dataclass
class PageLoad:
    errors: list[str] = field(default_factory=list)  # console errors and uncaught exceptions
    outside_requests: list[str] = field(default_factory=list)  # anything not file: or data:
    probe: dict[str, Any] = field(default_factory=dict)
    rendered_s: float = 0.0  # from navigation to every plot drawn and the documents idle
    screenshot: bytes = b""


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class _Cdp:
    def __init__(self, ws: Any) -> None:
        self.ws, self.next_id, self.events = ws, 0, []

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        mine = self.next_id
        await self.ws.send(json.dumps({"id": mine, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.recv())
            if msg.get("id") == mine:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                result: dict[str, Any] = msg.get("result", {})
                return result
            self.events.append(msg)

    async def pump(self, seconds: float) -> None:
        try:
            while True:
                self.events.append(json.loads(await asyncio.wait_for(self.ws.recv(), seconds)))
        except TimeoutError:
            return


def _collect(events: list[dict[str, Any]], load: PageLoad) -> None:
    for ev in events:
        method, p = ev.get("method"), ev.get("params", {})
        if method == "Runtime.exceptionThrown":
            load.errors.append(str(p["exceptionDetails"].get("exception", {}).get("description")))
        elif method == "Runtime.consoleAPICalled" and p.get("type") == "error":
            load.errors.append(
                " ".join(str(a.get("value", a.get("description"))) for a in p["args"])
            )
        elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
            load.errors.append(p["entry"].get("text", ""))
        elif method == "Network.requestWillBeSent":
            url = p["request"]["url"]
            if not url.startswith(("file:", "data:", "blob:", "about:")):
                load.outside_requests.append(url)
    events.clear()


async def _drive(
    ws_url: str,
    page: Path,
    timeout_s: float,
    width: int,
    probe: str,
    until: Callable[[PageLoad], bool] | None,
) -> PageLoad:
    load = PageLoad()
    async with websockets.connect(ws_url, max_size=2**28) as ws:
        cdp = _Cdp(ws)
        for domain in ("Runtime", "Log", "Network", "Page"):
            await cdp.call(f"{domain}.enable")
        await cdp.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=900,
            deviceScaleFactor=1,
            mobile=False,
        )
        t0 = time.perf_counter()
        await cdp.call("Page.navigate", url=page.resolve().as_uri())
        while time.perf_counter() - t0 < timeout_s:
            res = await cdp.call("Runtime.evaluate", expression=probe, returnByValue=True)
            load.probe = res["result"].get("value") or {}
            p = load.probe
            _collect(cdp.events, load)
            if until is not None and until(load):
                break
            if until is None and p.get("idle") and p.get("plots") and p["drawn"] == p["plots"]:
                break
            await cdp.pump(0.05)
        load.rendered_s = time.perf_counter() - t0
        await cdp.pump(0.3)  # late console messages
        metrics = await cdp.call("Page.getLayoutMetrics")
        height = int(metrics["cssContentSize"]["height"])
        await cdp.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )
        await cdp.pump(0.3)
        shot = await cdp.call("Page.captureScreenshot", format="png")
        load.screenshot = base64.b64decode(shot["data"])
        _collect(cdp.events, load)
    return load


def load_page(
    page: Path,
    timeout_s: float = 60.0,
    width: int = 1260,
    probe: str = PROBE,
    until: Callable[[PageLoad], bool] | None = None,
) -> PageLoad:
    """Open ``page`` in headless Chromium with no network; what happened. ``probe``
    is evaluated until it reports ``idle`` and every one of its ``plots`` ``drawn``,
    or, given ``until``, until that holds of what happened so far."""
    exe = chromium()
    assert exe, "chromium is needed (.ci/run installs it: apt-get install chromium)"
    # Chromium's helpers may still write the profile as it ends: a leftover is no error.
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        proc = subprocess.Popen(
            [
                exe,
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--disable-extensions",
                "--remote-debugging-port=0",
                f"--user-data-dir={profile}",
                "--proxy-server=127.0.0.1:9",
                "--proxy-bypass-list=<-loopback>",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            assert proc.stderr is not None
            port = None
            for line in proc.stderr:
                m = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
                if m:
                    port = int(m.group(1))
                    break
            assert port, "chromium did not start its DevTools server"
            req = urllib.request.Request(
                f"http://127.0.0.1:{port}/json/new?about:blank", method="PUT"
            )
            with urllib.request.urlopen(req, timeout=10) as r:
                target = json.loads(r.read())
            return asyncio.run(
                _drive(target["webSocketDebuggerUrl"], page, timeout_s, width, probe, until)
            )
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)  # the browser and its helpers
            proc.wait()

"""A headless Chromium driven over the Chrome DevTools protocol, and the report's front-page screenshot.

``python -m cuebench.sim.workbench.browser --report reports/index.html --out docs/front_page.png``
(``make screenshot``) opens a page of the report in Debian's ``/usr/bin/chromium``
(``make browser`` installs it; ``CUEBENCH_CHROMIUM`` names another) and writes a PNG of
its top, atomically. The same client checks the report's pages in
``tests/test_report_browser.py``. Pages are opened as ``file://`` URLs; the DevTools
endpoint listens on 127.0.0.1 only.

Bad input (no page, no Chromium, a page that does not load) is one line
``screenshot: error: ...`` and exit status 2.
"""
from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path

CHROMIUM = os.environ.get("CUEBENCH_CHROMIUM", "/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--disable-dev-shm-usage", "--hide-scrollbars",
         "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0", "--window-size=1200,1600"]

PAGE_PROBE = """(async () => {
  const imgs = [...document.images];
  await Promise.all(imgs.map(i => i.decode().catch(() => null)));
  return {
    title: document.title,
    images: imgs.map(i => ({src: i.src.startsWith('data:') ? i.src.slice(0, 60) : i.src, ok: i.complete && i.naturalWidth > 0,
                            w: i.naturalWidth, h: i.naturalHeight})),
    links: [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href')),
    tables: document.querySelectorAll('table').length,
    text: document.body ? document.body.innerText : ''
  };
})()"""


def chromium_path() -> str:
    """The Chromium executable; a clear error when it is missing."""
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        raise CuebenchError(f"{CHROMIUM} not found: run `make browser` to install Debian's chromium")
    return CHROMIUM


class Chromium:
    """A headless Chromium and a minimal DevTools-protocol client (flattened sessions).

    Parameters
    ----------
    profile : Path
        An empty directory for the browser's profile (it writes ``DevToolsActivePort`` there).
    """

    def __init__(self, profile: Path):
        import websocket  # websocket-client

        self.proc = subprocess.Popen([chromium_path(), *FLAGS, f"--user-data-dir={profile}", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(profile) / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (port_file.exists() and len(port_file.read_text().splitlines()) >= 2):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise CuebenchError(f"{CHROMIUM} did not start its DevTools endpoint")
            time.sleep(0.1)
        port, path = port_file.read_text().splitlines()[:2]
        self.ws = websocket.create_connection(f"ws://127.0.0.1:{port}{path}", timeout=60,
                                              suppress_origin=True)
        self._id = 0
        self.events: list[dict] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def call(self, method, session=None, **params):
        """Send one DevTools command and return its result (events seen meanwhile are kept)."""
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        self.ws.send(json.dumps(msg))
        self.ws.settimeout(120)   # wait_for and drain leave a short timeout behind; a screenshot may be slow
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_for(self, method, session, timeout=60):
        deadline = time.monotonic() + timeout
        while True:
            for ev in self.events:
                if ev.get("method") == method and ev.get("sessionId") == session:
                    return ev
            if time.monotonic() > deadline:
                raise TimeoutError(method)
            self.ws.settimeout(max(0.1, deadline - time.monotonic()))
            self.events.append(json.loads(self.ws.recv()))

    def drain(self, seconds):
        import websocket
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.ws.settimeout(left)
            try:
                self.events.append(json.loads(self.ws.recv()))
            except websocket.WebSocketTimeoutException:
                break

    def visit(self, url: str, screenshot: Path | None = None, width: int = 1200, height: int = 1600) -> dict:
        """Open ``url`` in a new tab; return what the page shows and every problem seen.

        With ``screenshot``, a PNG of the page's top ``width`` x ``height`` pixels is written there.
        The result holds ``title``, ``images``, ``links``, ``tables``, ``text``, ``problems``
        (exceptions, console errors and warnings, failed loads) and ``remote_requests``.
        """
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        sid = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", sid)
        self.events = [e for e in self.events if e.get("sessionId") != sid]
        nav = self.call("Page.navigate", sid, url=url)
        if nav.get("errorText"):
            raise CuebenchError(f"{url}: {nav['errorText']}")
        self.wait_for("Page.loadEventFired", sid)
        self.drain(0.5)  # late console messages and failed loads
        probe = self.call("Runtime.evaluate", sid, expression=PAGE_PROBE, awaitPromise=True,
                          returnByValue=True)["result"]["value"]
        if screenshot is not None:
            self.call("Emulation.setDeviceMetricsOverride", sid, width=int(width), height=int(height),
                      deviceScaleFactor=1, mobile=False)
            shot = self.call("Page.captureScreenshot", sid, format="png")["data"]
            screenshot = Path(screenshot)
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(screenshot) as tmp:
                tmp.write_bytes(base64.b64decode(shot))
        probe["problems"], requests = self._problems(sid)
        self.call("Target.closeTarget", targetId=target)
        probe["remote_requests"] = [u for u in requests if not u.startswith(("file:", "data:", "about:"))]
        return probe

    def _problems(self, sid) -> tuple[list, list]:
        problems, requests = [], []
        for ev in self.events:
            if ev.get("sessionId") != sid:
                continue
            p = ev.get("params", {})
            m = ev.get("method")
            if m == "Runtime.exceptionThrown":
                problems.append(f"exception: {p['exceptionDetails'].get('text')}")
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert", "warning"):
                problems.append(f"console.{p['type']}: {[a.get('value') for a in p.get('args', [])]}")
            elif m == "Log.entryAdded" and p["entry"].get("level") in ("error", "warning"):
                problems.append(f"log {p['entry']['level']}: {p['entry'].get('text')} {p['entry'].get('url', '')}")
            elif m == "Network.requestWillBeSent":
                requests.append(p["request"]["url"])
            elif m == "Network.loadingFailed":
                problems.append(f"load failed: {p.get('errorText')}")
        return problems, requests

    def close(self):
        with contextlib.suppress(Exception):
            self.ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def screenshot(page, out, width: int = 1200, height: int = 1500) -> dict:
    """Write a PNG of the top ``width`` x ``height`` pixels of the HTML file ``page`` to ``out``.

    Returns what :meth:`Chromium.visit` saw; a page with problems (console errors, images that
    do not load) is an error, so a broken report is not photographed as if it were fine.
    """
    page = Path(page)
    if not page.is_file():
        raise CuebenchError(f"{page}: not found (run `make report` first)")
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int) or not 200 <= v <= 8000:
            raise CuebenchError(f"{name}: expected an integer from 200 to 8000 pixels, got {v!r}")
    with tempfile.TemporaryDirectory(prefix="cuebench-chromium-") as tmp:
        shot = Path(tmp) / "shot.png"
        (Path(tmp) / "profile").mkdir()
        with Chromium(Path(tmp) / "profile") as b:
            seen = b.visit(page.resolve().as_uri(), screenshot=shot, width=width, height=height)
        broken = [i["src"] for i in seen["images"] if not i["ok"]]
        if seen["problems"] or broken:
            raise CuebenchError(f"{page}: the page has problems: {(seen['problems'] + broken)[:3]}")
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(out) as dest:
            dest.write_bytes(shot.read_bytes())
    return seen


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cuebench.sim.workbench.browser",
                                     description="PNG of the top of a report page (the README's front-page picture)")
    parser.add_argument("--report", default="reports/index.html",
                        help="page to photograph (default: reports/index.html)")
    parser.add_argument("--out", default="docs/front_page.png", help="PNG to write (default: docs/front_page.png)")
    parser.add_argument("--width", type=int, default=1200, help="viewport width in pixels (default 1200)")
    parser.add_argument("--height", type=int, default=1500, help="height of the picture in pixels (default 1500)")
    args = parser.parse_args(argv)
    try:
        screenshot(args.report, args.out, args.width, args.height)
    except (CuebenchError, OSError, RuntimeError, TimeoutError) as exc:
        print(f"screenshot: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"screenshot: wrote {args.out} ({args.width} x {args.height} px of {args.report})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

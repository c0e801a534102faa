"""Every page xval writes, opened in headless Chromium: no console error, no horizontal overflow at 1400 px, no broken image.

The pages come from short real runs (compare, sweep, identify).  Chromium is
driven over the Chrome DevTools protocol (``--remote-debugging-port`` and the
``websockets`` client).  A screenshot of each page is kept under the folder
named by ``XVAL_ARTIFACTS`` (else the test's tmp folder), as
``screenshots/<page>.png``.  Without Chromium the test is skipped, except under
``CI=true`` where that is a failure (``.ci/run`` installs Debian's package).
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

WIDTH = 1400
HEIGHT = 2000
#: What the browser must find on every page.
CHECKS_JS = r"""(() => {
  const imgs = Array.from(document.images);
  const wide = Array.from(document.querySelectorAll('body *')).filter(e => e.getBoundingClientRect().right > WIDTH + 0.5 && !e.closest('.table-box')).map(e => e.tagName + (e.className ? '.' + e.className : '')).slice(0, 5);
  return {
    scrollWidth: document.documentElement.scrollWidth,
    styled: getComputedStyle(document.body).fontFamily,
    images: imgs.length,
    broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt || i.src.slice(0, 40)),
    rawMarkdown: /(^|\n)\s*(#{1,6} |\|\s*---)/m.test(document.body.innerText),
    wide: wide,
    scrolledTables: Array.from(document.querySelectorAll('.table-box')).filter(b => b.scrollWidth > b.clientWidth + 1).map(b => (b.querySelector('tr') ? b.querySelector('tr').innerText.replace(/\s+/g, ' ').slice(0, 70) : '?') + '… (' + b.scrollWidth + ' px in ' + b.clientWidth + ')'),
    wrappedNumbers: Array.from(document.querySelectorAll('td')).filter(td => /^[-+]?[0-9.]+(e[-+]?[0-9]+)?$/i.test(td.innerText.trim())).filter(td => {
      const r = document.createRange(); r.selectNodeContents(td);
      return new Set(Array.from(r.getClientRects()).map(x => Math.round(x.top))).size > 1;
    }).map(td => td.innerText).slice(0, 5),
    height: document.documentElement.scrollHeight,
  };
})()""".replace("WIDTH", str(WIDTH))


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium and the DevTools websocket URL of its page."""
    exe = _chromium()
    if exe is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("chromium is not installed; .ci/run installs it (apt-get install chromium)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    profile = tempfile.mkdtemp(prefix="xval-chromium-")
    proc = subprocess.Popen(
        [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run", "--disable-dev-shm-usage", f"--user-data-dir={profile}", f"--window-size={WIDTH},{HEIGHT}",
         "--remote-debugging-port=0", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (port_file.is_file() and port_file.read_text().strip()):
            if time.monotonic() > deadline or proc.poll() is not None:
                pytest.fail(f"chromium did not start its DevTools server (exit {proc.poll()})")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10).read())
        page = next(t for t in targets if t.get("type") == "page")
        yield page["webSocketDebuggerUrl"]
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)


class _Tab:
    """A minimal DevTools session: commands by id, events kept."""

    def __init__(self, ws) -> None:  # noqa: ANN001
        self.ws, self.next_id, self.events = ws, 0, []

    def send(self, method: str, **params) -> dict:
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=60))
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_for(self, method: str, timeout: float = 60) -> None:
        if any(e.get("method") == method for e in self.events):
            return
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            self.events.append(msg)
            if msg.get("method") == method:
                return
        raise TimeoutError(method)

    def errors(self) -> list[str]:
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(p.get("exceptionDetails", {}).get("text", "exception"))
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out


def _open(ws_url: str, page: Path, shot: Path) -> tuple[dict, list[str]]:
    """Load ``page`` at 1400 px, screenshot it into ``shot``; return the checks and the console errors."""
    from websockets.sync.client import connect

    with connect(ws_url, max_size=None, open_timeout=20) as ws:
        tab = _Tab(ws)
        for domain in ("Page", "Runtime", "Log"):
            tab.send(f"{domain}.enable")
        tab.send("Emulation.setDeviceMetricsOverride", width=WIDTH, height=HEIGHT, deviceScaleFactor=1, mobile=False)
        tab.events.clear()
        tab.send("Page.navigate", url=page.resolve().as_uri())
        tab.wait_for("Page.loadEventFired")
        res = tab.send("Runtime.evaluate", expression=CHECKS_JS, returnByValue=True)["result"]["value"]
        h = min(int(res["height"]), 16000)  # a screenshot of the whole page, up to 16000 px
        data = tab.send("Page.captureScreenshot", format="png", captureBeyondViewport=True, clip={"x": 0, "y": 0, "width": WIDTH, "height": h, "scale": 1})["data"]
        shot.parent.mkdir(parents=True, exist_ok=True)
        shot.write_bytes(base64.b64decode(data))
        errors = tab.errors()
        tab.send("Page.navigate", url="about:blank")
    return res, errors


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, Path]:
    """report.html, sweep.html and identification.html from short runs (about 10 s in all)."""
    from xval.harness.compare import CompareOptions, run_compare
    from xval.harness.identify import identify
    from xval.harness.sweep import SweepOptions, run_sweep

    base = tmp_path_factory.mktemp("pages")
    run_compare(CompareOptions(out=base / "compare", mcap=False, static_states=10, duration=1.0))
    run_sweep(SweepOptions(jobs=2, engines=("mujoco", "bullet"), substeps=(2, 4, 8), scenarios=("passive",), duration=0.5, out=base / "sweep"))
    identify(engines=("mujoco", "dart"), noise=(1e-4,), out=base / "identify", duration=3.0, max_iter=5)
    return {"report": base / "compare" / "report.html", "sweep": base / "sweep" / "sweep.html", "identification": base / "identify" / "identification.html"}


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    """Where the screenshots go: ``$XVAL_ARTIFACTS/screenshots`` (CI uploads it) or the test's tmp folder."""
    root = os.environ.get("XVAL_ARTIFACTS")
    return (Path(root) if root else tmp_path_factory.mktemp("artifacts")) / "screenshots"


@pytest.mark.parametrize("name", ["report", "sweep", "identification"])
def test_page_in_chromium(browser, pages, artifacts, name):
    page = pages[name]
    assert page.is_file(), page
    shot = page.parent / "screenshots" / f"{name}.png"  # kept under the run folder
    res, errors = _open(browser, page, shot)
    artifacts.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(shot, artifacts / f"{name}.png")  # and where CI collects them
    assert not errors, f"{name}: console errors: {errors}"
    assert res["scrollWidth"] <= WIDTH, f"{name}: the page is {res['scrollWidth']} px wide at {WIDTH} px; too wide: {res['wide']}"
    assert not res["wide"], f"{name}: elements past {WIDTH} px outside a scrolling table box: {res['wide']}"
    assert not res["broken"], f"{name}: broken images: {res['broken']}"
    assert not res["scrolledTables"], f"{name}: tables wider than the page (they scroll sideways): {res['scrolledTables']}"
    assert not res["wrappedNumbers"], f"{name}: numbers wrapped inside their table cells: {res['wrappedNumbers']}"
    assert res["images"] >= 1, f"{name}: no figure on the page"
    assert "system-ui" in res["styled"], f"{name}: the page is unstyled (font {res['styled']!r})"
    assert not res["rawMarkdown"], f"{name}: raw Markdown (a heading or table rule) shows as text"
    assert shot.stat().st_size > 10_000, f"{name}: the screenshot {shot} is (nearly) empty"


BAD_PAGE = """<!DOCTYPE html><html><head><meta charset="utf-8"><style>body{font-family:serif}</style></head><body>
<p>## a heading left as Markdown</p>
<img alt="missing" src="data:image/png;base64,AAAA">
<div style="width:1800px">too wide</div>
<table style="width:10px"><tr><td>1.27e-04</td></tr></table>
<div class="table-box" style="overflow-x:auto;max-width:300px"><table><tr><td><div style="width:2000px">x</div></td></tr></table></div>
<script>console.error("boom")</script>
</body></html>
"""


def test_the_checks_catch_a_bad_page(browser, tmp_path):
    """Each check can fail: a page with every fault is caught by each of them."""
    page = tmp_path / "bad.html"
    page.write_text(BAD_PAGE, encoding="utf-8")
    res, errors = _open(browser, page, tmp_path / "bad.png")
    assert any("boom" in e for e in errors), errors
    assert res["scrollWidth"] > WIDTH and res["wide"]
    assert res["broken"] == ["missing"]
    assert res["scrolledTables"] and res["wrappedNumbers"] == ["1.27e-04"]
    assert res["rawMarkdown"] and "system-ui" not in res["styled"]

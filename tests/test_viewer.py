"""The interactive viewer: the page's embedded data, its thinning and size, the `view` command, and the
page itself in a real headless Chromium driven over the DevTools protocol (slider, hover, play,
3-D views, a screenshot, no console errors, no network)."""
import argparse
import base64
import io
import json
import os
import re
import select
import shutil
import subprocess
import tempfile
import threading
import time

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import viewer


@pytest.fixture(scope="module")
def res2d():
    return rt.simulate(rt.scenarios.paper_2d(), 8.0, 0.01, record_every=2)


@pytest.fixture(scope="module")
def res3d():
    return rt.simulate(rt.scenarios.paper_3d(), 4.0, 0.01, record_every=5)


def _read(path) -> str:
    with open(path, encoding="utf-8") as fh:
        return fh.read()


def _blob(page: str, name: str, dtype="<f4") -> np.ndarray:
    m = re.search(rf'<script type="application/octet-stream" id="rt-{name}">([^<]*)</script>', page)
    assert m, f"no blob {name}"
    return np.frombuffer(base64.b64decode(m.group(1)), dtype=dtype)


def _meta(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="rt-meta">(.*?)</script>', page, re.DOTALL)
    return json.loads(m.group(1))


# ---------------------------------------------------------------------------------------------
# Without a browser
# ---------------------------------------------------------------------------------------------

def test_the_page_is_the_packages_html_css_and_js_inlined(res2d, tmp_path):
    import importlib.resources

    assets = importlib.resources.files("regiontrack.viewer")
    html, css, js = ((assets / name).read_text(encoding="utf-8") for name in ("page.html", "page.css", "page.js"))
    page = _read(viewer.to_html(res2d, tmp_path / "v.html", max_frames=10))
    # The style and the script stand whole in the page, inside their elements; nothing is fetched.
    assert f"<style>\n{css.rstrip()}\n</style>" in page and f"<script>\n{js.rstrip()}\n</script>" in page
    assert "%STYLE%" in html and "%SCRIPT%" in html and not re.search(r"%[A-Z]+%", page)
    assert not re.search(r"""(src|href)=["']""", page)  # no external resource
    # The template's text around the places is the page's.
    for part in re.split(r"%[A-Z]+%", html):
        assert part.strip() in page


def test_embedded_data_is_the_run_thinned(res2d, tmp_path):
    path = viewer.to_html(res2d, tmp_path / "v.html", max_frames=100, max_agents=20)
    page = _read(path)
    meta = _meta(page)
    K, N = res2d.x.shape[:2]
    frames = np.unique(np.round(np.linspace(0, K - 1, 100)).astype(int))
    agents = np.unique(np.round(np.linspace(0, N - 1, 20)).astype(int))
    assert (meta["n_frames"], meta["n_drawn"], meta["n_records"], meta["n_agents"]) == (100, 20, K, N)
    np.testing.assert_array_equal(_blob(page, "agents", "<i4"), agents)
    np.testing.assert_array_equal(_blob(page, "t"), res2d.t[frames].astype(np.float32))
    np.testing.assert_array_equal(_blob(page, "x").reshape(100, 20, 2), res2d.x[frames][:, agents].astype(np.float32))
    tau = np.linalg.norm(res2d.tau[frames][:, agents], axis=-1)
    np.testing.assert_allclose(_blob(page, "tau").reshape(100, 20), tau, rtol=1e-6)
    mass_hat = res2d.theta_hat[frames][:, agents, 0]
    np.testing.assert_allclose(_blob(page, "mass_hat").reshape(100, 20), mass_hat, rtol=1e-6)
    # The outline the page draws, x = x_o + A^-1 T, is the region's boundary at every frame.
    A_inv = _blob(page, "A_inv").reshape(100, 2, 2).astype(float)
    x_o = _blob(page, "x_o").reshape(100, 2).astype(float)
    T = _blob(page, "outline").reshape(-1, 2).astype(float)
    T = T[np.isfinite(T).all(axis=1)]
    for k in (0, 50, 99):
        world = x_o[k] + T @ A_inv[k].T
        A, xo = res2d.scenario.region.motion.frame(res2d.t[frames[k]])
        np.testing.assert_allclose(np.linalg.norm((world - xo) @ A.T, axis=1), 4.0, rtol=1e-5)
    # The linked plots use every robot: max |zeta| over all agents, and the page says what it thinned.
    np.testing.assert_allclose(_blob(page, "series_zeta"), res2d.zeta_norm.max(axis=1), rtol=1e-6)
    np.testing.assert_allclose(_blob(page, "series_V"), res2d.lyapunov, rtol=1e-6)
    assert f"100 of {K:,} records" in page and "20 of 49 robots" in page
    assert meta["knots"] == [] or all(0 < k < 8 for k in meta["knots"])


def test_page_is_self_contained(res2d, tmp_path):
    page = _read(viewer.to_html(res2d, tmp_path / "v.html"))
    assert "all 49 robots" in page and f"all {len(res2d.t):,} records" in page
    # No external resource of any kind, and a policy that forbids any request.
    assert not re.search(r'\b(src|href)\s*=\s*["\']?(https?:)?//', page)
    assert "http://" not in page and "https://" not in page
    assert "default-src 'none'" in page


def test_size_of_the_seed_2d_run(tmp_path):
    res = rt.simulate(rt.scenarios.paper_2d(), 40.0, 0.01)  # 4001 records -> 2000 frames
    path = viewer.to_html(res, tmp_path / "seed.html")
    assert os.path.getsize(path) < 5e6
    assert _meta(_read(path))["n_frames"] == 2000


def test_plot_reexports_to_html():
    assert rt.plot.to_html is viewer.to_html


def test_refusals_name_the_argument(res2d, tmp_path):
    with pytest.raises(TypeError, match="res: expected a regiontrack.Result"):
        viewer.to_html({"x": 1}, tmp_path / "a.html")
    with pytest.raises(ValueError, match="max_frames"):
        viewer.to_html(res2d, tmp_path / "a.html", max_frames=1)
    with pytest.raises(TypeError, match="max_agents"):
        viewer.to_html(res2d, tmp_path / "a.html", max_agents=2.5)
    with pytest.raises(IsADirectoryError, match="path"):
        viewer.to_html(res2d, tmp_path)
    bare = rt.simulate(rt.scenarios.paper_2d(), 0.1, 0.01, record=["tau"])
    with pytest.raises(ValueError, match="x recorded"):
        viewer.to_html(bare, tmp_path / "a.html")
    assert not (tmp_path / "a.html").exists()  # a refused call writes nothing


def test_view_command(res2d, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="regiontrack")
    viewer.register_cli(parser.add_subparsers(dest="command"))
    saved = tmp_path / "run.npz"
    res2d.save(saved)
    args = parser.parse_args(["view", str(saved), "--out", str(tmp_path / "v.html"), "--max-frames", "30",
                              "--max-agents", "7"])
    assert args.run(args) == 0
    meta = _meta(_read(tmp_path / "v.html"))
    assert (meta["n_frames"], meta["n_drawn"]) == (30, 7)
    args = parser.parse_args(["view", str(saved)])  # default: beside the result, .html
    assert args.run(args) == 0 and (tmp_path / "run.html").exists()
    (tmp_path / "junk.npz").write_bytes(b"not a result")
    args = parser.parse_args(["view", str(tmp_path / "junk.npz")])
    assert args.run(args) == 2
    assert "junk.npz" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# In a real browser
# ---------------------------------------------------------------------------------------------

def _chromium():
    for name in (os.environ.get("REGIONTRACK_CHROMIUM"), "chromium", "chromium-browser", "google-chrome",
                 "google-chrome-stable"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


class Browser:
    """Headless Chromium over the DevTools protocol: one page, its events kept."""

    def __init__(self, binary: str):
        import websocket  # websocket-client, in the test extras (a missing one fails, it does not skip)

        self.profile = tempfile.mkdtemp(prefix="regiontrack-chromium-")
        self.proc = subprocess.Popen(
            [binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
             "--disable-extensions", "--disable-background-networking", "--remote-debugging-port=0",
             "--remote-allow-origins=*", f"--user-data-dir={self.profile}", "--window-size=1280,900",
             "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.ws = self.drain = None
        try:
            url = self._devtools_url(deadline=time.monotonic() + 60)
            # Keep reading Chromium's log, so a full pipe never blocks it.
            self.drain = threading.Thread(target=self.proc.stderr.read, daemon=True)
            self.drain.start()
            self.ws = websocket.create_connection(url, timeout=60, suppress_origin=True)
            self.next_id = 0
            self.events = []
            target = self.call("Target.createTarget", url="about:blank")["targetId"]
            self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                self.call(f"{domain}.enable", session=True)
            self.call("Emulation.setDeviceMetricsOverride", session=True, width=1280, height=900,
                      deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.close()
            raise

    def _devtools_url(self, deadline: float) -> str:
        # Chromium prints "DevTools listening on ws://..." on stderr once it accepts connections.
        # Raw reads (no file buffer), so select() sees every byte that has not been read yet.
        fd, seen = self.proc.stderr.fileno(), b""
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            chunk = os.read(fd, 65536) if ready else b""
            if not chunk:
                break
            seen += chunk
            m = re.search(rb"DevTools listening on (ws://\S+)", seen)
            if m:
                return m.group(1).decode()
        raise RuntimeError(f"Chromium did not open its DevTools port: {seen.decode(errors='replace')[-2000:]}")

    def call(self, method: str, session: bool = False, **params):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params}
        if session:
            message["sessionId"] = self.session
        self.ws.send(json.dumps(message))
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str):
        while True:
            for i, e in enumerate(self.events):
                if e.get("method") == method:
                    return self.events.pop(i)
            self.events.append(json.loads(self.ws.recv()))

    def js(self, expression: str, await_promise: bool = False):
        r = self.call("Runtime.evaluate", session=True, expression=expression, returnByValue=True,
                      awaitPromise=await_promise)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def open(self, path: str) -> None:
        self.events = [e for e in self.events if e.get("method") not in ("Page.loadEventFired",)]
        self.call("Page.navigate", session=True, url="file://" + os.path.abspath(path))
        self.wait_event("Page.loadEventFired")

    def errors(self):
        """Console errors, uncaught exceptions and log errors seen so far."""
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(p["exceptionDetails"].get("text", "") + str(p["exceptionDetails"].get("exception", "")))
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(str(p.get("args")))
            elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def requests(self):
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]

    def screenshot(self):
        from PIL import Image

        png = base64.b64decode(self.call("Page.captureScreenshot", session=True, format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)

    def mouse(self, kind: str, x: float, y: float, **extra) -> None:
        self.call("Input.dispatchMouseEvent", session=True, type=kind, x=x, y=y, **extra)

    def close(self) -> None:
        try:
            if self.ws is not None:
                self.ws.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            if self.drain is not None:
                self.drain.join(timeout=30)  # the log ends with the process
            self.proc.stderr.close()
            shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    binary = _chromium()
    if binary is None:
        pytest.skip("no Chromium found (install Debian's `chromium`, or set REGIONTRACK_CHROMIUM): "
                    "the viewer's browser tests need it")
    b = Browser(binary)
    yield b
    b.close()


def _canvas_pixels(image, b):
    r = b.js("(function(){var r=document.getElementById('main').getBoundingClientRect();"
             "return [r.left, r.top, r.width, r.height];})()")
    left, top, width, height = (int(round(c)) for c in r)
    return image[top + 2:top + height - 2, left + 2:left + width - 2]


def test_page_plays_in_chromium(browser, res2d, tmp_path):
    b = browser
    frames_t = res2d.t[np.unique(np.round(np.linspace(0, len(res2d.t) - 1, 300)).astype(int))]
    path = viewer.to_html(res2d, tmp_path / "v.html", max_frames=300)
    b.open(path)
    assert b.js("document.body.dataset.ready") == "1"
    s = b.js("regiontrackViewer.state()")
    assert (s["frame"], s["frames"], s["robots"], s["drawnRobots"]) == (0, 300, 49, 49)

    # Move the slider as a user would: set it and fire its input event; the drawn time follows.
    for k in (123, 299, 7):
        b.js(f"(function(){{var s=document.getElementById('slider'); s.value='{k}';"
             f"s.dispatchEvent(new Event('input'));}})()")
        s = b.js("regiontrackViewer.state()")
        assert s["frame"] == k and s["drawnRobots"] == 49
        assert s["time"] == pytest.approx(frames_t[k], abs=1e-5)
        assert b.js("document.getElementById('time').textContent") == f"t = {frames_t[k]:.2f} s"

    # Hover a robot with the real mouse: the tip names it and gives its |tau| at that frame.
    pos = b.js("regiontrackViewer.screenPosition(10)")
    b.mouse("mouseMoved", pos["x"], pos["y"])
    s = b.js("regiontrackViewer.state()")
    assert s["hovered"] == 10 and "robot 10" in s["tip"]
    k_rec = int(np.argmin(np.abs(res2d.t - frames_t[7])))
    tau = float(np.linalg.norm(res2d.tau[k_rec, 10]))
    shown = float(re.search(r"\|\u03c4\| = (\S+) N", s["tip"]).group(1))
    assert shown == pytest.approx(tau, rel=1e-3)
    b.mouse("mouseMoved", 5, 5)

    # A screenshot of the canvas is not blank: robots in red, the region in blue, enough variance.
    img = _canvas_pixels(b.screenshot(), b)
    assert img.std() > 10
    red = (img[..., 0] > 150) & (img[..., 1] < 90) & (img[..., 2] < 90)
    blue = (img[..., 2] > 110) & (img[..., 0] < 80)
    assert red.sum() > 49 and blue.sum() > 100

    # Following the region keeps the swarm (which tracks it) in the middle of the canvas, at the
    # start and at the end; the mouse wheel zooms in about the centre, spreading the robots apart.
    b.js("document.getElementById('follow').click()")
    width = b.js("document.getElementById('main').getBoundingClientRect().width")
    spreads = []
    for k in (0, 299):
        b.js(f"regiontrackViewer.setFrame({k})")
        xy = np.array([[p["x"], p["y"]] for p in b.js("[...Array(49).keys()].map(regiontrackViewer.screenPosition)")])
        middle = b.js("(function(){var r=document.getElementById('main').getBoundingClientRect();"
                      "return [r.left + r.width / 2, r.top + r.height / 2];})()")
        assert np.all(np.abs(xy.mean(axis=0) - middle) < 0.15 * width)
        spreads.append(xy.std(axis=0).sum())
    b.mouse("mouseWheel", middle[0], middle[1], deltaX=0, deltaY=-400)
    assert b.js("regiontrackViewer.state().zoom") > 1.5
    xy = np.array([[p["x"], p["y"]] for p in b.js("[...Array(49).keys()].map(regiontrackViewer.screenPosition)")])
    assert xy.std(axis=0).sum() > 1.5 * spreads[-1]
    b.js("document.getElementById('reset').click(); document.getElementById('follow').click()")

    # Trails on still draws every robot; play advances time (the page's own animation loop).
    b.js("document.getElementById('trail').click()")
    b.js("regiontrackViewer.setFrame(0); document.getElementById('speed').value = '16'; "
         "document.getElementById('play').click()")
    frame = b.js("new Promise(function (done) { (function wait() { var s = regiontrackViewer.state();"
                 " if (s.frame > 0) done(s.frame); else requestAnimationFrame(wait); })(); })", await_promise=True)
    assert frame > 0
    b.js("regiontrackViewer.pause()")
    assert b.js("regiontrackViewer.state().drawnRobots") == 49

    assert b.errors() == []
    assert all(u.startswith(("file://", "data:", "about:")) for u in b.requests()), b.requests()


def test_thinned_page_in_chromium(browser, res2d, tmp_path):
    b = browser
    b.open(viewer.to_html(res2d, tmp_path / "thin.html", max_frames=40, max_agents=9))
    s = b.js("regiontrackViewer.state()")
    assert (s["frames"], s["robots"], s["drawnRobots"]) == (40, 9, 9)
    assert "9 of 49 robots" in b.js("document.getElementById('note').textContent")
    b.js("regiontrackViewer.setFrame(39)")
    assert b.js("regiontrackViewer.state().time") == pytest.approx(res2d.t[-1], abs=1e-5)
    assert b.errors() == []


def test_3d_page_in_chromium(browser, res3d, tmp_path):
    b = browser
    b.open(viewer.to_html(res3d, tmp_path / "v3.html"))
    s = b.js("regiontrackViewer.state()")
    assert s["view"] == "3d" and s["drawnRobots"] == 125
    # Dragging rotates the projection: a robot's screen position moves, all robots stay drawn.
    before = b.js("regiontrackViewer.screenPosition(0)")
    b.mouse("mousePressed", 300, 300, button="left", clickCount=1)
    b.mouse("mouseMoved", 380, 260, button="left")
    b.mouse("mouseReleased", 380, 260, button="left", clickCount=1)
    after = b.js("regiontrackViewer.screenPosition(0)")
    assert abs(after["x"] - before["x"]) + abs(after["y"] - before["y"]) > 3
    assert b.js("regiontrackViewer.state().drawnRobots") == 125
    # The x-y view with the height as colour.
    b.js("regiontrackViewer.setView('xy'); regiontrackViewer.setFrame(regiontrackViewer.state().frames - 1)")
    s = b.js("regiontrackViewer.state()")
    assert s["view"] == "xy" and s["drawnRobots"] == 125
    img = _canvas_pixels(b.screenshot(), b)
    assert img.std() > 10
    assert b.errors() == []

"""An interactive viewer of a run: one self-contained HTML file that plays it in any browser.

    rt.plot.to_html(res, "view.html")          # or regiontrack.viewer.to_html
    regiontrack view run.npz --out view.html   # the same from a saved result

The page needs no network (a Content-Security-Policy forbids any request) and no library: its
JavaScript is written here and inlined; the data is embedded as little-endian float32 in base64.
It shows the robots and the region's outline at time t, a time slider, play/pause and speed, trails,
the hovered robot's index, |tau|, |zeta| and estimates, and linked plots of max |zeta|(t), max |tau|(t)
and V(t) with a cursor at t. A 3-D run is a projection rotated by dragging, or the x-y view with the
height as colour. The outline is drawn in the page from the region's T-space outline (the shapes'
own `outline`, clipped to their intersection) and each frame's x_o(t), A(t)^-1: x = x_o + A^-1 T.
"""
from __future__ import annotations

import argparse
import base64
import html
import json
import math
import os
import sys
from typing import Any

import numpy as np

from . import _validate as v
from ._sampling import evenly
from ._shapes import region_outline
from ._simulation import Result, load

__all__ = ["register_cli", "to_html"]

#: Outline resolution in the page: points per 2-D curve, per 3-D wireframe line, and wireframe lines.
_OUTLINE_POINTS_2D, _OUTLINE_POINTS_3D, _OUTLINE_LINES_3D = 241, 61, 5
#: Samples of each linked time plot (maxima over buckets of records, so peaks survive).
_SERIES_POINTS = 4000


def _b64(array: np.ndarray, dtype: str = "<f4") -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def _bucket_max(t: np.ndarray, values: np.ndarray, points: int):
    """(times, values) with at most `points` samples: each bucket of records gives its largest
    value at that value's time."""
    if len(t) <= points:
        return t, values
    size = int(math.ceil(len(t) / points))
    pad = (-len(t)) % size
    padded = np.concatenate([values, np.full(pad, -np.inf)]).reshape(-1, size)
    at = np.arange(padded.shape[0]) * size + np.argmax(padded, axis=1)
    return t[at], values[at]


def _thinning_text(kept: int, total: int, what: str) -> str:
    if kept == total:
        return f"all {total:,} {what}"
    return f"{kept:,} of {total:,} {what} (evenly spaced, about 1 in {total / kept:.3g})"


#: The data budget of a page (a few MB, which any browser opens at once), and the most one robot costs
#: per frame: its n positions and 5 hover values as float32, base64-encoded (4/3 bytes per byte), 43
#: bytes in 3-D.
_PAGE_BYTES = 4_800_000
_BYTES_PER_ROBOT_FRAME = 44


def _page_data(res, max_frames: int, max_agents: int):
    """(meta, blobs): the JSON metadata and the named base64 arrays the page reads."""
    sc = res.scenario
    n = sc.dim
    K, N = res.x.shape[:2]
    agents = evenly(N, max_agents)
    # A page stays under ~5 MB: each robot costs about _BYTES_PER_ROBOT_FRAME per frame (positions and
    # the hover fields, float32 in base64), so large swarms get fewer frames.
    frames = evenly(K, max(2, min(max_frames, _PAGE_BYTES // (_BYTES_PER_ROBOT_FRAME * len(agents)))))
    t = np.asarray(res.t, float)[frames]
    x = res.x[frames][:, agents]
    A, x_o = sc.region.motion.frame(t)
    A_inv = np.linalg.inv(A)
    points = _OUTLINE_POINTS_2D if n == 2 else _OUTLINE_POINTS_3D
    curves = region_outline(sc.region, n, points, _OUTLINE_LINES_3D)
    # One array, the curves separated by a NaN point: the page lifts the pen there.
    outline = np.concatenate([np.vstack([c, np.full((1, n), np.nan)]) for c in curves])

    # Fixed view bounds: every drawn robot and the outline at every frame.
    world = x_o[:, None, :] + np.einsum("kij,pj->kpi", A_inv, np.nan_to_num(outline))
    world = world[:, np.isfinite(outline).all(axis=1)]
    everything = np.concatenate([x.reshape(-1, n), world.reshape(-1, n)])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    # The half-widths about x_o(t) that hold the robots and the outline at every frame ("follow").
    about = np.concatenate([np.abs(x - x_o[:, None, :]).reshape(-1, n), np.abs(world - x_o[:, None, :]).reshape(-1, n)])
    follow = about.max(axis=0)

    blobs: dict[str, str] = {"t": _b64(t), "x": _b64(x), "A_inv": _b64(A_inv), "x_o": _b64(x_o),
                             "outline": _b64(outline), "agents": _b64(agents, "<i4")}
    hover = []
    if res.tau is not None:
        blobs["tau"] = _b64(np.linalg.norm(res.tau[frames][:, agents], axis=-1))
        hover.append(["tau", "|\u03c4|", "N"])
    if res.zeta is not None:
        blobs["zeta"] = _b64(np.linalg.norm(res.zeta[frames][:, agents], axis=-1))
        hover.append(["zeta", "|\u03b6|", "m/s"])
    if res.theta_hat is not None:
        blobs["mass_hat"] = _b64(res.theta_hat[frames][:, agents, 0])
        blobs["damping_hat"] = _b64(res.theta_hat[frames][:, agents, 1])
        hover += [["mass_hat", "M\u0302", "kg"], ["damping_hat", "\u03b7\u0302", "N s/m"]]
    if res.beta_hat is not None:
        blobs["beta_hat"] = _b64(res.beta_hat[frames][:, agents])
        hover.append(["beta_hat", "\u03b2\u0302", "N"])

    # The linked plots use every record and every robot, not only the drawn ones.
    series = []
    all_t = np.asarray(res.t, float)
    for key, label, unit, values in (
            ("zeta", "max\u1d62 |\u03b6\u1d62|", "m/s", None if res.zeta is None else res.zeta_norm.max(axis=1)),
            ("tau", "max\u1d62 |\u03c4\u1d62|", "N", None if res.tau is None else res.tau_norm.max(axis=1)),
            ("V", "V (Lyapunov)", "", None if res.lyapunov is None else np.asarray(res.lyapunov, float))):
        if values is None:
            continue
        st, sv = _bucket_max(all_t, np.asarray(values, float), _SERIES_POINTS)
        blobs[f"series_{key}_t"], blobs[f"series_{key}"] = _b64(st), _b64(sv)
        series.append([key, label, unit])

    knots = sc.region.motion.knots()
    knots = knots[(knots > all_t[0]) & (knots < all_t[-1])] if len(all_t) else knots
    meta: dict[str, Any] = {
        "title": f"regiontrack: {n}-D, {sc.potential}, N = {N}, t = {all_t[0]:g}\u2013{all_t[-1]:g} s",
        "dim": n, "n_agents": N, "n_drawn": int(len(agents)), "n_records": K, "n_frames": int(len(frames)),
        "hover": hover, "series": series, "knots": [float(k) for k in knots],
        "lo": [float(c) for c in lo], "hi": [float(c) for c in hi], "follow": [float(c) for c in follow],
        "thinning": f"Showing {_thinning_text(len(frames), K, 'records')} and "
                    f"{_thinning_text(len(agents), N, 'robots')}"
                    + ("" if res.complete else "; the run stopped early") + ".",
    }
    return meta, blobs


def to_html(res, path: os.PathLike[str] | str, max_frames: int = 2000, max_agents: int = 20000) -> str:
    """Writes one self-contained HTML page that plays the run `res` (a `Result` with x recorded;
    tau, zeta, theta_hat, beta_hat feed the hover and the linked plots when recorded). Long runs are
    thinned to at most `max_frames` evenly spaced records and `max_agents` robots (evenly spaced by
    index), and to fewer frames when needed to keep the page under about 5 MB; the page says so. Returns the path."""
    if not isinstance(res, Result):
        raise TypeError(f"res: expected a regiontrack.Result, got {type(res).__name__}")
    max_frames = v.count("max_frames", max_frames, minimum=2)
    max_agents = v.count("max_agents", max_agents)
    t = getattr(res, "t", None)
    if getattr(res, "x", None) is None or t is None or len(t) == 0:
        raise ValueError("res: the viewer needs x recorded and at least one record (run with record=None)")
    path = os.fspath(path)
    if os.path.isdir(path):
        raise IsADirectoryError(f"path: expected a file name, got the folder {path!r}")
    meta, blobs = _page_data(res, max_frames, max_agents)
    scripts = "\n".join(f'<script type="application/octet-stream" id="rt-{k}">{b}</script>' for k, b in blobs.items())
    page = (_PAGE.replace("%TITLE%", html.escape(meta["title"]))
                 .replace("%THINNING%", html.escape(meta["thinning"]))
                 .replace("%META%", json.dumps(meta, allow_nan=False).replace("</", "<\\/"))
                 .replace("%DATA%", scripts)
                 .replace("%SCRIPT%", _SCRIPT))
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(page)
    return path


# ---------------------------------------------------------------------------------------------
# The command `regiontrack view`
# ---------------------------------------------------------------------------------------------

def _cli_view(args: argparse.Namespace) -> int:
    out = args.out or os.path.splitext(args.result)[0] + ".html"
    try:
        res = load(args.result)
        to_html(res, out, max_frames=args.max_frames, max_agents=args.max_agents)
    except (OSError, ValueError, TypeError) as exc:
        print(f"regiontrack view: error: {exc}", file=sys.stderr)
        return 2
    size = os.path.getsize(out)
    print(f"wrote {out} ({size / 1e6:.2f} MB): open it in a browser", file=sys.stderr)
    return 0


def register_cli(subparsers) -> None:
    """Adds `regiontrack view RESULT.npz --out view.html [--max-frames F] [--max-agents M]`."""
    p = subparsers.add_parser(
        "view", help="write an interactive HTML viewer of a saved run (RESULT.npz)",
        description="Writes one self-contained HTML page (no network, no library) that plays a run saved with "
                    "Result.save or `regiontrack run --save-result`: robots and region over time, a time slider, "
                    "play/pause, speed, trails, hover details and linked plots of max |zeta|, max |tau| and V.")
    p.add_argument("result", metavar="RESULT.npz", help="a saved run (rt.load reads it)")
    p.add_argument("--out", metavar="HTML", help="the page to write (default: RESULT with .html)")
    p.add_argument("--max-frames", type=int, default=2000, metavar="F",
                   help="at most this many evenly spaced records as frames (default 2000)")
    p.add_argument("--max-agents", type=int, default=20000, metavar="M",
                   help="at most this many robots, evenly spaced by index (default 20000)")
    p.set_defaults(run=_cli_view)


# ---------------------------------------------------------------------------------------------
# The page
# ---------------------------------------------------------------------------------------------

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy"
      content="default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>%TITLE%</title>
<style>
  body { font: 14px/1.35 Georgia, "DejaVu Serif", serif; margin: 12px 16px; color: #222; background: #fff; }
  h1 { font-size: 17px; font-weight: normal; margin: 0 0 2px; }
  #note { color: #555; font-size: 12.5px; margin-bottom: 8px; }
  #wrap { display: flex; gap: 14px; align-items: flex-start; flex-wrap: wrap; }
  #main { border: 1px solid #bbb; cursor: crosshair; }
  #side { display: flex; flex-direction: column; gap: 6px; }
  #side canvas { border: 1px solid #ddd; cursor: pointer; }
  #controls { display: flex; gap: 10px; align-items: center; margin: 8px 0; flex-wrap: wrap; }
  #slider { width: 420px; }
  #time { font-variant-numeric: tabular-nums; min-width: 7.5em; display: inline-block; }
  #tip { position: fixed; pointer-events: none; background: rgba(255,255,255,0.95); border: 1px solid #888;
         padding: 4px 7px; font-size: 12.5px; display: none; white-space: pre; }
  button, select { font: inherit; }
  .legend { font-size: 12.5px; color: #444; }
  .sw { display: inline-block; width: 14px; height: 3px; vertical-align: middle; margin: 0 3px 0 10px; }
  .dot { display: inline-block; width: 8px; height: 8px; border-radius: 50%; vertical-align: middle;
         margin: 0 3px 0 10px; }
</style>
</head>
<body>
<h1>%TITLE%</h1>
<div id="note">%THINNING% The region's outline at t is x = x<sub>o</sub>(t) + A(t)<sup>&minus;1</sup>T over the
base shapes' boundary T. Hover a robot for its values; click or drag a small plot to move in time; the mouse
wheel zooms<span id="dragnote" hidden>, dragging rotates</span>. Keys: space plays or pauses, &larr; &rarr; step.</div>
<div id="controls">
  <button id="play" type="button">&#9654; play</button>
  <label>speed <select id="speed">
    <option value="0.25">0.25&times;</option><option value="0.5">0.5&times;</option>
    <option value="1" selected>1&times;</option><option value="2">2&times;</option>
    <option value="4">4&times;</option><option value="8">8&times;</option><option value="16">16&times;</option>
  </select></label>
  <input id="slider" type="range" min="0" max="0" step="1" value="0" aria-label="time">
  <span id="time">t = 0 s</span>
  <label><input id="trail" type="checkbox"> trails (3 s)</label>
  <label title="keep the region's centre x_o(t) in the middle"><input id="follow" type="checkbox">
    follow the region</label>
  <button id="reset" type="button" title="undo zoom (mouse wheel) and rotation">reset view</button>
  <label id="viewbox" hidden>view <select id="view">
    <option value="3d" selected>3-D (drag to rotate)</option><option value="xy">x&ndash;y, colour = height z</option>
  </select></label>
</div>
<div id="wrap">
  <canvas id="main" width="760" height="520"></canvas>
  <div id="side"></div>
</div>
<div class="legend"><span class="sw" style="background:#1f4e9c"></span>region at t
  <span class="dot" style="background:#c62828"></span>robots
  <span class="sw" style="background:#2e7d32"></span>trails</div>
<div id="tip"></div>
<script type="application/json" id="rt-meta">%META%</script>
%DATA%
<script>
%SCRIPT%
</script>
</body>
</html>
"""

_SCRIPT = r"""
(function () {
  "use strict";
  var meta = JSON.parse(document.getElementById("rt-meta").textContent);
  function bytes(id) {
    var text = document.getElementById("rt-" + id).textContent.trim();
    var bin = atob(text), out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out.buffer;
  }
  function f32(id) { return new Float32Array(bytes(id)); }
  function has(id) { return document.getElementById("rt-" + id) !== null; }

  var n = meta.dim, F = meta.n_frames, M = meta.n_drawn;
  var T = f32("t"), X = f32("x"), AINV = f32("A_inv"), XO = f32("x_o"), OUT = f32("outline");
  var AGENTS = new Int32Array(bytes("agents"));
  var HOVER = meta.hover.map(function (h) { return { key: h[0], label: h[1], unit: h[2], data: f32(h[0]) }; });
  var SERIES = meta.series.map(function (s) {
    return { key: s[0], label: s[1], unit: s[2], t: f32("series_" + s[0] + "_t"), v: f32("series_" + s[0]) };
  });
  var P = OUT.length / n;  // outline points (NaN rows separate the curves)

  var REGION = "#1f4e9c", ROBOT = "#c62828", TRAIL = "rgba(46,125,50,0.55)";
  var main = document.getElementById("main"), ctx = main.getContext("2d");
  var slider = document.getElementById("slider"), timeLabel = document.getElementById("time");
  var playButton = document.getElementById("play"), speedSelect = document.getElementById("speed");
  var trailBox = document.getElementById("trail"), viewSelect = document.getElementById("view");
  var tip = document.getElementById("tip");
  slider.max = String(F - 1);
  if (n === 3) document.getElementById("viewbox").hidden = false;

  var state = { frame: 0, playing: false, simTime: T[0], lastWall: 0, drawn: 0, hovered: -1,
                az: -1.15, el: 0.42, zoom: 1, view: n === 3 ? "3d" : "2d" };
  var followBox = document.getElementById("follow");
  if (n === 3) document.getElementById("dragnote").hidden = false;
  var screenX = new Float32Array(M), screenY = new Float32Array(M);

  // --- canvas sizing (sharp on high-DPI screens) ---
  function sizeCanvas(c, w, h) {
    var r = window.devicePixelRatio || 1;
    c.width = Math.round(w * r); c.height = Math.round(h * r);
    c.style.width = w + "px"; c.style.height = h + "px";
    c.getContext("2d").setTransform(r, 0, 0, r, 0, 0);
  }
  // The canvas takes the run's proportions (2-D and x-y), within limits.
  var W = 760, H = 520;
  if (n === 2) H = Math.round(Math.max(340, Math.min(620, 36 + (W - 36) * (meta.hi[1] - meta.lo[1]) /
                                                                   Math.max(meta.hi[0] - meta.lo[0], 1e-9))));
  sizeCanvas(main, W, H);

  // --- projection: world point -> screen, fixed for 2-D and x-y, following the rotation in 3-D ---
  var lo = meta.lo, hi = meta.hi, center = [], proj = { s: 1, ox: 0, oy: 0, cx: 0, cy: 0 };
  for (var c = 0; c < n; c++) center.push(0.5 * (lo[c] + hi[c]));
  function rotated(px, py, pz) {
    // Turn by az about z, then tilt by el: screen right = (cos az, sin az, 0), up mixes z and depth.
    var a = Math.cos(state.az) * px + Math.sin(state.az) * py;
    var b = -Math.sin(state.az) * px + Math.cos(state.az) * py;
    return [a, Math.cos(state.el) * pz + Math.sin(state.el) * b];
  }
  function planar(p) {  // p: [x, y(, z)] relative to the centre -> [right, up]
    return state.view === "3d" ? rotated(p[0], p[1], p[2]) : [p[0], p[1]];
  }
  function fit() {
    // The view's centre: the middle of everything, or x_o(t) when following the region.
    var xs = [], ys = [], follow = followBox.checked, k0 = state.frame;
    for (var c = 0; c < n; c++) center[c] = follow ? XO[k0 * n + c] : 0.5 * (lo[c] + hi[c]);
    var corners = n === 3 ? 8 : 4;
    for (var k = 0; k < corners; k++) {
      var p = [];
      for (var c2 = 0; c2 < n; c2++) {
        var half = follow ? meta.follow[c2] : 0.5 * (hi[c2] - lo[c2]);
        p.push((k >> c2) & 1 ? half : -half);
      }
      var q = planar(p); xs.push(q[0]); ys.push(q[1]);
    }
    var x0 = Math.min.apply(null, xs), x1 = Math.max.apply(null, xs);
    var y0 = Math.min.apply(null, ys), y1 = Math.max.apply(null, ys);
    var pad = 18;
    proj.s = state.zoom * Math.min((W - 2 * pad) / Math.max(x1 - x0, 1e-9), (H - 2 * pad) / Math.max(y1 - y0, 1e-9));
    proj.ox = W / 2 - proj.s * 0.5 * (x0 + x1); proj.oy = H / 2 + proj.s * 0.5 * (y0 + y1);
  }
  function toScreen(p, out) {
    var q = planar(p);
    out[0] = proj.ox + proj.s * q[0]; out[1] = proj.oy - proj.s * q[1];
  }

  // --- height colour for the x-y view of a 3-D run ---
  var RAMP = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  function heightColor(z) {
    var u = Math.max(0, Math.min(1, (z - lo[2]) / Math.max(hi[2] - lo[2], 1e-12))) * (RAMP.length - 1);
    var i = Math.min(RAMP.length - 2, Math.floor(u)), f = u - i, a = RAMP[i], b = RAMP[i + 1];
    return "rgb(" + Math.round(a[0] + f * (b[0] - a[0])) + "," + Math.round(a[1] + f * (b[1] - a[1])) + "," +
      Math.round(a[2] + f * (b[2] - a[2])) + ")";
  }

  function fmt(v) {
    if (!isFinite(v)) return String(v);
    var a = Math.abs(v);
    return (a !== 0 && (a < 1e-3 || a >= 1e5)) ? v.toExponential(3) : v.toPrecision(4);
  }
  function fmtTime(t) { return "t = " + t.toFixed(2) + " s"; }
  function short(v) { return String(+v.toPrecision(4)); }  // no trailing zeros

  var tmp = [0, 0], pt = [0, 0, 0];
  function agentPoint(k, j) {
    var base = (k * M + j) * n;
    for (var c = 0; c < n; c++) pt[c] = X[base + c] - center[c];
    return pt;
  }

  function drawOutline(k) {
    var A = AINV.subarray(k * n * n, (k + 1) * n * n), xo = XO.subarray(k * n, (k + 1) * n);
    ctx.strokeStyle = REGION;
    ctx.lineWidth = n === 3 ? 0.8 : 1.6;  // a 3-D wireframe stays light
    ctx.globalAlpha = n === 3 ? 0.55 : 1.0;
    ctx.beginPath();
    var pen = false, w = [0, 0, 0];
    for (var p = 0; p < P; p++) {
      var Tp = OUT.subarray(p * n, (p + 1) * n);
      if (isNaN(Tp[0])) { pen = false; continue; }
      for (var r = 0; r < n; r++) {  // x = x_o + A^-1 T
        var s = xo[r];
        for (var c = 0; c < n; c++) s += A[r * n + c] * Tp[c];
        w[r] = s - center[r];
      }
      toScreen(w, tmp);
      if (pen) ctx.lineTo(tmp[0], tmp[1]); else ctx.moveTo(tmp[0], tmp[1]);
      pen = true;
    }
    ctx.stroke();
    ctx.globalAlpha = 1.0;
  }

  function drawTrails(k) {
    var t0 = T[k] - 3.0, k0 = k;
    while (k0 > 0 && T[k0 - 1] >= t0) k0--;
    // At most ~40 points per trail, and ~200k segments in all.
    var stride = Math.max(1, Math.ceil((k - k0) / 40), Math.ceil((k - k0) * M / 200000));
    ctx.strokeStyle = TRAIL; ctx.lineWidth = 1.0;
    ctx.beginPath();
    for (var j = 0; j < M; j++) {
      var first = true;
      for (var q = k0; ; q += stride) {
        if (q > k) q = k;
        toScreen(agentPoint(q, j), tmp);
        if (first) ctx.moveTo(tmp[0], tmp[1]); else ctx.lineTo(tmp[0], tmp[1]);
        first = false;
        if (q === k) break;
      }
    }
    ctx.stroke();
  }

  function drawRobots(k) {
    var radius = M > 2000 ? 1.6 : M > 300 ? 2.4 : 3.4, drawn = 0, xy = n === 3 && state.view === "xy";
    var order = [];
    for (var j = 0; j < M; j++) {
      var p = agentPoint(k, j);
      toScreen(p, tmp);
      screenX[j] = tmp[0]; screenY[j] = tmp[1];
      if (isFinite(tmp[0]) && isFinite(tmp[1])) order.push(j);
    }
    if (xy) order.sort(function (a, b) { return X[(k * M + a) * n + 2] - X[(k * M + b) * n + 2]; });
    ctx.lineWidth = 0.5; ctx.strokeStyle = "#fff";
    for (var i = 0; i < order.length; i++) {
      var j2 = order[i];
      ctx.fillStyle = xy ? heightColor(X[(k * M + j2) * n + 2]) : ROBOT;
      if (M > 5000) { ctx.fillRect(screenX[j2] - radius, screenY[j2] - radius, 2 * radius, 2 * radius); }
      else {
        ctx.beginPath(); ctx.arc(screenX[j2], screenY[j2], radius, 0, 2 * Math.PI); ctx.fill();
        if (M <= 2000) ctx.stroke();
      }
      drawn++;
    }
    if (state.hovered >= 0) {
      ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.arc(screenX[state.hovered], screenY[state.hovered], radius + 3, 0, 2 * Math.PI);
      ctx.stroke();
    }
    return drawn;
  }

  function drawAxes() {
    ctx.fillStyle = "#666"; ctx.font = "12px Georgia, serif";
    if (state.view === "3d") {
      // An axis cross at the lower left: x, y, z directions under the current rotation.
      var names = ["x", "y", "z"], colors = ["#a33", "#3a3", "#33a"], ox = 40, oy = H - 40;
      for (var c = 0; c < 3; c++) {
        var e = [0, 0, 0]; e[c] = 1;
        var q = rotated(e[0], e[1], e[2]);
        ctx.strokeStyle = colors[c]; ctx.lineWidth = 1.5; ctx.beginPath();
        ctx.moveTo(ox, oy); ctx.lineTo(ox + 24 * q[0], oy - 24 * q[1]); ctx.stroke();
        ctx.fillStyle = colors[c]; ctx.fillText(names[c], ox + 30 * q[0] - 3, oy - 30 * q[1] + 4);
      }
      return;
    }
    // A scale bar: a round length near a fifth of the width.
    var target = (W / 5) / proj.s, pow = Math.pow(10, Math.floor(Math.log(target) / Math.LN10));
    var len = [1, 2, 5, 10].map(function (m) { return m * pow; })
      .filter(function (L) { return L <= target; }).pop() || pow;
    ctx.strokeStyle = "#444"; ctx.lineWidth = 1.5; ctx.beginPath();
    ctx.moveTo(20, H - 20); ctx.lineTo(20 + len * proj.s, H - 20); ctx.stroke();
    ctx.fillStyle = "#444"; ctx.fillText(short(len) + " m", 24, H - 26);
    if (n === 3) {  // the height colour scale, beside the scale bar
      var x0 = 60 + W / 5;
      for (var i = 0; i < 120; i++) {
        ctx.fillStyle = heightColor(lo[2] + (hi[2] - lo[2]) * i / 119);
        ctx.fillRect(x0 + i, H - 26, 1.5, 10);
      }
      ctx.fillStyle = "#444";
      ctx.fillText("z: " + short(lo[2]) + " m", x0, H - 32);
      ctx.fillText(short(hi[2]) + " m", x0 + 120 - ctx.measureText(short(hi[2]) + " m").width, H - 32);
    }
  }

  function draw() {
    var k = state.frame;
    if (followBox.checked) fit();
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    if (trailBox.checked) drawTrails(k);
    drawOutline(k);
    state.drawn = drawRobots(k);
    drawAxes();
    ctx.fillStyle = "#222"; ctx.font = "15px Georgia, serif";
    ctx.fillText(fmtTime(T[k]), W - 130, 24);
    timeLabel.textContent = fmtTime(T[k]);
    slider.value = String(k);
    plots.forEach(drawPlot);
    if (state.hovered >= 0) showTip();
  }

  // --- linked plots: log scale, knots dotted, a cursor at t ---
  var plots = SERIES.map(function (s) {
    var c = document.createElement("canvas");
    document.getElementById("side").appendChild(c);
    sizeCanvas(c, 330, 150);
    var positive = Array.prototype.filter.call(s.v, function (v) { return v > 0 && isFinite(v); });
    var top = positive.length ? Math.max.apply(null, positive) : 1;
    var bottom = positive.length ? Math.min.apply(null, positive) : 0.1;
    bottom = Math.max(bottom, top * 1e-9);
    var y1 = Math.ceil(Math.log(top) / Math.LN10 + 1e-9), y0 = Math.floor(Math.log(bottom) / Math.LN10);
    if (y1 <= y0) y1 = y0 + 1;
    var item = { s: s, canvas: c, ctx: c.getContext("2d"), y0: y0, y1: y1, floor: bottom };
    function seek(ev) {
      var r = c.getBoundingClientRect(), u = (ev.clientX - r.left - item.left) / item.width;
      setTime(T[0] + Math.max(0, Math.min(1, u)) * (T[F - 1] - T[0]));
    }
    c.addEventListener("mousedown", function (ev) { item.dragging = true; seek(ev); });
    c.addEventListener("mousemove", function (ev) { if (item.dragging) seek(ev); });
    window.addEventListener("mouseup", function () { item.dragging = false; });
    return item;
  });
  var t0 = T[0], t1 = T[F - 1] > T[0] ? T[F - 1] : T[0] + 1;
  function drawPlot(item) {
    var g = item.ctx, s = item.s, w = 330, h = 150;
    var L = 46, R = 8, TOP = 20, B = 22, pw = w - L - R, ph = h - TOP - B;
    item.left = L; item.width = pw;
    function X_(t) { return L + pw * (t - t0) / (t1 - t0); }
    function Y_(v) {  // data below the axis' bottom sit on it
      var e = Math.max(Math.log(Math.max(v, 1e-300)) / Math.LN10, item.y0);
      return TOP + ph * (item.y1 - e) / (item.y1 - item.y0);
    }
    g.clearRect(0, 0, w, h); g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
    g.font = "11px Georgia, serif"; g.fillStyle = "#333"; g.strokeStyle = "#ddd"; g.lineWidth = 1;
    var step = Math.max(1, Math.ceil((item.y1 - item.y0) / 4));
    for (var e = item.y0; e <= item.y1; e += step) {
      var y = Y_(Math.pow(10, e));
      g.beginPath(); g.moveTo(L, y); g.lineTo(L + pw, y); g.stroke();
      g.fillText("1e" + e, 6, y + 4);
    }
    var tickStep = Math.pow(10, Math.floor(Math.log((t1 - t0) / 2) / Math.LN10));
    if ((t1 - t0) / tickStep > 8) tickStep *= 2;
    if ((t1 - t0) / tickStep > 8) tickStep *= 2.5;
    g.textAlign = "center";
    for (var tt = Math.ceil(t0 / tickStep) * tickStep; tt <= t1 + 1e-9; tt += tickStep) {
      var label = String(+tt.toPrecision(6)) + (tt + tickStep > t1 + 1e-9 ? " s" : "");
      g.fillText(label, Math.min(X_(tt), w - g.measureText(label).width / 2 - 1), h - 7);
    }
    g.textAlign = "left";
    g.strokeStyle = "#999"; g.setLineDash([2, 3]);
    meta.knots.forEach(function (kt) { g.beginPath(); g.moveTo(X_(kt), TOP); g.lineTo(X_(kt), TOP + ph); g.stroke(); });
    g.setLineDash([]);
    g.strokeStyle = "#bbb"; g.strokeRect(L, TOP, pw, ph);
    g.strokeStyle = "#111"; g.lineWidth = 1.1; g.beginPath();
    for (var i = 0; i < s.t.length; i++) {
      var px = X_(s.t[i]), py = Y_(s.v[i]);
      if (i === 0) g.moveTo(px, py); else g.lineTo(px, py);
    }
    g.stroke();
    // cursor at t, and the value there (the last sample at or before t)
    var t = T[state.frame], lo_ = 0, hi_ = s.t.length - 1;
    while (lo_ < hi_) { var mid = (lo_ + hi_ + 1) >> 1; if (s.t[mid] <= t) lo_ = mid; else hi_ = mid - 1; }
    g.strokeStyle = ROBOT; g.lineWidth = 1.2;
    g.beginPath(); g.moveTo(X_(t), TOP); g.lineTo(X_(t), TOP + ph); g.stroke();
    g.fillStyle = "#222"; g.font = "12px Georgia, serif";
    g.fillText(s.label + " = " + fmt(s.v[lo_]) + (s.unit ? " " + s.unit : ""), L, 14);
  }

  // --- hover ---
  var mouse = { x: 0, y: 0 };
  function nearest(mx, my) {
    var best = -1, bestD = 100;  // within 10 px
    for (var j = 0; j < M; j++) {
      var dx = screenX[j] - mx, dy = screenY[j] - my, d = dx * dx + dy * dy;
      if (d < bestD) { bestD = d; best = j; }
    }
    return best;
  }
  function tipText(j) {
    var k = state.frame, lines = ["robot " + AGENTS[j] + "   (" + fmtTime(T[k]) + ")"];
    HOVER.forEach(function (h) { lines.push(h.label + " = " + fmt(h.data[k * M + j]) + " " + h.unit); });
    return lines.join("\n");
  }
  function showTip() {
    tip.textContent = tipText(state.hovered);
    tip.style.display = "block";
    tip.style.left = (mouse.cx + 14) + "px"; tip.style.top = (mouse.cy + 14) + "px";
  }
  var drag = null;
  main.addEventListener("mousemove", function (ev) {
    var r = main.getBoundingClientRect();
    mouse.x = ev.clientX - r.left; mouse.y = ev.clientY - r.top; mouse.cx = ev.clientX; mouse.cy = ev.clientY;
    if (drag && state.view === "3d") {
      state.az = drag.az - (ev.clientX - drag.x) * 0.01;
      state.el = Math.max(-1.5, Math.min(1.5, drag.el + (ev.clientY - drag.y) * 0.01));
      fit(); draw(); return;
    }
    var j = nearest(mouse.x, mouse.y);
    if (j !== state.hovered) { state.hovered = j; draw(); }
    if (j < 0) tip.style.display = "none"; else showTip();
  });
  main.addEventListener("mouseleave", function () { state.hovered = -1; tip.style.display = "none"; draw(); });
  main.addEventListener("mousedown", function (ev) {
    drag = { x: ev.clientX, y: ev.clientY, az: state.az, el: state.el };
  });
  window.addEventListener("mouseup", function () { drag = null; });

  // --- time ---
  function setFrame(k) {
    k = Math.max(0, Math.min(F - 1, Math.round(k)));
    state.frame = k; state.simTime = T[k];
    draw();
  }
  function frameAt(t) {  // the last frame at or before t
    var a = 0, b = F - 1;
    while (a < b) { var m = (a + b + 1) >> 1; if (T[m] <= t) a = m; else b = m - 1; }
    return a;
  }
  function setTime(t) { setFrame(frameAt(t)); }
  function tick(wall) {
    if (!state.playing) return;
    var dt = state.lastWall ? (wall - state.lastWall) / 1000 : 0;
    state.lastWall = wall;
    state.simTime += dt * parseFloat(speedSelect.value);
    if (state.simTime >= T[F - 1]) { state.simTime = T[F - 1]; pause(); }
    state.frame = frameAt(state.simTime);
    draw();
    if (state.playing) requestAnimationFrame(tick);
  }
  function play() {
    if (state.frame >= F - 1) { state.frame = 0; state.simTime = T[0]; }
    state.playing = true; state.lastWall = 0; playButton.innerHTML = "&#10074;&#10074; pause";
    requestAnimationFrame(tick);
  }
  function pause() { state.playing = false; playButton.innerHTML = "&#9654; play"; }
  playButton.addEventListener("click", function () { if (state.playing) pause(); else play(); });
  slider.addEventListener("input", function () { pause(); setFrame(parseInt(slider.value, 10)); });
  trailBox.addEventListener("change", draw);
  followBox.addEventListener("change", function () { fit(); draw(); });
  document.getElementById("reset").addEventListener("click", function () {
    state.zoom = 1; state.az = -1.15; state.el = 0.42; fit(); draw();
  });
  main.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    state.zoom = Math.max(0.2, Math.min(200, state.zoom * Math.exp(-0.0015 * ev.deltaY)));
    fit(); draw();
  }, { passive: false });
  viewSelect.addEventListener("change", function () { state.view = viewSelect.value; fit(); draw(); });
  document.addEventListener("keydown", function (ev) {
    if (ev.key === " ") { ev.preventDefault(); if (state.playing) pause(); else play(); }
    else if (ev.key === "ArrowRight") { pause(); setFrame(state.frame + 1); }
    else if (ev.key === "ArrowLeft") { pause(); setFrame(state.frame - 1); }
  });

  // A small API for scripts and tests.
  window.regiontrackViewer = {
    setFrame: setFrame, setTime: setTime, play: play, pause: pause,
    setView: function (v) { if (n === 3) { state.view = v; viewSelect.value = v; fit(); draw(); } },
    state: function () {
      return { frame: state.frame, time: T[state.frame], drawnRobots: state.drawn, frames: F, robots: M,
               playing: state.playing, view: state.view, zoom: state.zoom, follow: followBox.checked,
               hovered: state.hovered >= 0 ? AGENTS[state.hovered] : null,
               tip: tip.style.display === "block" ? tip.textContent : "" };
    },
    screenPosition: function (j) {  // client coordinates of drawn robot j (0-based among the drawn)
      var r = main.getBoundingClientRect();
      return { x: r.left + screenX[j], y: r.top + screenY[j] };
    }
  };
  fit();
  setFrame(0);
  document.body.setAttribute("data-ready", "1");
})();
"""


def __dir__() -> list:
    # The public names only: the module's imports are not part of its interface.
    return list(__all__)

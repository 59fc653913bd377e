"""An interactive viewer of a run: one self-contained HTML file that plays it in any browser.

    rt.plot.to_html(res, "view.html")          # or regiontrack.viewer.to_html
    regiontrack view run.npz --out view.html   # the same from a saved result

The page needs no network (a Content-Security-Policy forbids any request) and no library: its
HTML, style and script are this package's page.html, page.css and page.js, inlined into one file;
the data is embedded as little-endian float32 in base64.
It shows the robots and the region's outline at time t, a time slider, play/pause and speed, trails,
the hovered robot's index, |tau|, |zeta| and estimates, and linked plots of max |zeta|(t), max |tau|(t)
and V(t) with a cursor at t. A 3-D run is a projection rotated by dragging, or the x-y view with the
height as colour. The outline is drawn in the page from the region's T-space outline (the shapes'
own `outline`, clipped to their intersection) and each frame's x_o(t), A(t)^-1: x = x_o + A^-1 T.
"""
from __future__ import annotations

import argparse
import base64
import functools
import html
import importlib.resources
import json
import math
import os
import sys
from typing import Any

import numpy as np

from .. import _validate as v
from .._sampling import evenly
from .._shapes import region_outline
from .._simulation import Result, load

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
    # The static obstacles' outlines in the world frame, curves separated by a NaN point as above.
    obstacle_curves = [c for o in getattr(sc, "obstacles", ()) for c in o.outline(lines=5)]
    if obstacle_curves:
        blobs["obstacles"] = _b64(np.concatenate([np.vstack([c, np.full((1, n), np.nan)]) for c in obstacle_curves]))
    hover = []
    if res.tau is not None:
        blobs["tau"] = _b64(np.linalg.norm(res.tau[frames][:, agents], axis=-1))
        hover.append(["tau", "|\u03c4|", "N"])
    if res.zeta is not None:
        blobs["zeta"] = _b64(np.linalg.norm(res.zeta[frames][:, agents], axis=-1))
        hover.append(["zeta", "|\u03b6|", "m/s"])
    if res.theta_hat is not None:
        # One hover entry per estimate, by the plant's parameter names (mass, damping, drag, or per
        # axis mass_x, ...); the seed's keep their names mass_hat and damping_hat.
        symbols = {"mass": ("M\u0302", "kg"), "damping": ("\u03b7\u0302", "N s/m"), "drag": ("c\u0302", "kg/m")}
        for k, name in enumerate(res.scenario.parameter_names):
            group, _, axis = name.partition("_")
            symbol, unit = symbols[group]
            blobs[name + "_hat"] = _b64(res.theta_hat[frames][:, agents, k])
            hover.append([name + "_hat", symbol + (f" ({axis})" if axis else ""), unit])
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
    page = (_template().replace("%TITLE%", html.escape(meta["title"]))
                       .replace("%THINNING%", html.escape(meta["thinning"]))
                       .replace("%META%", json.dumps(meta, allow_nan=False).replace("</", "<\\/"))
                       .replace("%DATA%", scripts))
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


@functools.cache
def _template() -> str:
    """The page (page.html, its style page.css and its script page.js, package data beside this
    module) as one HTML text, with the places for the run's title, note, metadata and data."""
    assets = importlib.resources.files(__name__)
    text = {name: (assets / name).read_text(encoding="utf-8").rstrip("\n") for name in ("page.css", "page.js")}
    page = (assets / "page.html").read_text(encoding="utf-8")
    return page.replace("%STYLE%", text["page.css"]).replace("%SCRIPT%", text["page.js"])


def __dir__() -> list:
    # The public names only: the module's imports are not part of its interface.
    return list(__all__)

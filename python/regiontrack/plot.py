"""Figures of a run: the seed's six panels (Appendix C), the Lyapunov function, the safety margins,
the logcosh-vs-quadratic input comparison, a GIF of the moving region and (from `regiontrack.viewer`)
an interactive HTML page. The geometry is the shapes' and the motion's own (`outline`, `constraints`,
`Motion.frame`); this module only draws.

Every function returns a `matplotlib.figure.Figure` that is not registered with pyplot (no global
state, nothing to close): save it with ``fig.savefig(path)``; in Jupyter it displays as a cell's value.
matplotlib is imported only by this module (``rt.plot`` imports it on first use).

    figs = rt.plot.figures(res)                      # name -> Figure
    rt.plot.save_all(res, "out", prefix="2d_")       # writes out/2d_<name>.png, returns the paths
    rt.plot.animate(res, "swarm.gif")                # the swarm and the moving region
    rt.plot.to_html(res, "view.html")                # the run to play in a browser
    with rt.plot.style():                            # any other figure in the same look
        fig = rt.plot.figure((7.5, 5.0))
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
from collections.abc import Iterable, Sequence
from typing import Any, cast

import matplotlib
import numpy as np

if not os.environ.get("MPLBACKEND") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    # No display: render off-screen (a no-op when the backend is already Agg or inline).
    with contextlib.suppress(Exception):
        if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
            matplotlib.use("Agg")

from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ._shapes import boundary, region_outline  # noqa: E402  (the geometry; re-exported)
from .summary import INSIDE_TOLERANCE  # noqa: E402
from .viewer import to_html  # noqa: E402  (the interactive page; `rt.plot.to_html` is the same function)

__all__ = [
    "FIGURES", "STYLE", "animate", "beta_hat", "boundary", "compare_peak_input", "damping_hat", "figure", "figures",
    "inside", "lyapunov", "mass_hat", "min_distance", "nearest_distance", "region_outline", "save_all", "style", "tau",
    "to_html", "trajectories", "violations", "zeta",
]

#: A paper-like look: serif text, thin lines, inward ticks, a light grid.
STYLE: dict[str, Any] = {
    "font.family": "serif",
    "font.serif": ["DejaVu Serif", "Times New Roman", "Times"],
    "mathtext.fontset": "dejavuserif",
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 8.5,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "xtick.top": True,
    "ytick.right": True,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "axes.linewidth": 0.8,
    "lines.linewidth": 0.9,
    "legend.framealpha": 0.9,
    "savefig.dpi": 110,
    "savefig.bbox": "tight",
}

#: Colours: the seed's convention (blue region, red robots, green trajectories) and one per run.
REGION_COLOR = "#1f4e9c"
ROBOT_COLOR = "#c62828"
TRAJECTORY_COLOR = "#2e7d32"
AGENT_CMAP = "viridis"
#: The colormap of time, for figures of a user's own scenario (`trajectories(res, colors="time")`).
TIME_CMAP = "plasma"


def style():
    """The figures' look as a context manager (`matplotlib.rc_context(STYLE)`), for any figure that
    should match them (the sweep's trade-off plot uses it):

        with rt.plot.style():
            fig = rt.plot.figure((7.5, 5.0))
            ...
            fig.savefig(path)
    """
    return matplotlib.rc_context(cast("dict[Any, Any]", STYLE))


def _styled(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with style():
            return fn(*args, **kwargs)
    return wrapper


def figure(figsize=(6.4, 4.0)) -> Figure:
    """A Figure with constrained layout, not registered with pyplot (nothing to close)."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _need(res, *names: str) -> None:
    missing = [n for n in names if getattr(res, n, None) is None]
    if missing:
        raise ValueError(f"result: this figure needs {', '.join(missing)} recorded "
                         "(run with record=None to record every field)")


def _title(res, what: str) -> str:
    sc = res.scenario
    return f"{what}  ({sc.dim}-D, {sc.potential}, N = {sc.n_agents})"


def _agent_colors(n: int):
    cmap = matplotlib.colormaps[AGENT_CMAP]
    return cmap(np.linspace(0.0, 0.92, n)) if n > 1 else cmap([0.3])


def _agent_colorbar(fig, axes, n: int) -> None:
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    cmap = matplotlib.colors.ListedColormap(_agent_colors(max(n, 2)))
    sm = ScalarMappable(norm=Normalize(1, max(n, 2)), cmap=cmap)
    cb = fig.colorbar(sm, ax=axes, pad=0.01, fraction=0.04, aspect=30)
    cb.set_label("agent $i$")
    cb.ax.tick_params(direction="out", right=True, labelsize=8)
    cb.ax.grid(False)


def _decimate(t, values, max_points: int = 1600):
    """(t, values (K, N)) -> (times (M, N), values (M, N)) with M <= max_points: the minimum and
    maximum of each bucket of samples, in time order, so peaks survive the thinning."""
    t = np.asarray(t, float)
    values = np.asarray(values, float)
    K = len(t)
    if K <= max_points:
        return np.repeat(t[:, None], values.shape[1], axis=1), values
    b = int(math.ceil(K / (max_points // 2)))
    pad = (-K) % b
    vv = np.concatenate([values, np.repeat(values[-1:], pad, axis=0)]) if pad else values
    tt = np.concatenate([t, np.repeat(t[-1:], pad)]) if pad else t
    vv = vv.reshape(-1, b, values.shape[1])
    i_min, i_max = np.nanargmin(vv, axis=1), np.nanargmax(vv, axis=1)
    first, second = np.minimum(i_min, i_max), np.maximum(i_min, i_max)
    base = (np.arange(vv.shape[0]) * b)[:, None]
    idx = np.stack([base + first, base + second], axis=1).reshape(-1, values.shape[1])
    idx = np.concatenate([np.zeros((1, values.shape[1]), int), idx, np.full((1, values.shape[1]), K - 1)])
    return tt[idx], np.take_along_axis(np.asarray(values), np.minimum(idx, K - 1), axis=0)


def _per_agent_lines(ax, t, values, colors, **kwargs) -> None:
    """One Line2D per agent (column of `values`), gid "agent"; long runs are thinned to a min/max
    envelope of ~1600 points per line (what a printed figure can show)."""
    tt, vv = _decimate(t, values)
    for i in range(values.shape[1]):
        ax.plot(tt[:, i], vv[:, i], color=colors[i], gid="agent", **kwargs)


def _knots(res) -> np.ndarray:
    knots = res.scenario.region.motion.knots()
    return knots[(knots > res.t[0]) & (knots < res.t[-1])]


def _mark_knots(ax, res, label: bool = True) -> None:
    """Dotted lines at the keyframe knots, where the motion's rates jump, each labelled "knot 15 s"
    at the top of the axes (gid "knot_label"; `label=False` for the lower panels of a stack)."""
    for k in _knots(res):
        ax.axvline(k, color="0.45", lw=0.6, ls=":", gid="knot", zorder=0.5)
        if label:
            ax.annotate(f"knot {k:g} s", xy=(k, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -3),
                        textcoords="offset points", ha="left", va="top", fontsize=7.5, color="0.3", gid="knot_label",
                        bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.75))


def _time_axis(axes, res) -> None:
    """A stack of panels over the run's time (the last one at the bottom): the knots on each
    (labelled on the first), and the time axis's limits and label."""
    for k, ax in enumerate(axes):
        _mark_knots(ax, res, label=k == 0)
    axes[-1].set_xlim(res.t[0], res.t[-1])
    axes[-1].set_xlabel("time $t$ (s)")


def _snapshot_indices(res, times: Sequence[float] | None) -> list[int]:
    wanted = np.linspace(res.t[0], res.t[-1], 5 if res.scenario.dim == 2 else 3) if times is None else times
    return sorted({int(np.argmin(np.abs(res.t - tt))) for tt in wanted})


# ---------------------------------------------------------------------------------------------
# The seed's six panels
# ---------------------------------------------------------------------------------------------

def _snapshot_colors(res, idx: list[int], colors: str):
    """(outline colours, robot colours, colorbar mappable or None) of the snapshots `idx`.
    "snapshot": the seed's convention, blue outlines and red robots, both darker as time goes on,
    so each cluster's shade follows its outline's; "time": one colormap for both, with a colorbar."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    if colors == "snapshot":
        u = np.linspace(0.5, 1.0, len(idx)) if len(idx) > 1 else np.array([0.85])
        return matplotlib.colormaps["Blues"](u), matplotlib.colormaps["Reds"](0.25 + 0.75 * u), None
    if colors != "time":
        raise ValueError(f"colors: expected 'snapshot' or 'time', got {colors!r}")
    norm = Normalize(float(res.t[0]), float(res.t[-1]) if res.t[-1] > res.t[0] else float(res.t[0]) + 1.0)
    # Without the colormap's palest tenth, which would not read on white.
    cmap = matplotlib.colors.ListedColormap(matplotlib.colormaps[TIME_CMAP](np.linspace(0.0, 0.88, 256)))
    shades = cmap(norm(res.t[idx]))
    return shades, shades, ScalarMappable(norm=norm, cmap=cmap)


def _trajectory_handle():
    from matplotlib.lines import Line2D

    return Line2D([], [], color=TRAJECTORY_COLOR, lw=1.0, ls=(0, (1, 1.5)))


def _snapshot_legend(fig, res, idx, outline_colors, robot_colors, ncol: int) -> None:
    """One legend entry per snapshot, its outline and a robot side by side, below the axes."""
    from matplotlib.legend_handler import HandlerTuple
    from matplotlib.lines import Line2D

    handles = [_trajectory_handle()] + [
        (Line2D([], [], color=oc, lw=1.6), Line2D([], [], ls="none", marker="o", ms=4.5, mfc=rc, mec="white", mew=0.3))
        for oc, rc in zip(outline_colors, robot_colors)]
    labels = ["trajectories"] + [f"region and robots at $t = {res.t[k]:g}$ s" for k in idx]
    fig.legend(handles, labels, loc="outside lower center" if fig.get_layout_engine() else "lower center", ncol=ncol,
               frameon=False,
               handler_map={tuple: HandlerTuple(ndivide=None, pad=0.6)}, handlelength=3.2)


#: The colour of the static obstacles (filled in 2-D, a wireframe in 3-D).
OBSTACLE_COLOR = "0.45"


def _draw_obstacles(ax, sc) -> None:
    """The scenario's static obstacles (gid "obstacle", one legend entry "obstacles"): their outlines
    filled in 2-D, their wireframes in 3-D, in the world frame (they do not move with the region)."""
    for o, obstacle in enumerate(getattr(sc, "obstacles", ())):
        label = "obstacles" if o == 0 else None
        for j, curve in enumerate(obstacle.outline(lines=5)):
            if sc.dim == 2:
                ax.fill(curve[:, 0], curve[:, 1], color=OBSTACLE_COLOR, alpha=0.55, lw=0.8, gid="obstacle",
                        label=label if j == 0 else None, zorder=2)
            else:
                ax.plot(curve[:, 0], curve[:, 1], curve[:, 2], color=OBSTACLE_COLOR, lw=0.6, alpha=0.7,
                        gid="obstacle", label=label if j == 0 else None, clip_on=False)


@_styled
def trajectories(res, times: Sequence[float] | None = None, colors: str = "snapshot") -> Figure:
    """Trajectories (green dotted, one line per agent, gid "agent") with the static obstacles (grey,
    gid "obstacle"), the region's boundary (gid "boundary", label "region at t = ... s") and the
    robots (circles, gid "robots") at snapshot
    times (default 0, 10, 20, 30, 40 s for a 40 s 2-D run; three for 3-D), each snapshot labelled
    with its time beside its cluster. colors="snapshot" (the seed's Fig. C1: blue outlines, red
    robots, in shades that darken with time, one legend entry per snapshot) or "time" (outlines and
    robots coloured by one colormap of time, with a colorbar: for regions whose snapshots overlap)."""
    _need(res, "x")
    sc, x = res.scenario, res.x
    idx = _snapshot_indices(res, times)
    outline_colors, robot_colors, mappable = _snapshot_colors(res, idx, colors)
    trajectory_style: dict[str, Any] = dict(color=TRAJECTORY_COLOR, ls=(0, (1, 1.5)), gid="agent")
    ax: Any  # an Axes, or an Axes3D for a 3-D run
    if sc.dim == 2:
        curves = {k: boundary(sc.region, res.t[k], 2) for k in idx}
        pts = np.concatenate([x.reshape(-1, 2)] + [c[np.isfinite(c).all(axis=1)] for cs in curves.values() for c in cs])
        lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
        pad = 0.05 * max(hi - lo)
        lo, hi = lo - pad, hi + pad
        width = 8.0
        height = float(np.clip(width * (hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-9) + 1.3, 3.2, 8.0))
        fig = figure((width, height))
        ax = fig.add_subplot()
        for i in range(sc.n_agents):
            ax.plot(x[:, i, 0], x[:, i, 1], lw=0.6, alpha=0.85, **trajectory_style)
        _draw_obstacles(ax, sc)
        for oc, rc, k in zip(outline_colors, robot_colors, idx):
            for j, curve in enumerate(curves[k]):
                ax.plot(curve[:, 0], curve[:, 1], color=oc, lw=1.5, gid="boundary",
                        label=f"region at $t = {res.t[k]:g}$ s" if j == 0 else None)
            ax.plot(x[k, :, 0], x[k, :, 1], "o", ms=3.4, mfc=rc, mec="white", mew=0.3, gid="robots",
                    label=f"robots at $t = {res.t[k]:g}$ s", zorder=3)
            top = np.concatenate(list(curves[k]) + [x[k]])
            j_top = int(np.nanargmax(top[:, 1]))
            ax.annotate(f"$t = {res.t[k]:g}$ s", xy=(top[j_top, 0], top[j_top, 1]), xytext=(0, 4),
                        textcoords="offset points", ha="center", va="bottom", fontsize=9, color=oc,
                        gid="snapshot_label")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1] + 0.06 * (hi[1] - lo[1]))
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("$x$ (m)")
        ax.set_ylabel("$y$ (m)")
    else:
        # No constrained layout: it would shrink the axes, and a 3-D axes fits its box in a square
        # anyway; the zoom makes the long, flat box fill the width (lines unclipped at the edges).
        fig = Figure(figsize=(8.0, 3.9))
        FigureCanvasAgg(fig)
        ax = fig.add_axes((0.0, 0.1, 1.0, 0.84), projection="3d", computed_zorder=False)
        for i in range(sc.n_agents):
            ax.plot(x[:, i, 0], x[:, i, 1], x[:, i, 2], lw=0.4, alpha=0.45, clip_on=False, **trajectory_style)
        _draw_obstacles(ax, sc)
        for oc, rc, k in zip(outline_colors, robot_colors, idx):
            # A light wireframe: 5 meridians and 3 parallels, so the robots stay visible through it.
            for j, curve in enumerate(boundary(sc.region, res.t[k], 3, lines=5)):
                ax.plot(curve[:, 0], curve[:, 1], curve[:, 2], color=oc, lw=0.55, alpha=0.55, gid="boundary",
                        label=f"region at $t = {res.t[k]:g}$ s" if j == 0 else None, clip_on=False)
            ax.plot(x[k, :, 0], x[k, :, 1], x[k, :, 2], "o", ls="none", ms=2.0, mfc=rc, mec="none", gid="robots",
                    label=f"robots at $t = {res.t[k]:g}$ s", zorder=3, clip_on=False)
            top = np.concatenate([c[np.isfinite(c).all(axis=1)] for c in boundary(sc.region, res.t[k], 3, lines=5)])
            top = top[int(np.argmax(top[:, 2]))]
            ax.text(top[0], top[1], top[2], f"$t = {res.t[k]:g}$ s", color=oc, ha="center", va="bottom", fontsize=9,
                    gid="snapshot_label")
        ax.set_xlabel("$x$ (m)", labelpad=6)
        ax.set_ylabel("$y$ (m)", labelpad=2)
        ax.set_zlabel("$z$ (m)", labelpad=-3)
        from matplotlib.ticker import MaxNLocator

        lo, hi = np.nanmin(x, axis=(0, 1)), np.nanmax(x, axis=(0, 1))
        span = np.maximum(hi - lo, 1e-9)
        with contextlib.suppress(Exception):  # true proportions, but no axis thinner than 1/4 of the longest
            ax.set_box_aspect(np.maximum(span, span.max() / 4.0), zoom=1.6)
        for axis, ticks in ((ax.xaxis, 6), (ax.yaxis, 3), (ax.zaxis, 3)):
            axis.set_major_locator(MaxNLocator(ticks))
            axis.pane.set_alpha(0.25)
        ax.tick_params(labelsize=8, pad=0)
        ax.view_init(elev=18, azim=-72)
    if mappable is None:
        _snapshot_legend(fig, res, idx, outline_colors, robot_colors, ncol=3)
    else:
        fig.legend([_trajectory_handle()], ["trajectories"], loc="outside lower center" if fig.get_layout_engine() else
                   "lower center", frameon=False)
        # Beside the drawn box (an equal-aspect or 3-D box is shorter than the space it is given).
        cb = fig.colorbar(mappable, cax=ax.inset_axes((1.02, 0.0, 0.025, 1.0)))
        cb.set_label("time $t$ (s)")
        cb.ax.grid(False)
    if sc.dim == 2:
        ax.set_title(_title(res, "Trajectories and the time-varying region"))
    else:
        fig.suptitle(_title(res, "Trajectories and the time-varying region"), y=0.93)
    return fig


@_styled
def zeta(res) -> Figure:
    """Top: |zeta_i|(t) = |Delta zeta_i| of every agent (one line per agent, linear, as the seed plots
    it). Bottom: the largest and the mean over agents on a log scale, where convergence shows."""
    _need(res, "zeta")
    fig = figure((6.4, 5.0))
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[1.3, 1])
    z = res.zeta_norm
    colors = _agent_colors(z.shape[1])
    _per_agent_lines(top, res.t, z, colors)
    top.set_ylim(bottom=0.0)
    top.set_ylabel(r"$|\Delta\zeta_i|$ (m/s)")
    top.set_title(_title(res, r"Region and collision term $|\Delta\zeta_i|$"))
    floor = 1e-8
    zmax, zmean = z.max(axis=1), z.mean(axis=1)
    bottom.plot(res.t, np.maximum(zmax, floor), color="k", lw=1.2, gid="zeta_max", label=r"$\max_i |\Delta\zeta_i|$")
    bottom.plot(res.t, np.maximum(zmean, floor), color=REGION_COLOR, lw=1.0, ls="--", gid="zeta_mean",
                label=r"$\frac{1}{N}\sum_i |\Delta\zeta_i|$")
    bottom.set_yscale("log")
    positive = zmean[zmean > 0]
    bottom.set_ylim(max(floor, 0.3 * positive.min()) if positive.size else floor, 2.0 * max(zmax.max(), floor))
    bottom.set_ylabel(r"$|\Delta\zeta|$ (m/s)")
    bottom.legend(loc="upper right")
    _time_axis([top, bottom], res)
    _agent_colorbar(fig, top, z.shape[1])
    return fig


@_styled
def tau(res) -> Figure:
    """The control inputs tau_i(t), one panel per component (one line per agent in each)."""
    _need(res, "tau")
    n = res.scenario.dim
    fig = figure((6.4, 1.9 * n + 0.9))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    colors = _agent_colors(res.tau.shape[1])
    peak = res.tau_norm.max(axis=1)
    typical = float(np.median(peak)) if peak.size else 0.0
    # A spike far above the rest (the quadratic potential's initial phase) would flatten every other
    # detail on a linear axis: switch to symlog, linear within the typical input.
    symlog = typical > 0 and peak.max() > 30.0 * typical
    for c, ax in enumerate(axes):
        _per_agent_lines(ax, res.t, res.tau[:, :, c], colors)
        ax.set_ylabel(rf"$\tau_{{i,{'xyz'[c]}}}$ (N)")
        if symlog:
            ax.set_yscale("symlog", linthresh=10.0 ** math.ceil(math.log10(max(3.0 * typical, 1e-9))))
    _time_axis(axes, res)
    axes[0].set_title(_title(res, r"Control inputs $\tau_i$" + (" (symlog axes)" if symlog else "")))
    _agent_colorbar(fig, list(axes), res.tau.shape[1])
    return fig


def _estimate(res, values, true, ylabel, title, true_label, loc="best") -> Figure:
    return _estimate_panels(res, [(values, true, ylabel, true_label)], title, loc)


def _estimate_panels(res, panels, title, loc="best") -> Figure:
    """One panel per (values (K, N), true value or None, y label, the true line's label), stacked over
    the run's time, one line per agent in each."""
    fig = figure() if len(panels) == 1 else figure((6.4, 1.9 * len(panels) + 0.9))
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    colors = _agent_colors(panels[0][0].shape[1])
    for ax, (values, true, ylabel, true_label) in zip(axes, panels):
        _per_agent_lines(ax, res.t, values, colors)
        if true is not None:
            ax.axhline(true, color="k", ls="--", lw=1.1, gid="true", label=true_label)
            ax.legend(loc=loc)
        ax.set_ylabel(ylabel)
    _time_axis(list(axes), res)
    axes[0].set_title(_title(res, title))
    _agent_colorbar(fig, list(axes), panels[0][0].shape[1])
    return fig


def _uniform(values) -> float | None:
    values = np.asarray(values, float)
    return float(values[0]) if np.allclose(values, values[0]) else None


#: Each parameter group's symbol (LaTeX) and unit, for the estimates' labels.
PARAMETER_SYMBOLS = {"mass": ("M", "kg"), "damping": (r"\eta", "N s/m"), "drag": ("c", "kg/m")}


def parameter_symbol(name: str) -> tuple[str, str]:
    r"""The LaTeX symbol of robot i's parameter `name` (Scenario.parameter_names: "mass", "damping",
    "drag", or per axis "mass_x", ...), without the hat and the dollars, and its unit: ("M_{i}", "kg"),
    (r"\eta_{i,x}", "N s/m"), ..."""
    group, _, axis = name.partition("_")
    symbol, unit = PARAMETER_SYMBOLS[group]
    return f"{symbol}_{{i{',' + axis if axis else ''}}}", unit


def parameter_columns(res, group: str) -> list[tuple[int, str, float | None]]:
    """(column of theta_hat, parameter name, the true value shared by every agent or None) of each
    parameter of `group` ("mass", "damping" or "drag") in the scenario's plant, in theta's order."""
    sc = res.scenario
    theta = sc.theta()
    return [(k, sc.parameter_names[k], _uniform(theta[:, k])) for k in sc.plant.columns(group, sc.dim)]


def _group_panels(res, groups) -> list:
    panels = []
    for group in groups:
        for k, name, true in parameter_columns(res, group):
            symbol, unit = parameter_symbol(name)
            panels.append((res.theta_hat[:, :, k], true, rf"$\hat {symbol}$ ({unit})",
                           f"true ${symbol} = {true or 0:g}$ {unit}"))
    return panels


@_styled
def mass_hat(res) -> Figure:
    """The mass estimates M_hat_i(t) and the true mass (dashed, when all agents share it); per axis,
    one panel per axis (mass_x, mass_y, ...)."""
    _need(res, "theta_hat")
    return _estimate_panels(res, _group_panels(res, ("mass",)), r"Mass estimates $\hat M_i$", loc="center right")


@_styled
def damping_hat(res) -> Figure:
    """The estimates of D(x'): the damping eta_hat_i(t) and, for a plant with drag, the drag
    c_hat_i(t), with their true values (dashed, when all agents share them); per axis, one panel per
    axis (damping_x, ..., drag_x, ...)."""
    _need(res, "theta_hat")
    drag = res.scenario.plant.drag
    title = r"Damping estimates $\hat\eta_i$" + (r" and drag estimates $\hat c_i$" if drag else "")
    return _estimate_panels(res, _group_panels(res, ("damping", "drag") if drag else ("damping",)), title,
                            loc="lower right")


@_styled
def beta_hat(res) -> Figure:
    """The disturbance-bound estimates beta_hat_i(t) and the bound beta = a sqrt(n) (dashed)."""
    _need(res, "beta_hat")
    sc = res.scenario
    a = _uniform(np.abs(sc.disturbance_amplitude))
    bound = None if a is None else a * math.sqrt(sc.dim)
    return _estimate(res, res.beta_hat, bound, r"$\hat\beta_i$ (N)", r"Disturbance-bound estimates $\hat\beta_i$",
                     rf"bound $|\tau_{{d,i}}| \leq a\sqrt{{n}} = {bound or 0:.3g}$ N", loc="lower right")


def violations(res) -> np.ndarray:
    """max_l f_l(T_i(t)) for every record and agent, (K, N), from the recorded positions through
    `Motion.frame` and the shapes' `constraints` (the core records only the largest over agents,
    `res.max_violation`, which figures of the largest value use as recorded)."""
    _need(res, "x")
    sc = res.scenario
    A, x_o = sc.region.motion.frame(res.t)
    T = np.einsum("kij,knj->kni", A, res.x - x_o[:, None, :])
    return np.concatenate([shape.constraints(T) for shape in sc.region.shapes], axis=-1).max(axis=-1)


# ---------------------------------------------------------------------------------------------
# Theorem 1 made visible, and the safety margins
# ---------------------------------------------------------------------------------------------

def _finish_panel(ax, res, ylabel: str, what: str, legend: str) -> None:
    """One panel over the run's time: knots, time axis, its y label, the title and the legend."""
    _time_axis([ax], res)
    ax.set_ylabel(ylabel)
    ax.set_title(_title(res, what))
    ax.legend(loc=legend)


@_styled
def lyapunov(res) -> Figure:
    """The Lyapunov function V(t) (B5), log scale; dotted lines at the keyframe knots, where the
    motion's rates jump (V may jump there and only there)."""
    fig = figure((6.4, 3.6))
    ax = fig.add_subplot()
    V = np.asarray(res.lyapunov, float)
    ax.plot(res.t, np.where(V > 0, V, np.nan), color="k", lw=1.3, gid="lyapunov", label="$V(t)$")
    ax.set_yscale("log")
    # No unit: V (B5) adds energies to parameter errors over adaptation gains, which carry none.
    _finish_panel(ax, res, "$V$", "Lyapunov function $V(t)$", "upper right")
    return fig


@_styled
def nearest_distance(res) -> Figure:
    """The minimum pairwise T-distance against the minimum distance r (and the sensing range R).
    Times at which no pair is within range (recorded as inf) are gaps in the line."""
    sc = res.scenario
    fig = figure((6.4, 3.6))
    ax = fig.add_subplot()
    d = np.asarray(res.nearest_distance, float)
    ax.plot(res.t, np.where(np.isfinite(d), d, np.nan), color="k", lw=1.2, gid="nearest_distance",
            label=r"$\min_{i\neq j} |T_i - T_j|$")
    ax.axhline(sc.min_distance, color=ROBOT_COLOR, ls="--", lw=1.1, gid="r", label=f"$r = {sc.min_distance:g}$ m")
    ax.axhline(sc.sensing_range, color=REGION_COLOR, ls="-.", lw=1.0, gid="R", label=f"$R = {sc.sensing_range:g}$ m")
    ax.set_ylim(0.0, max(1.15 * sc.sensing_range, 1.05 * np.nanmax(np.where(np.isfinite(d), d, np.nan), initial=0.0)))
    _finish_panel(ax, res, "distance in $T$-space (m)", "Minimum pairwise distance", "lower right")
    return fig


@_styled
def inside(res, tolerance: float | None = None) -> Figure:
    """Top: the fraction of agents strictly inside the region (every f_l(T_i) <= 0). Bottom: the
    largest constraint value max_{i,l} f_l(T_i) (symlog) and the summary's tolerance."""
    tol = INSIDE_TOLERANCE if tolerance is None else tolerance
    fig = figure((6.4, 4.6))
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[1, 1.25])
    top.plot(res.t, 100.0 * np.asarray(res.inside_fraction), color=REGION_COLOR, lw=1.3, gid="inside_fraction",
             label=r"strictly inside, $f_l(T_i) \leq 0$")
    if res.x is not None:
        within = (violations(res) <= tol).mean(axis=1)
        top.plot(res.t, 100.0 * within, color=TRAJECTORY_COLOR, lw=1.1, ls="--", gid="inside_tolerance",
                 label=rf"within tolerance, $f_l(T_i) \leq {tol:g}$")
        top.legend(loc="lower right")
    top.set_ylim(-2, 102)
    top.set_ylabel("agents inside (%)")
    top.set_title(_title(res, "Agents inside the region"))
    f = np.asarray(res.max_violation, float)
    bottom.plot(res.t, f, color="k", lw=1.2, gid="max_violation", label=r"$\max_{i,l} f_l(T_i)$")
    bottom.axhline(tol, color=ROBOT_COLOR, ls="--", lw=1.0, gid="tolerance", label=f"tolerance {tol:g}")
    bottom.axhline(0.0, color="0.3", lw=0.6)
    linthresh = max(tol / 10.0, 1e-6)
    bottom.set_yscale("symlog", linthresh=linthresh)
    bottom.set_ylim(min(1.3 * np.nanmin(f), -linthresh), 2.0 * max(np.nanmax(f), tol))
    units = {shape.constraint_unit for shape in res.scenario.region.shapes}
    unit = units.pop() if len(units) == 1 else ""
    bottom.set_ylabel(r"$\max_{i,l} f_l(T_i)$" + (f" ({unit})" if unit else ""))
    bottom.legend(loc="upper right")
    _time_axis([top, bottom], res)
    return fig


#: The figures of one run, in the order `figures` returns them.
FIGURES = {
    "trajectories": trajectories,
    "zeta": zeta,
    "tau": tau,
    "mass_hat": mass_hat,
    "damping_hat": damping_hat,
    "beta_hat": beta_hat,
    "lyapunov": lyapunov,
    "nearest_distance": nearest_distance,
    "inside": inside,
}

#: The name `nearest_distance` had before 0.2.
min_distance = nearest_distance


def figures(res, names: Iterable[str] | None = None) -> dict[str, Figure]:
    """name -> Figure for every figure of `FIGURES` (or the ones named)."""
    names = list(FIGURES) if names is None else list(names)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"names: unknown figure(s) {unknown}; expected some of {list(FIGURES)}")
    return {n: FIGURES[n](res) for n in names}


def save_all(res, folder: os.PathLike[str] | str, prefix: str = "", dpi: int = 110,
             names: Iterable[str] | None = None) -> list[str]:
    """Writes every figure as folder/<prefix><name>.png; returns the paths."""
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    paths = []
    for name in (list(FIGURES) if names is None else list(names)):
        fig = FIGURES[name](res)
        path = os.path.join(folder, f"{prefix}{name}.png")
        with style():
            fig.savefig(path, dpi=dpi)
        paths.append(path)
    return paths


# ---------------------------------------------------------------------------------------------
# The seed's central claim, and the animation
# ---------------------------------------------------------------------------------------------

@_styled
def compare_peak_input(results: dict[str, Any]) -> Figure:
    """The seed's central claim: left, max_i |tau_i|(t) of several runs (e.g. {"logcosh": r1,
    "quadratic": r2}) on a log scale with each run's peak marked; right, the peaks side by side."""
    fig = figure((8.6, 3.6))
    left, right = fig.subplots(1, 2, width_ratios=[2.2, 1])
    palette = ["#1f4e9c", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00"]
    label_y = r"$\mathrm{max}_i\,|\tau_i|$ (N)"
    peaks = []
    for j, (name, res) in enumerate(results.items()):
        _need(res, "tau")
        peak = res.tau_norm.max(axis=1)
        k = int(np.argmax(peak))
        peaks.append(peak[k])
        color = palette[j % len(palette)]
        left.plot(res.t, peak, color=color, lw=1.0, gid="peak_input", label=f"{name} (peak at {res.t[k]:.2g} s)")
        left.plot(res.t[k], peak[k], "v", color=color, ms=6, gid="peak")
        bar = right.bar(j, peak[k], color=color, width=0.65, gid="peak_bar")
        right.bar_label(bar, labels=[f"{peak[k]:.3g} N"], padding=2, fontsize=8.5)
    left.set_yscale("log")
    left.set_xlim(min(r.t[0] for r in results.values()), max(r.t[-1] for r in results.values()))
    left.set_xlabel("time $t$ (s)")
    left.set_ylabel(label_y)
    left.set_title(r"Largest control input over the swarm")
    left.legend(loc="upper right")
    right.set_yscale("log")
    right.set_ylim(0.5 * min(peaks), 3.0 * max(peaks))
    right.set_xticks(range(len(peaks)), [n.replace(", ", ",\n") for n in results], fontsize=8.5)
    right.grid(False, axis="x")
    right.set_ylabel("peak " + label_y)
    right.set_title("Peak over the run")
    return fig


def animate(res, path: os.PathLike[str] | str, fps: int = 15, every: int | None = None,
            dpi: int = 80, trail: float = 3.0, max_frames: int = 120) -> str:
    """Writes a GIF (pillow) of the swarm and the moving region: one frame every `every` records
    (default: at most `max_frames` frames), each agent with a `trail`-second tail. Returns the path."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    _need(res, "x")
    sc, x, t = res.scenario, res.x, res.t
    every = every or max(1, int(math.ceil(len(t) / max_frames)))
    frames = list(range(0, len(t), every))
    if frames[-1] != len(t) - 1:
        frames.append(len(t) - 1)
    three = sc.dim == 3
    with style():
        fig = Figure(figsize=(6.4, 4.2) if not three else (6.0, 5.0))
        FigureCanvasAgg(fig)
        ax: Any = fig.add_subplot(projection="3d") if three else fig.add_subplot()  # Axes3D in 3-D
        # Fixed limits: everything the swarm and the region cover.
        covered = [x.reshape(-1, sc.dim)]
        for k in frames[:: max(1, len(frames) // 12)] + [frames[-1]]:
            covered += [c[np.isfinite(c).all(axis=1)] for c in boundary(sc.region, t[k], sc.dim)]
        pts = np.concatenate(covered)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.04 * (hi - lo).max()
        lo, hi = lo - pad, hi + pad
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel("$x$ (m)")
        ax.set_ylabel("$y$ (m)")
        if three:
            ax.set_zlim(lo[2], hi[2])
            ax.set_zlabel("$z$ (m)")
            with contextlib.suppress(Exception):
                ax.set_box_aspect(hi - lo)
            ax.view_init(elev=24, azim=-62)
            fig.subplots_adjust(left=0.02, right=0.95, bottom=0.05, top=0.93)
        else:
            ax.set_aspect("equal")
            fig.tight_layout()
        step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        n_trail = max(1, int(round(trail / max(step, 1e-12))))
        curves0 = boundary(sc.region, t[0], sc.dim)
        region_lines = [ax.plot(*c.T, color=REGION_COLOR, lw=1.6 if not three else 0.6)[0] for c in curves0]
        (trails,) = ax.plot(*([np.zeros(1)] * sc.dim), color=TRAJECTORY_COLOR, lw=0.7, alpha=0.6)
        (robots,) = ax.plot(*x[0].T, "o", ms=4 if not three else 2.5, mfc=ROBOT_COLOR, mec="white", mew=0.3, ls="none")
        title = ax.set_title("")

        def set_data(line, pts):
            if three:
                line.set_data_3d(*pts.T)
            else:
                line.set_data(*pts.T)

        def draw(k):
            for line, curve in zip(region_lines, boundary(sc.region, t[k], sc.dim)):
                set_data(line, curve)
            seg = x[max(0, k - n_trail):k + 1]  # (L, N, n): all tails as one NaN-separated line
            seg = np.concatenate([seg, np.full((1,) + seg.shape[1:], np.nan)]).transpose(1, 0, 2).reshape(-1, sc.dim)
            set_data(trails, seg)
            set_data(robots, x[k])
            title.set_text(_title(res, f"$t = {t[k]:5.1f}$ s"))
            return region_lines + [trails, robots, title]

        anim = FuncAnimation(fig, draw, frames=frames, blit=False, cache_frame_data=False)
        path = os.fspath(path)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        anim.save(path, writer=PillowWriter(fps=fps), dpi=dpi)
    return path




def __dir__() -> list:
    # The public names only: the module's imports are not part of its interface.
    return list(__all__)

"""`regiontrack swarm`: a large swarm's mission (`rt.scenarios.swarm`) with a progress bar, a summary and
pictures that suit many robots.

    regiontrack swarm --n 100000 --dim 2 --out swarm1e5             # the whole mission, 40c s
    regiontrack swarm --n 100000 --dim 2 --t-end 60 --out swarm1e5  # its first minute
    regiontrack swarm --n 20000 --plant plant.toml --out drag2e4    # another plant ([plant] of the file)

Memory stays O(N) whatever the length: the run is integrated in segments (`Simulation.run` to successive
record times with the same dt continues the run bitwise, as one call would), and each segment's records
are reduced at once to what the pictures need: per record, the order statistics over robots (min, 5th,
50th, 95th percentile, max; numpy's linear interpolation) and the mean of |zeta_i|, |tau_i|, each of
theta_hat_i's parameters (named by the plant: mass_hat, damping_hat for Appendix C's plant; per axis
mass_x_hat, ...; drag_hat) and beta_hat_i, the recorded diagnostics (inside fraction, nearest distance, max violation,
V), the positions of `--sample` robots (evenly spaced by index) and the x-y positions of every robot at
a few snapshot times. Everything is written into --out:

    summary.txt, summary.json   the report (as printed) and its exact numbers, with the run time
    swarm.npz                   the per-record statistics above (NumPy arrays; names in `_write_npz`)
    density.png                 density of robots (x-y; for 3-D the projection) and the region's outline
    zeta_tau.png, estimates.png percentile bands of |zeta|, |tau|, theta_hat's parameters and beta_hat
    safety.png                  the fraction of robots inside and the nearest distance, with r
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any

import numpy as np

from .. import scenarios, summary
from .._core import SimulationError
from .._progress import _PlainProgress, progress_bar
from .._sampling import evenly
from .._shapes import Ball, boundary
from .._signals import describe, exit_status, held, writing
from .options import (
    add_checkpoint_flags,
    add_progress_flags,
    checkpointed_simulation,
    checkpointer_of,
    first_line,
    nonnegative_int,
    positive_float,
    positive_int,
    want_progress,
    write_summary,
)

__all__ = ["register"]

#: The per-agent fields recorded: only what the statistics need.
RECORD = ("x", "tau", "zeta", "theta_hat", "beta_hat")
#: The per-agent quantities whose distribution over robots is kept per record, for Appendix C's plant
#: (`quantities`: another plant's).
QUANTITIES = ("zeta", "tau", "mass_hat", "damping_hat", "beta_hat")
#: The order statistics kept of each: min, 5th, 50th, 95th percentile, max.
PERCENTILES = (0.0, 5.0, 50.0, 95.0, 100.0)
#: The default record interval keeps about this many records (whatever the run's length).
MAX_RECORDS = 400
#: A segment's recording (the full per-agent fields of its records) stays within this many bytes...
SEGMENT_BYTES = 64 * 2**20
#: ... and the run has at least this many segments, so the progress bar moves (segments end on records).
MIN_SEGMENTS = 100
#: Snapshot times of the density figure (evenly spaced records, the first and the last included).
PANELS = 6
#: What the kept statistics may take (the sample's positions dominate): a larger request is refused.
STATISTICS_BUDGET = 2 * 2**30


def record_steps(total_steps: int, record_every: int) -> np.ndarray:
    """The steps a run records: 0, k, 2k, ... and the last (as `Simulation.run` does)."""
    steps = np.arange(0, total_steps + 1, record_every, dtype=np.int64)
    return steps if steps[-1] == total_steps else np.append(steps, total_steps)


def estimate_names(parameter_names) -> list[str]:
    """The kept quantities of theta_hat's parameters: "<name>_hat" for each of the plant's
    (`Scenario.parameter_names`)."""
    return [f"{name}_hat" for name in parameter_names]


def quantities(sc) -> tuple[str, ...]:
    """The per-agent quantities kept for the scenario's plant: QUANTITIES for Appendix C's plant."""
    return ("zeta", "tau", *estimate_names(sc.parameter_names), "beta_hat")


def per_agent(arrays: dict[str, np.ndarray], parameter_names) -> dict[str, np.ndarray]:
    """`quantities` of recorded fields, each (K, N): |zeta_i|, |tau_i|, each column of theta_hat_i (by
    the plant's `parameter_names`), beta_hat_i."""
    out = {"zeta": np.linalg.norm(arrays["zeta"], axis=-1), "tau": np.linalg.norm(arrays["tau"], axis=-1)}
    for k, name in enumerate(estimate_names(parameter_names)):
        out[name] = arrays["theta_hat"][..., k]
    out["beta_hat"] = arrays["beta_hat"]
    return out


class _Kept:
    """What is kept of a run's records: per-record statistics (`add` reduces a segment's records at
    once, numpy over whole arrays), the sampled robots' positions, and every robot's x-y position at
    the snapshot steps and at the latest record."""

    def __init__(self, sample: np.ndarray, snapshot_steps: np.ndarray, parameter_names=("mass", "damping")):
        self.sample = sample
        self.parameter_names = tuple(parameter_names)
        self.snapshot_steps = snapshot_steps
        self.parts: list[dict[str, np.ndarray]] = []
        self.snapshots: dict[int, tuple[float, np.ndarray]] = {}  # step -> (t, x-y positions (N, 2), float32)
        self.latest: tuple[int, float, np.ndarray] | None = None
        self.seconds = 0.0  # time spent reducing

    def add(self, res) -> None:
        if res.t is None or len(res.t) == 0:
            return
        began = time.perf_counter()
        part = {"t": np.array(res.t), "step": np.array(res.step)}
        for name in ("inside_fraction", "nearest_distance", "max_violation", "lyapunov"):
            part[name] = np.array(getattr(res, name))
        for name, values in per_agent({f: getattr(res, f) for f in RECORD}, self.parameter_names).items():
            part[name] = np.percentile(values, PERCENTILES, axis=1).T  # (K, 5)
            part[name + "_mean"] = values.mean(axis=1)
        part["sample_x"] = res.x[:, self.sample].astype(np.float32)
        self.parts.append(part)
        for k in np.flatnonzero(np.isin(res.step, self.snapshot_steps)):
            self.snapshots[int(res.step[k])] = (float(res.t[k]), res.x[k, :, :2].astype(np.float32))
        self.latest = (int(res.step[-1]), float(res.t[-1]), res.x[-1, :, :2].astype(np.float32))
        self.seconds += time.perf_counter() - began

    def arrays(self) -> dict[str, np.ndarray]:
        """The kept statistics, joined over segments: t, step, the diagnostics (K,), each quantity's
        order statistics (K, 5) and mean (K,), sample_x (K, M, dim)."""
        return {k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]}

    def snapshot_list(self) -> list[tuple[float, np.ndarray]]:
        """(t, x-y positions) at the snapshot steps reached, and the latest record if it is none of them
        (a run stopped early shows where it stopped)."""
        found = dict(self.snapshots)
        if self.latest is not None:
            found.setdefault(self.latest[0], self.latest[1:])
        return [found[s] for s in sorted(found)]


# ---------------------------------------------------------------------------------------------------
# The reduced statistics (`_Kept`) in a checkpoint, beside the simulation

def _kept_state(kept) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(JSON, arrays) of what `regiontrack swarm` has kept of the records so far."""
    arrays: dict[str, np.ndarray] = {}
    if kept.parts:
        arrays.update({f"parts.{k}": v for k, v in kept.arrays().items()})
    for step, (_, xy) in kept.snapshots.items():
        arrays[f"snapshot.{step}"] = xy
    extra: dict[str, Any] = {"snapshots": {str(step): t for step, (t, _) in kept.snapshots.items()},
                             "seconds": kept.seconds, "latest": None}
    if kept.latest is not None:
        arrays["latest"] = kept.latest[2]
        extra["latest"] = [kept.latest[0], kept.latest[1]]
    return extra, arrays


def _restore_kept(kept, extra: Mapping[str, Any], arrays: Mapping[str, np.ndarray], where: str) -> None:
    """Puts `_kept_state`'s (JSON, arrays) back into `kept` (a ValueError naming `where` if they do not fit)."""
    try:
        parts = {k[len("parts."):]: v for k, v in arrays.items() if k.startswith("parts.")}
        kept.parts = [parts] if parts else []
        kept.snapshots = {int(step): (float(t), arrays[f"snapshot.{step}"]) for step, t in extra["snapshots"].items()}
        latest = extra["latest"]
        kept.latest = None if latest is None else (int(latest[0]), float(latest[1]), arrays["latest"])
        kept.seconds = float(extra["seconds"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"{where!r}: not a checkpoint of `regiontrack swarm`'s statistics ({exc!r})") from None


def _run(sim, kept: _Kept, segment_steps: list[int], dt: float, record_every: int, t_end: float, bar) -> tuple[
        Any, BaseException | None, float]:
    """Runs `sim` to each segment's end step in turn, reducing every segment's records; returns the last
    segment's Result (its run-wide extremes cover every step so far), the exception that stopped the run
    (a SimulationError, Ctrl-C) or None, and the seconds spent integrating."""
    n_agents = sim.n_agents
    simulated = 0.0
    res: Any = None
    stopped: BaseException | None = None
    for end in segment_steps:
        before = sim.step
        began = time.perf_counter()
        try:
            # The last segment ends at t_end itself, so the core's round(t_end / dt) decides the last step.
            res = sim.run(t_end if end == segment_steps[-1] else end * dt, dt, record_every=record_every,
                          record=RECORD)
        except (SimulationError, KeyboardInterrupt) as exc:
            # What was recorded up to the last good step (and the run-wide extremes so far).
            res = getattr(exc, "result", None) or sim.result()
            if not kept.parts and len(res.t) == 0:
                raise
            stopped = exc
        simulated += time.perf_counter() - began
        # Each segment is reduced and dropped, so that memory does not grow with the run's length.
        with held() as signalled:  # a signal meanwhile stops the run once the segment is kept
            sim.forget_records()
            kept.add(res)
        stopped = stopped or signalled.interrupt
        if bar is not None:
            bar.update(sim.step - before)
            if hasattr(bar, "set_postfix_str") and simulated > 0:
                bar.set_postfix_str(f"{n_agents * sim.step / simulated / 1e6:.3g}M agent-steps/s", refresh=False)
        if stopped is not None:
            break
    return res, stopped, simulated


# ---------------------------------------------------------------------------------------------------
# Progress: tqdm on a terminal when installed (its rate is in steps/s, with an ETA), else whole lines.

class _RatedProgress(_PlainProgress):
    """`_PlainProgress` (whole lines off a terminal) with the rate in steps/s and agent-steps/s and an ETA."""

    def __init__(self, total: int, n_agents: int):
        super().__init__(total, 0, "step", "regiontrack swarm")
        self.n_agents, self.began = n_agents, time.perf_counter()

    def _line(self) -> str:
        elapsed = time.perf_counter() - self.began
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        return (f"{super()._line()}, {rate:.3g} steps/s, {rate * self.n_agents / 1e6:.3g}M agent-steps/s, "
                f"ETA {_clock(eta)}")


def _progress(total: int, n_agents: int):
    """tqdm where `progress_bar` picks it (a terminal, a notebook), else `_RatedProgress`."""
    bar = progress_bar(total, unit="step", desc="regiontrack swarm")
    return _RatedProgress(total, n_agents) if isinstance(bar, _PlainProgress) else bar


def _clock(seconds: float) -> str:
    """m:ss, or h:mm:ss from an hour; "?" when not known."""
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    if seconds >= 3600:
        return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
    return f"{seconds // 60}:{seconds % 60:02d}"


# ---------------------------------------------------------------------------------------------------
# The summary

#: Rows of the summary beyond `regiontrack.summary.LEGEND`'s, and those whose meaning differs here.
LEGEND = {
    "peak_tau": "largest control input |tau_i| over robots and every step (N)",
    "peak_tau_time": "time of that largest input (s)",
    "peak_tau_agent": "the robot with that largest input",
    "nearest_distance": "closest approach of two robots over every step, in T-space (the region's frame) (m)",
    "nearest_distance_time": "time of that closest approach (s)",
    "nearest_pair": "the two robots of that closest approach",
    "worst_violation": "largest constraint value f_l(T_i) over robots and every step (<= 0: always inside)",
    "worst_violation_time": "time of that largest constraint value (s)",
}


def summary_row(sc, stats: dict[str, np.ndarray], res) -> dict[str, Any]:
    """The numbers of `regiontrack.summary.summarize` from the kept statistics (the same definitions),
    with the peaks over every step (`res`'s run-wide extremes) instead of over the recorded steps."""
    t = stats["t"]
    row: dict[str, Any] = {"n_agents": sc.n_agents, "dim": sc.dim, "potential": sc.potential, "t_end": float(t[-1])}
    row.update(peak_tau=res.peak_tau, peak_tau_time=res.peak_tau_time, peak_tau_agent=res.peak_tau_agent)
    zeta_max = stats["zeta"][:, -1]
    # summarize's "at 10 s": the record nearest to 10 s, when the run reached it.
    k10 = int(np.argmin(np.abs(t - 10.0))) if t[-1] >= 10.0 - 1e-9 else None
    row.update(zeta_max_10s=None if k10 is None else float(zeta_max[k10]), zeta_max_final=float(zeta_max[-1]))
    for name in (*estimate_names(sc.parameter_names), "beta_hat"):  # summarize's <parameter>_hat_mean rows
        row[name + "_mean"] = float(stats[name + "_mean"][-1])
    closest = res.closest_distance
    row.update(nearest_distance=None if closest is None or not math.isfinite(closest) else closest,
               nearest_distance_time=res.closest_time, nearest_pair=res.closest_pair)
    row.update(worst_violation=res.worst_violation, worst_violation_time=res.worst_violation_time)
    # Every robot inside (within the tolerance on f) from the record after the last one with a robot outside.
    inside = stats["max_violation"] <= summary.INSIDE_TOLERANCE
    outside = np.flatnonzero(~inside)
    if not inside[-1]:
        row["all_inside_time"] = None
    else:
        row["all_inside_time"] = float(t[outside[-1] + 1]) if outside.size else float(t[0])
    row["final_inside_fraction"] = float(stats["inside_fraction"][-1])
    row["final_max_violation"] = float(stats["max_violation"][-1])
    return row


def _report(title: str, notes: list[str], row: dict[str, Any], res) -> str:
    legend = dict(summary.LEGEND, **LEGEND)
    width = max(len(k) for k in row)
    lines = [title, "=" * len(title), *notes, "", summary.format_table({"swarm": row}), "", "where"]
    lines += [f"  {k.ljust(width)}  {summary.legend_for(k, legend)}" for k in row if summary.legend_for(k, legend)]
    lines += ["", "verdict: " + summary.verdict(row, res)]
    return "\n".join(lines)


def _write_npz(path: str, stats: dict[str, np.ndarray], sample: np.ndarray) -> None:
    """swarm.npz: t, step (K,); inside_fraction, nearest_distance, max_violation, lyapunov (K,) as
    recorded; for q in `quantities` (the plant's), q (K, 5) its order statistics at `percentiles` and q_mean (K,);
    sample_index (M,) and sample_x (K, M, dim) float32, the sampled robots' positions."""
    arrays: dict[str, Any] = dict(stats, percentiles=np.array(PERCENTILES), sample_index=sample)
    np.savez(path, **arrays)


# ---------------------------------------------------------------------------------------------------
# The pictures

def _title(sc, what: str) -> str:
    return f"{what}  ({sc.dim}-D, {sc.potential}, N = {sc.n_agents:,})"


def _outline_xy(region, t: float, dim: int) -> list[np.ndarray]:
    """The region's outline at time t in the x-y plane: its boundary (2-D), or the outline of its x-y
    projection (3-D). The swarm's region is a ball, convex, so that outline is the convex hull of the
    projected boundary: its support points in 720 directions, in angular order."""
    curves = boundary(region, t, dim, points=361, lines=25)
    if dim == 2:
        return curves
    points = np.concatenate([c[np.isfinite(c).all(axis=1), :2] for c in curves])
    angles = np.linspace(0.0, 2.0 * np.pi, 721)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return [points[np.argmax(points @ directions.T, axis=0)]]


def density_figure(sc, snapshots: list[tuple[float, np.ndarray]]):
    """Robots per m^2 (a 2-D histogram of x, y; for 3-D of the x-y projection) at each snapshot, on one
    linear colour scale and one extent, with the region's outline at that time."""
    import matplotlib
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    from .. import plot  # matplotlib, imported when drawing


    outlines = [_outline_xy(sc.region, t, sc.dim) for t, _ in snapshots]
    pts = np.concatenate([xy for _, xy in snapshots] + [c[np.isfinite(c).all(axis=1)] for cs in outlines for c in cs])
    lo, hi = pts.min(axis=0).astype(float), pts.max(axis=0).astype(float)
    pad = 0.04 * max(hi - lo)
    lo, hi = lo - pad, hi + pad
    # Square bins of about 3 lattice spacings (the preset's spacing is 1 m), so about 10 robots per bin where
    # the 2-D swarm is as dense as at the start; in 3-D, the lattice's columns project onto points and finer
    # bins would alias into stripes. Between 12 and 200 bins along the longer side.
    size = float(np.clip(math.sqrt(10.0), max(hi - lo) / 200, max(hi - lo) / 12))
    edges = [np.linspace(lo[a], lo[a] + size * math.ceil((hi[a] - lo[a]) / size), math.ceil((hi[a] - lo[a]) / size) + 1)
             for a in (0, 1)]
    shape = (len(edges[0]) - 1, len(edges[1]) - 1)

    def deposit(xy: np.ndarray) -> np.ndarray:
        """Robots per m^2 in each bin, each robot's unit shared bilinearly among the four bins whose
        centres surround it (cloud-in-cell): a lattice of a few robots per bin then reads as uniform,
        where plain counts alias into stripes of 3 and 4 rows per bin."""
        u = (xy - np.array([edges[0][0], edges[1][0]])) / size - 0.5  # in bins, from the first centre
        base = np.floor(u).astype(np.int64)
        frac = u - base
        density = np.zeros(shape[0] * shape[1])
        for di in (0, 1):
            for dj in (0, 1):
                weight = (frac[:, 0] if di else 1.0 - frac[:, 0]) * (frac[:, 1] if dj else 1.0 - frac[:, 1])
                i = np.clip(base[:, 0] + di, 0, shape[0] - 1)
                j = np.clip(base[:, 1] + dj, 0, shape[1] - 1)
                density += np.bincount(i * shape[1] + j, weights=weight, minlength=density.size)
        return density.reshape(shape) / size ** 2

    densities = [deposit(xy.astype(float)) for _, xy in snapshots]
    top = max(float(d.max()) for d in densities)
    norm = Normalize(0.0, top if top > 0 else 1.0)
    cmap = matplotlib.colors.ListedColormap(matplotlib.colormaps["Reds"](np.linspace(0.15, 0.9, 256)))
    cols = min(3, len(snapshots))
    rows = math.ceil(len(snapshots) / cols)
    aspect = (edges[1][-1] - edges[1][0]) / (edges[0][-1] - edges[0][0])
    panel = 3.0
    fig = plot.figure((panel * cols + 0.9, float(np.clip(panel * aspect, 1.2, 4.0)) * rows + 0.7))
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
    for k, ax in enumerate(axes.flat):
        if k >= len(snapshots):
            ax.set_visible(False)
            continue
        t = snapshots[k][0]
        density = np.ma.masked_equal(densities[k].T, 0.0)  # bins no robot reaches stay white
        ax.pcolormesh(edges[0], edges[1], density, cmap=cmap, norm=norm, rasterized=True, gid="density")
        for j, curve in enumerate(outlines[k]):
            ax.plot(curve[:, 0], curve[:, 1], color=plot.REGION_COLOR, lw=1.1, gid="boundary",
                    label="region" if j == 0 else None)
        ax.set_title(f"$t = {t:.4g}$ s", fontsize=10)
        ax.set_aspect("equal")
        ax.grid(False)
        if k % cols == 0:
            ax.set_ylabel("$y$ (m)")
        if k // cols == rows - 1 or k + cols >= len(snapshots):
            ax.set_xlabel("$x$ (m)")
    ax0 = axes.flat[0]
    ax0.set_xlim(edges[0][0], edges[0][-1])
    ax0.set_ylim(edges[1][0], edges[1][-1])
    cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, shrink=0.9, pad=0.015, aspect=30)
    cb.set_label("robots per m$^2$" + (" (x-y projection)" if sc.dim == 3 else "") + f" (bins of {size:.3g} m)")
    cb.ax.grid(False)
    what = "Density of robots" + (" in the x-y projection" if sc.dim == 3 else "") + ", region's outline in blue"
    fig.suptitle(_title(sc, what))
    return fig


def _bands(ax, t, q: np.ndarray, color, label: str, floor: float = -np.inf) -> None:
    """The distribution over robots per record, q (K, 5) = min, 5th, 50th, 95th percentile, max:
    min - max light, 5 - 95 % darker, the median a line; values below `floor` (a log axis's bottom)
    are drawn on it."""
    q = np.maximum(q, floor)
    ax.fill_between(t, q[:, 0], q[:, 4], color=color, alpha=0.16, lw=0, gid="minmax")
    ax.fill_between(t, q[:, 1], q[:, 3], color=color, alpha=0.42, lw=0, gid="p5_p95")
    ax.plot(t, q[:, 2], color=color, lw=1.2, gid="median")
    ax.set_ylabel(label)


def _band_legend(fig, extra=()) -> None:
    """One legend below the panels for the bands (in grey: every panel uses them alike)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(color="0.45", alpha=0.16, lw=0), Patch(color="0.45", alpha=0.42, lw=0),
               Line2D([], [], color="0.3")]
    labels = ["min - max over robots", "5th - 95th percentile", "median"]
    fig.legend(handles + [h for h, _ in extra], labels + [lab for _, lab in extra], loc="outside lower center",
               ncol=3, frameon=False)


def _finish(axes, sc, t) -> None:
    from .. import plot  # matplotlib, imported when drawing

    knots = SimpleNamespace(scenario=sc, t=t)
    for k, ax in enumerate(axes):
        plot._mark_knots(ax, knots, label=k == 0)
    axes[-1].set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    axes[-1].set_xlabel("time $t$ (s)")


def _log_axis(ax, q: np.ndarray) -> float:
    """Log y for a quantity spanning decades (|zeta| and |tau| decay; |zeta_i| is exactly 0 for a robot
    inside with no neighbour in range), down to half the smallest positive value but at most 8 decades;
    returns that bottom."""
    positive = q[q > 0]
    if positive.size == 0:
        return -np.inf
    top = float(positive.max()) * 1.5
    bottom = max(float(positive.min()) / 2.0, top * 1e-8)
    ax.set_yscale("log")
    ax.set_ylim(bottom, top)
    return bottom


def zeta_tau_figure(sc, stats: dict[str, np.ndarray]):
    """|zeta_i| and |tau_i| over robots: percentile bands over time (log scales)."""
    from .. import plot  # matplotlib, imported when drawing

    t = stats["t"]
    fig = plot.figure((6.6, 5.4))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for ax, name, color, label in ((top, "zeta", plot.ROBOT_COLOR, r"$|\Delta\zeta_i|$ (m/s)"),
                                   (bottom, "tau", plot.REGION_COLOR, r"$|\tau_i|$ (N)")):
        _bands(ax, t, stats[name], color, label, floor=_log_axis(ax, stats[name]))
    top.set_title(_title(sc, r"Distributions over robots of $|\Delta\zeta_i|$ and $|\tau_i|$"))
    _finish([top, bottom], sc, t)
    _band_legend(fig)
    return fig


def estimates_figure(sc, stats: dict[str, np.ndarray]):
    """Each of theta_hat_i's parameters (the plant's, `Scenario.parameter_names`: M_hat_i and eta_hat_i
    for Appendix C's plant; per axis one panel per axis; the drag c_hat_i) and beta_hat_i over robots:
    percentile bands over time, with the true values and the disturbance bound a sqrt(n) (dashed, when
    every robot shares them)."""
    from .. import plot  # matplotlib, imported when drawing

    t = stats["t"]
    theta = sc.theta()
    amplitude = plot._uniform(np.abs(sc.disturbance_amplitude))
    rows = []
    for k, (name, quantity) in enumerate(zip(sc.parameter_names, estimate_names(sc.parameter_names))):
        symbol, unit = plot.parameter_symbol(name)
        truth = plot._uniform(theta[:, k])
        rows.append((quantity, rf"$\hat {symbol}$ ({unit})", truth, f"true ${symbol} = {truth or 0:g}$ {unit}"))
    bound = None if amplitude is None else amplitude * math.sqrt(sc.dim)
    rows.append(("beta_hat", r"$\hat\beta_i$ (N)", bound, rf"bound $a\sqrt{{n}} = {bound or 0:.3g}$ N"))
    fig = plot.figure((6.6, 1.7 * len(rows) + 1.7))
    axes = fig.subplots(len(rows), 1, sharex=True)
    for ax, (name, label, truth, true_label) in zip(axes, rows):
        _bands(ax, t, stats[name], plot.TRAJECTORY_COLOR, label)
        if truth is not None:
            ax.axhline(truth, color="k", ls="--", lw=1.0, gid="true", label=true_label)
            ax.legend(loc="best")
    axes[0].set_title(_title(sc, "Distributions over robots of the estimates"))
    _finish(list(axes), sc, t)
    _band_legend(fig)
    return fig


def safety_figure(sc, stats: dict[str, np.ndarray], row: dict[str, Any]):
    """Top: the fraction of robots strictly inside. Bottom: the nearest pairwise T-distance at each
    record, the run-wide closest approach (over every step), r and R."""
    from .. import plot  # matplotlib, imported when drawing

    t = stats["t"]
    fig = plot.figure((6.6, 4.8))
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(t, 100.0 * stats["inside_fraction"], color=plot.REGION_COLOR, lw=1.3, gid="inside_fraction",
             label=r"strictly inside, $f_l(T_i) \leq 0$")
    top.set_ylim(-2, 102)
    top.set_ylabel("robots inside (%)")
    top.legend(loc="lower right")
    top.set_title(_title(sc, "Robots inside the region, and the nearest pair"))
    d = np.where(np.isfinite(stats["nearest_distance"]), stats["nearest_distance"], np.nan)
    bottom.plot(t, d, color="k", lw=1.2, gid="nearest_distance", label=r"$\min_{i\neq j} |T_i - T_j|$ at the records")
    closest = row.get("nearest_distance")
    if closest is not None and row.get("nearest_distance_time") is not None:
        bottom.plot([row["nearest_distance_time"]], [closest], "v", color="k", ms=6, gid="closest", clip_on=False,
                    zorder=4, label=f"closest over every step: {closest:.3g} m")
    bottom.axhline(sc.min_distance, color=plot.ROBOT_COLOR, ls="--", lw=1.1, gid="r",
                   label=f"$r = {sc.min_distance:g}$ m")
    bottom.axhline(sc.sensing_range, color=plot.REGION_COLOR, ls="-.", lw=1.0, gid="R",
                   label=f"$R = {sc.sensing_range:g}$ m")
    bottom.set_ylim(0.0, 1.2 * max(sc.sensing_range, float(np.nanmax(d, initial=0.0))))
    bottom.set_ylabel("distance in $T$-space (m)")
    bottom.legend(loc="lower right", ncol=2)
    _finish([top, bottom], sc, t)
    return fig


def _pictures(out: str, sc, kept: _Kept, stats, row, dpi: int) -> list[str]:
    from .. import plot  # matplotlib, imported when drawing

    figures = {"density": lambda: density_figure(sc, kept.snapshot_list()),
               "zeta_tau": lambda: zeta_tau_figure(sc, stats),
               "estimates": lambda: estimates_figure(sc, stats),
               "safety": lambda: safety_figure(sc, stats, row)}
    written = []
    for name, make in figures.items():
        path = os.path.join(out, f"{name}.png")
        with plot.style():
            make().savefig(path, dpi=dpi)
        written.append(path)
    return written


# ---------------------------------------------------------------------------------------------------
# The command

def _named(exc: BaseException) -> str:
    """"CollisionError: <the message's first line>"."""
    return f"{type(exc).__name__}: {first_line(exc)}"


def plant_of(path: str):
    """The plant of `--plant FILE`: the file's [plant] table, in the schema of `regiontrack run`'s
    [scenario.plant] (kind = "mass_damper" with per_axis, drag, gravity; or "terrain" with hills and
    gravity). Errors (ValueError, TypeError) name the file, the table and the key."""
    from .. import _validate as v
    from .._toml import load
    from ..plants import plant_from_dict

    place = v.Place(os.fspath(path))
    doc = v.table(place, load(path), ("plant",), required=("plant",))
    return plant_from_dict(doc["plant"], place / "plant")


def _cli_swarm(args: argparse.Namespace) -> int:
    began = time.perf_counter()
    try:
        sc = scenarios.swarm(args.n, args.dim, args.seed)
        plant = None if args.plant is None else plant_of(args.plant)
        if plant is not None:
            sc = sc.replace(plant=plant)
        mission = scenarios.mission_time(args.n, args.dim)
        t_end = mission if args.t_end is None else args.t_end
    except (ValueError, TypeError, MemoryError) as exc:
        print(f"regiontrack swarm: error: {exc}", file=sys.stderr)
        return 2
    # The core's step count, round(t_end / dt) (half away from zero).
    total = int(math.floor(t_end / args.dt + 0.5))
    record_every = args.record_every or max(1, math.ceil(total / MAX_RECORDS))
    records = total // record_every + 1 + (total % record_every != 0)
    sample_size = min(args.sample, sc.n_agents)
    # Per record: the sample's float32 positions, 6 numbers per quantity and 6 more (t, step, diagnostics).
    kept_bytes = records * (sample_size * sc.dim * 4 + (6 * len(quantities(sc)) + 6) * 8)
    if kept_bytes > STATISTICS_BUDGET:
        print(f"regiontrack swarm: error: --sample {args.sample} robots over {records:,} records would keep "
              f"{kept_bytes / 2**30:.1f} GiB; lower --sample or raise --record-every", file=sys.stderr)
        return 2
    steps = record_steps(total, record_every)
    sample = evenly(sc.n_agents, args.sample)
    # x, tau, zeta; theta_hat (p) and beta_hat, float64
    bytes_per_record = sc.n_agents * (3 * sc.dim + len(sc.parameter_names) + 1) * 8
    per_segment = max(1, min(SEGMENT_BYTES // bytes_per_record, math.ceil(len(steps) / MIN_SEGMENTS)))
    segment_steps = [int(s) for s in steps[per_segment::per_segment]]
    if not segment_steps or segment_steps[-1] != total:
        segment_steps.append(total)
    radius = next(shape.radius for shape in sc.region.shapes if isinstance(shape, Ball))  # the preset's one Ball
    scale = mission / 40.0
    print(f"regiontrack swarm: N = {sc.n_agents:,} robots, {sc.dim}-D, Ball(D = {radius:.4g} m), motion slowed "
          f"c = {scale:.4g}-fold (mission 40c = {mission:.5g} s); t_end = {t_end:g} s, dt = {args.dt:g} s, "
          f"{total:,} steps, record every {record_every} ({len(steps):,} records)", file=sys.stderr)
    os.makedirs(args.out, exist_ok=True)
    kept = _Kept(sample, steps[evenly(len(steps), PANELS)], sc.parameter_names)
    identity = {"command": "swarm", "n": args.n, "dim": args.dim, "seed": args.seed,
                **({} if plant is None else {"plant": plant.to_dict()}), "t_end": t_end, "dt": args.dt,
                "record_every": record_every, "sample": args.sample}
    try:
        sim, loaded = checkpointed_simulation(args, "swarm", sc, args.out, identity)
    except (ValueError, TypeError, MemoryError) as exc:
        print(f"regiontrack swarm: error: {exc}", file=sys.stderr)
        return 2
    if loaded is not None:  # --resume: the statistics kept so far, and the segments still to run
        _restore_kept(kept, loaded.extra, loaded.arrays, args.out)
        segment_steps = [s for s in segment_steps if s > sim.step] or [total]
    checkpointer = checkpointer_of(args, sim, args.out, identity, extra=lambda: _kept_state(kept))
    bar = _progress(total, sc.n_agents) if want_progress(args) else None
    try:
        res, stopped, simulated = _run(sim, kept, segment_steps, args.dt, record_every, t_end, bar)
    except (ValueError, TypeError, MemoryError) as exc:  # refused before any step (e.g. the memory budget)
        print(f"regiontrack swarm: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:  # stopped before a state was recorded: nothing to write
        print(f"regiontrack swarm: {_named(exc)}", file=sys.stderr)
        return 1
    finally:
        if bar is not None:
            bar.close()
    writing()  # a signal from here on lets everything below be written
    if checkpointer is not None:  # first: a scheduler's SIGKILL may follow its SIGTERM
        checkpointer.finish("regiontrack swarm", stopped)
    stats = kept.arrays()
    row = summary_row(sc, stats, res)
    done = sim.step
    rate = sc.n_agents * done / simulated if simulated > 0 else None
    meta: dict[str, Any] = {
        "command": "regiontrack " + " ".join(args.argv),
        "n": sc.n_agents, "dim": sc.dim, "seed": args.seed, "plant": sc.plant.to_dict(),
        "parameter_names": list(sc.parameter_names), "radius": radius, "time_scale": scale,
        "mission_time": mission, "t_end": t_end, "dt": args.dt, "steps": done, "record_every": record_every,
        "records": int(len(stats["t"])), "sample": int(sample.size), "complete": stopped is None,
        "stopped": None if stopped is None else _named(stopped),
        "run_seconds": simulated, "agent_steps_per_second": rate,
        "reduce_seconds": kept.seconds,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"}
    _write_npz(os.path.join(args.out, "swarm.npz"), stats, sample)
    written = _pictures(args.out, sc, kept, stats, row, args.dpi)
    meta["seconds"] = round(time.perf_counter() - began, 1)
    notes = [f"{sc.n_agents:,} robots on a jittered lattice (seed {args.seed}) track Ball(D = {radius:.4g} m) "
             f"along the seed's motion slowed c = {scale:.4g}-fold:",
             f"stretch on [0, {15 * scale:.4g}] s, turn on [{15 * scale:.4g}, {30 * scale:.4g}] s, mission 40c = "
             f"{mission:.5g} s. RK4, dt = {args.dt:g} s, t_end = {t_end:g} s, {done:,} steps, record every "
             f"{record_every} step(s); units s, m, kg, N.",
             f"run: {simulated:.1f} s of integration" + (f", {rate / 1e6:.3g}M agent-steps/s" if rate else "") +
             f" (plus {kept.seconds:.1f} s reducing the records); {meta['machine']}."]
    if not sc.plant.is_seed():
        notes.append(f"plant: {sc.plant!r}, theta = [{', '.join(sc.parameter_names)}].")
    if stopped is not None:
        notes.append(f"stopped at t = {row['t_end']:g} s: the numbers are those of the run up to there.")
    text = _report(f"regiontrack swarm: {sc.n_agents:,} robots, {sc.dim}-D", notes, row, res)
    write_summary(args.out, text, {"swarm": row}, meta)
    print(text)
    print(f"wrote {len(written)} figures, swarm.npz, summary.txt and summary.json to {args.out} "
          f"({meta['seconds']:g} s in all)", file=sys.stderr)
    if stopped is not None:
        what = describe(stopped) if isinstance(stopped, KeyboardInterrupt) else _named(stopped)
        print(f"regiontrack swarm: {what}; wrote the partial result (to t = {row['t_end']:g} s) to {args.out}",
              file=sys.stderr)
        return exit_status(stopped) if isinstance(stopped, KeyboardInterrupt) else 1
    return 0


def register(subparsers) -> None:
    """Adds `regiontrack swarm --n N --dim 2|3 [--t-end T] --out DIR [...]` to the CLI's subparsers."""
    p = subparsers.add_parser(
        "swarm", help="a large swarm's mission (rt.scenarios.swarm): progress, summary and density pictures",
        description=(
            "Runs rt.scenarios.swarm(N, dim, seed): N robots on a jittered lattice tracking Ball(D),\n"
            "D = 0.75 N^(1/dim), along the seed's motion slowed c = max(1, D/4)-fold, so that no robot needs\n"
            "more than the seed's speeds (the whole mission is 40c s). Memory stays O(N): the records are\n"
            "reduced to percentiles over robots as the run goes. Writes into DIR: summary.txt, summary.json\n"
            "(with the run time and agent-steps/s), swarm.npz (the per-record statistics), density.png\n"
            "(robots per m^2 and the region at 6 times), zeta_tau.png and estimates.png (percentile bands\n"
            "over time) and safety.png (inside fraction, nearest distance). A run stopped by a collision or\n"
            "a diverging integration (or Ctrl-C, SIGTERM, SIGHUP) writes what it computed up to there and a\n"
            "checkpoint, says why in one line and exits 1 (128 + the signal's number for a signal)."))
    p.add_argument("--n", type=positive_int, required=True, metavar="N", help="number of robots")
    p.add_argument("--dim", type=int, choices=(2, 3), default=2, help="dimension of the space")
    p.add_argument("--t-end", type=positive_float, default=None, metavar="T",
                   help="run length (s) (default: the whole mission, rt.scenarios.mission_time(N, dim))")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--dt", type=positive_float, default=0.01, help="RK4 step (s)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the lattice's jitter")
    p.add_argument("--plant", default=None, metavar="FILE",
                   help="a TOML file whose [plant] table is the robots' plant, as [scenario.plant] of "
                        "`regiontrack run` (default: Appendix C's); the figures show its parameters")
    p.add_argument("--record-every", type=positive_int, default=None, metavar="K",
                   help=f"record every K-th step (default: about {MAX_RECORDS} records over the run)")
    p.add_argument("--sample", type=nonnegative_int, default=20000, metavar="M",
                   help="robots (evenly spaced by index) whose positions at every record go into swarm.npz")
    p.add_argument("--dpi", type=positive_int, default=110, help="PNG resolution")
    add_checkpoint_flags(p)
    add_progress_flags(p)
    p.set_defaults(run=_cli_swarm)

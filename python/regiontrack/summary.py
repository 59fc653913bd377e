"""The numbers a run is judged by: the seed's claims, one row per run."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["INSIDE_TOLERANCE", "LEGEND", "format_table", "legend_for", "report", "summarize", "verdict"]

#: An agent counts as inside for `all_inside_time` when every f_l(T_i) <= this. Agents settle on
#: the boundary where the region force balances their neighbours' repulsion, a hair outside (the
#: region force k_g φ'(f⁺) ∇f vanishes at f = 0, so the balance lies at f > 0): a strict f <= 0 would say
#: "never".
INSIDE_TOLERANCE = 1e-2


def _at_time(result, t: float) -> int | None:
    if result.t is None or len(result.t) == 0 or t > result.t[-1] + 1e-9:
        return None
    return int(np.argmin(np.abs(result.t - t)))


def summarize(result, inside_tolerance: float = INSIDE_TOLERANCE) -> dict[str, Any]:
    """N, peak |tau| and when, max |zeta| at 10 s and at the end, final mean M_hat / eta_hat /
    beta_hat, minimum pairwise T-distance, the time from which every agent stays inside (within
    `inside_tolerance` on f), and the final strict inside fraction. The peak and the minimum distance
    are the run's extremes over every step (`result.peak_tau`, `result.closest_distance`) whatever is
    recorded; for a result without them (an old file) they come from the recorded arrays. The zeta
    rows need zeta recorded (None otherwise)."""
    sc = result.scenario
    out: dict[str, Any] = {"n_agents": sc.n_agents, "dim": sc.dim, "potential": sc.potential,
                           "t_end": float(result.t[-1]) if len(result.t) else 0.0}
    if getattr(result, "peak_tau", None) is not None:
        out.update(peak_tau=float(result.peak_tau), peak_tau_time=float(result.peak_tau_time))
    elif result.tau is not None:
        peak = result.tau_norm.max(axis=1)
        k = int(np.argmax(peak))
        out.update(peak_tau=float(peak[k]), peak_tau_time=float(result.t[k]))
    else:
        out.update(peak_tau=None, peak_tau_time=None)
    if result.zeta is not None:
        zeta = result.zeta_norm.max(axis=1)
        k10 = _at_time(result, 10.0)
        out.update(zeta_max_10s=None if k10 is None else float(zeta[k10]), zeta_max_final=float(zeta[-1]))
    else:
        out.update(zeta_max_10s=None, zeta_max_final=None)
    sc = result.scenario
    # One row per parameter of the plant (Scenario.parameter_names): mass_hat_mean and damping_hat_mean
    # for Appendix C's plant; per axis mass_x_hat_mean, ...; drag_hat_mean.
    for k, name in enumerate(sc.parameter_names):
        out[f"{name}_hat_mean"] = None if result.theta_hat is None else float(result.theta_hat[-1, :, k].mean())
    out["beta_hat_mean"] = None if result.beta_hat is None else float(result.beta_hat[-1].mean())
    finite = result.nearest_distance[np.isfinite(result.nearest_distance)]
    closest = getattr(result, "closest_distance", None)
    if closest is not None:
        out["nearest_distance"] = float(closest)
    else:
        out["nearest_distance"] = float(finite.min()) if finite.size else None
    inside = result.max_violation <= inside_tolerance
    outside = np.flatnonzero(~inside)
    if not inside[-1]:
        out["all_inside_time"] = None
    else:
        out["all_inside_time"] = float(result.t[outside[-1] + 1]) if outside.size else float(result.t[0])
    out["final_inside_fraction"] = float(result.inside_fraction[-1])
    out["final_max_violation"] = float(result.max_violation[-1])
    return out


#: What each row of the summary holds, in plain words with its unit.
LEGEND = {
    "n_agents": "number of robots N",
    "dim": "dimension of the space (2 or 3)",
    "potential": "region potential: logcosh or quadratic",
    "t_end": "simulated time (s)",
    "peak_tau": "largest control input |tau_i| over robots and time (N)",
    "peak_tau_time": "time of that largest input (s)",
    "zeta_max_10s": "largest velocity tracking error |zeta_i| at t = 10 s (m/s)",
    "zeta_max_final": "largest velocity tracking error |zeta_i| at the end (m/s)",
    "beta_hat_mean": "mean estimated disturbance bound beta_hat at the end (N)",
    "nearest_distance": "closest approach of two robots, in T-space (the region's frame) (m)",
    "all_inside_time": f"time from which every robot stays inside, f_l <= {INSIDE_TOLERANCE:g} (s; - = not by the end)",
    "final_inside_fraction": "fraction of robots strictly inside (f_l <= 0) at the end",
    "final_max_violation": "largest constraint value f_l(T_i) at the end (<= 0: all inside)",
    "run_seconds": "wall-clock time of the run (s)",
}


#: Each parameter group's words and unit, for the rows of the estimates (`legend_for`).
_ESTIMATE_WORDS = {"mass": ("mass M_hat", "kg"), "damping": ("damping eta_hat", "N s/m"),
                   "drag": ("drag c_hat", "kg/m")}


def legend_for(key: str, legend: dict[str, str] | None = None) -> str | None:
    """What the summary's row `key` holds (`legend`, default `LEGEND`), the rows of the estimates
    included ("<parameter>_hat_mean" for each of the plant's parameter names), or None."""
    legend = LEGEND if legend is None else legend
    if key in legend:
        return legend[key]
    group, _, axis = key.removesuffix("_hat_mean").partition("_")
    if key.endswith("_hat_mean") and group in _ESTIMATE_WORDS:
        words, unit = _ESTIMATE_WORDS[group]
        return f"mean estimated {words}{f' along {axis}' if axis else ''} at the end ({unit})"
    return None


def format_table(rows: dict[str, dict[str, Any]], legend: bool = False) -> str:
    """A plain-text table of summaries, one column per run; with `legend`, a line under it for
    each row saying what it holds and in which unit (`LEGEND`)."""
    keys = [k for k in next(iter(rows.values())).keys()]
    names = list(rows)

    def cell(value: Any) -> str:
        if value is None:
            return "-"
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    width = max(len(k) for k in keys)
    col = max(12, *(len(n) for n in names))
    lines = [" " * width + "  " + "  ".join(n.rjust(col) for n in names)]
    for k in keys:
        lines.append(k.ljust(width) + "  " + "  ".join(cell(rows[n].get(k)).rjust(col) for n in names))
    if legend:
        lines += ["", "where"] + [f"  {k.ljust(width)}  {legend_for(k)}" for k in keys if legend_for(k)]
    return "\n".join(lines)


def _run_wide(result, name: str, fallback: Any) -> Any:
    """A run-wide number of the result (over every step, when the core provides it), else the
    summary's, which is over the recorded steps."""
    value = getattr(result, name, None) if result is not None else None
    return fallback if value is None else value


def verdict(row: dict[str, Any], result=None) -> str:
    """One line judging a run by the seed's claims, e.g. "all 49 robots inside from 34.6 s; no pair
    closer than 0.875 m; peak input 12.5 N at 0.92 s". `row` is `summarize(result)`; given the
    result, its run-wide peaks (`peak_tau`, `closest_distance`, ...) are used where it has them,
    and a run that stopped early (a collision, Ctrl-C) says so first."""
    n = row["n_agents"]
    complete = result is None or getattr(result, "complete", True)
    stopped = [] if complete else [f"stopped early at t = {row['t_end']:.3g} s"]
    if row.get("all_inside_time") is not None:
        inside = f"all {n} robots inside from {row['all_inside_time']:.3g} s"
    else:
        inside = (f"not all robots inside by t = {row['t_end']:.3g} s ({row['final_inside_fraction']:.0%} inside at "
                  f"the end, largest violation {row['final_max_violation']:.2g})")
    closest = _run_wide(result, "closest_distance", row.get("nearest_distance"))
    if closest is None or closest == float("inf"):
        apart = "no pair ever within sensing range"
    else:
        apart = f"no pair closer than {closest:.3g} m"
    parts = stopped + [inside, apart]
    peak = _run_wide(result, "peak_tau", row.get("peak_tau"))
    if peak is not None:
        when = _run_wide(result, "peak_tau_time", row.get("peak_tau_time"))
        parts.append(f"peak input {peak:.3g} N" + ("" if when is None else f" at {when:.3g} s"))
    return "; ".join(parts)


def report(rows: dict[str, dict[str, Any]], results: dict[str, Any] | None = None, title: str = "",
           notes: Sequence[str] = ()) -> str:
    """A short titled report: the title underlined, `notes` (what was run), the table with its
    legend, and one verdict line per run (`verdict`, with the run-wide peaks of `results` where
    given)."""
    results = results or {}
    lines: list[str] = []
    if title:
        lines += [title, "=" * len(title)]
    lines += list(notes)
    if lines:
        lines.append("")
    lines += [format_table(rows, legend=True), ""]
    for name, row in rows.items():
        prefix = "verdict: " if len(rows) == 1 else f"verdict, {name}: "
        lines.append(prefix + verdict(row, results.get(name)))
    return "\n".join(lines)


def __dir__() -> list:
    # The public names only: the module's imports are not part of its interface.
    return list(__all__)

"""What a number is worth: a scenario run at a sequence of step sizes, each metric's observed order
of convergence and a Richardson estimate of the finest run's discretisation error.

With the three finest steps h1 > h2 > h3 in a constant ratio r = h1 / h2 = h2 / h3 (r = 2 for the
default halving) and a metric m(h) = m0 + c h^p + o(h^p), the changes d1 = |m(h1) - m(h2)| and
d2 = |m(h2) - m(h3)| give

    p_observed = log(d1 / d2) / log(r)          (log2(d1 / d2) when halving)
    error(h3) ~ |m(h3) - m0| ~ d2 / (r^p - 1)    (Richardson; d2 / (2^p - 1) when halving)

both exact for a pure power law. The final state (x, v, theta_hat, beta_hat, delta at t_end) is
studied the same way, with d the largest difference over agents and components between two runs.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from typing import Any, Callable

import numpy as np

from . import _validate as v
from ._scenario import Scenario
from ._simulation import Simulation
from .summary import summarize

__all__ = ["ConvergenceTable", "convergence_study", "richardson"]

#: The final-state fields whose change between runs the study reports.
STATE_FIELDS = ("x", "v", "theta_hat", "beta_hat", "delta")

#: Summary entries that describe the run rather than measure it (they do not depend on dt).
_DESCRIPTIVE = ("n_agents", "dim", "t_end")

#: Row keys the study fills itself; a metric may not take them.
_RESERVED = ("dt", "evaluations", *(f"final_{f}_change" for f in STATE_FIELDS), *(f"final_{f}" for f in STATE_FIELDS))


def richardson(change_coarse: float | None, change_fine: float | None,
               ratio: float = 2.0) -> tuple[float | None, float | None]:
    """(observed order, Richardson error of the finest run) from the changes d1 = |m(h1) - m(h2)|
    and d2 = |m(h2) - m(h3)| of a metric between three runs with h1 / h2 = h2 / h3 = `ratio`:
    p = log(d1 / d2) / log(ratio) and error = d2 / (ratio^p - 1).

    The order is None unless both changes are finite and > 0. The error is None when the order is
    None or p <= 0 (the runs do not converge, so the formula says nothing), except that two zero
    changes (a metric that does not depend on the step) give an error of 0.0."""
    if not (isinstance(ratio, numbers.Real) and math.isfinite(ratio) and ratio > 1.0):
        raise ValueError(f"ratio: expected a finite number > 1 (h1 / h2 of the three finest steps), got {ratio!r}")
    if change_coarse is None or change_fine is None:
        return None, None
    d1, d2 = float(change_coarse), float(change_fine)
    if not (math.isfinite(d1) and math.isfinite(d2)):
        return None, None
    if d1 == 0.0 and d2 == 0.0:
        return None, 0.0
    if d1 <= 0.0 or d2 <= 0.0:
        return None, None
    order = math.log(d1 / d2) / math.log(ratio)
    if order <= 0.0:
        return order, None
    return order, d2 / (ratio**order - 1.0)


class ConvergenceTable:
    """The result of `convergence_study`.

    rows: one dict per step size, coarsest first: "dt", "evaluations" (closed-loop evaluations the run
    made, None when the result does not report them), every metric's value (None where the run gave
    none) and, for each state field f, "final_f_change" = max |f(dt) - f(next finer dt)| at t_end
    (None in the finest row).
    observed_order, richardson_error: metric name (and "final_x", "final_v", ...) -> the observed
    order p and the Richardson error estimate of the finest run, or None where they cannot be
    estimated (see `richardson`).
    ratio: h1 / h2 of the three finest steps the estimates use.
    """

    def __init__(self, scenario: Any, t_end: float, method: str, dts: Sequence[float], ratio: float,
                 metric_names: Sequence[str], rows: list[dict[str, Any]],
                 observed_order: dict[str, float | None], richardson_error: dict[str, float | None]):
        self.scenario = scenario
        self.t_end = t_end
        self.method = method
        self.dts = list(dts)
        self.ratio = ratio
        self.metric_names = list(metric_names)
        self.rows = rows
        self.observed_order = observed_order
        self.richardson_error = richardson_error

    def quantities(self) -> list[str]:
        """The studied quantities, in table order: the metrics, then final_x, final_v, ..."""
        return self.metric_names + [f"final_{f}" for f in STATE_FIELDS]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: method, t_end, dts, ratio, rows, observed_order, richardson_error."""
        return {"method": self.method, "t_end": self.t_end, "dts": list(self.dts), "ratio": self.ratio,
                "rows": [dict(row) for row in self.rows], "observed_order": dict(self.observed_order),
                "richardson_error": dict(self.richardson_error)}

    def to_text(self) -> str:
        """A plain-text table: one line per quantity, one column per dt (for final_f: its change to the
        next finer run), then the observed order and the finest run's Richardson error."""

        def cell(value: Any) -> str:
            if value is None:
                return "-"
            if isinstance(value, numbers.Integral):
                return str(value)
            return f"{float(value):.4g}"

        header = ["quantity", *(f"dt={dt:g}" for dt in self.dts), "order", "error(finest)"]
        lines = []
        for name in self.quantities():
            key = f"{name}_change" if name.startswith("final_") and name[len("final_"):] in STATE_FIELDS else name
            lines.append([name + (" (change)" if key != name else ""), *(cell(row.get(key)) for row in self.rows),
                          cell(self.observed_order.get(name)), cell(self.richardson_error.get(name))])
        evaluations = ["evaluations", *(cell(row.get("evaluations")) for row in self.rows), "", ""]
        table = [header, evaluations, *lines]
        widths = [max(len(line[k]) for line in table) for k in range(len(header))]
        title = (f"convergence study: {self.method}, t_end = {self.t_end:g}, finest dt = {self.dts[-1]:g}, "
                 f"ratio {self.ratio:g}")
        body = ["  ".join(text.ljust(widths[0]) if k == 0 else text.rjust(widths[k]) for k, text in enumerate(line))
                for line in table]
        return "\n".join([title, *body])

    def __repr__(self) -> str:
        return self.to_text()


def _check_dts(dts: Any, t_end: float) -> tuple[list[float], float]:
    """dts as floats: at least 3, positive, finite, strictly decreasing, each dividing t_end into whole
    steps, the three finest in a constant ratio. Returns (dts, ratio)."""
    if isinstance(dts, (str, bytes)) or not hasattr(dts, "__iter__"):
        raise TypeError(f"dts: expected a sequence of at least 3 step sizes, got {v.describe(dts)}")
    values = [v.scalar(f"dts[{k}]", dt, minimum=0.0, strict=True) for k, dt in enumerate(dts)]
    if len(values) < 3:
        raise ValueError(f"dts: expected at least 3 step sizes (the order needs three runs), got {len(values)}")
    for k in range(1, len(values)):
        if not values[k] < values[k - 1]:
            raise ValueError(f"dts: expected strictly decreasing step sizes, got dts[{k - 1}] = {values[k - 1]} "
                             f"then dts[{k}] = {values[k]}")
    for k, dt in enumerate(values):
        steps = t_end / dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(f"dts[{k}]: expected a step dividing t_end = {t_end} into whole steps (so every run "
                             f"ends at t_end), got {dt} (t_end / dt = {steps:.6g})")
    h1, h2, h3 = values[-3:]
    ratio = h1 / h2
    if abs(h2 / h3 - ratio) > 1e-9 * ratio:
        raise ValueError(f"dts: expected the three finest steps in a constant ratio (e.g. halving), got {h1}, {h2}, "
                         f"{h3} (ratios {ratio:.6g} and {h2 / h3:.6g})")
    return values, ratio


def _check_metrics(metrics: Any) -> list[tuple[str, Callable[[Any], Any]]] | None:
    if metrics is None:
        return None
    if not isinstance(metrics, Mapping):
        raise TypeError(f"metrics: expected None or a dict name -> callable(result), got {v.describe(metrics)}")
    items = []
    for name, metric in metrics.items():
        if not isinstance(name, str) or not name:
            raise TypeError(f"metrics: expected non-empty string names, got {v.describe(name)}")
        if name in _RESERVED:
            raise ValueError(f"metrics[{name!r}]: the name is taken by the study's own columns; choose another")
        if not callable(metric):
            raise TypeError(f"metrics[{name!r}]: expected a callable(result), got {type(metric).__name__}")
        items.append((name, metric))
    if not items:
        raise ValueError("metrics: expected at least one metric (or None for the summary's)")
    return items


def _real_or_none(name: str, value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"metrics[{name!r}]: expected the metric to return a real number or None, "
                        f"got {v.describe(value)}")
    return float(value)


def _note_run(exc: BaseException, dt: float) -> None:
    """Notes on `exc` which run failed; the caller re-raises it unchanged otherwise."""
    # Python >= 3.11 shows notes under the message; older versions keep the exception as it was.
    if hasattr(exc, "add_note"):
        exc.add_note(f"convergence_study: in the run at dt = {dt}")


def convergence_study(scenario: Any, t_end: float, dts: Sequence[float] = (0.02, 0.01, 0.005, 0.0025),
                      metrics: Mapping[str, Callable[[Any], Any]] | None = None, method: str = "rk4",
                      **run_kwargs: Any) -> ConvergenceTable:
    """Runs `scenario` to `t_end` at each step size in `dts` (strictly decreasing, at least 3, each
    dividing t_end into whole steps, the three finest in a constant ratio) and returns a
    `ConvergenceTable` of the metrics at each dt, their observed order from the three finest runs and
    a Richardson error estimate of the finest (module docstring for the formulas).

    metrics: None for the numeric entries of `regiontrack.summary.summarize(result)` (except n_agents,
    dim and t_end), or a dict name -> callable(result) returning a real number or None. The final
    state's change between runs is always studied. `method` is passed on to the run only when it is
    not "rk4" (the default integrator); `run_kwargs` (record_every, record, progress, ...) go to
    `Simulation.run` as given. With an error-controlled method dt is the recording grid, not the
    step, so the order in dt says little there.

    A failed run's exception propagates (with a note naming its dt on Python >= 3.11).
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a regiontrack.Scenario, got {type(scenario).__name__}")
    t_end = v.scalar("t_end", t_end, minimum=0.0, strict=True)
    steps, ratio = _check_dts(dts, t_end)
    named = _check_metrics(metrics)
    if not isinstance(method, str) or not method:
        raise TypeError(f"method: expected the name of an integration method, got {v.describe(method)}")
    for name in ("scenario", "t_end", "dt"):
        if name in run_kwargs:
            raise TypeError(f"{name}: given twice (convergence_study sets it for each run); remove it from the "
                            "keyword arguments")
    if method != "rk4":
        run_kwargs = {**run_kwargs, "method": method}

    values: list[dict[str, float | None]] = []
    states: list[dict[str, np.ndarray]] = []
    evaluations: list[int | None] = []
    for dt in steps:
        sim = Simulation(scenario)
        try:
            result = sim.run(t_end, dt, **run_kwargs)
        except Exception as exc:
            _note_run(exc, dt)
            raise
        if named is None:
            measured = {k: val for k, val in summarize(result).items() if k not in _DESCRIPTIVE}
            numeric = {k: (None if val is None else float(val)) for k, val in measured.items()
                       if val is None or (isinstance(val, numbers.Real) and not isinstance(val, (bool, np.bool_)))}
        else:
            numeric = {}
            for name, metric in named:
                try:
                    numeric[name] = _real_or_none(name, metric(result))
                except Exception as exc:
                    _note_run(exc, dt)
                    raise
        values.append(numeric)
        states.append(sim.state())
        count = getattr(result, "evaluations", None)
        evaluations.append(None if count is None else int(count))

    if named is None:
        # A summary entry that is None in every run (e.g. zeta_max_10s before 10 s) measures nothing here.
        names = [k for k in values[0] if any(row.get(k) is not None for row in values)]
    else:
        names = [name for name, _ in named]

    changes = {f: [float(np.max(np.abs(states[k][f] - states[k + 1][f]))) for k in range(len(steps) - 1)]
               for f in STATE_FIELDS}
    rows: list[dict[str, Any]] = []
    for k, dt in enumerate(steps):
        row: dict[str, Any] = {"dt": dt, "evaluations": evaluations[k]}
        row.update({name: values[k].get(name) for name in names})
        row.update({f"final_{f}_change": changes[f][k] if k < len(steps) - 1 else None for f in STATE_FIELDS})
        rows.append(row)

    observed_order: dict[str, float | None] = {}
    richardson_error: dict[str, float | None] = {}
    m1, m2, m3 = (values[k] for k in (-3, -2, -1))
    for name in names:
        a, b, c = m1.get(name), m2.get(name), m3.get(name)
        if a is None or b is None or c is None:
            observed_order[name], richardson_error[name] = None, None
        else:
            observed_order[name], richardson_error[name] = richardson(abs(a - b), abs(b - c), ratio)
    for f in STATE_FIELDS:
        observed_order[f"final_{f}"], richardson_error[f"final_{f}"] = richardson(changes[f][-2], changes[f][-1], ratio)
    return ConvergenceTable(scenario, t_end, method, steps, ratio, names, rows, observed_order, richardson_error)

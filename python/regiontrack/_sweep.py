"""Gain studies: many scenarios on any `concurrent.futures.Executor`, one summary row per run.

`sweep` uses only `Executor.submit` and `Future.result`, so a local process pool (the default), a
`ThreadPoolExecutor`, dask.distributed's `Client.get_executor()` and `mpi4py.futures.MPIPoolExecutor`
all work. Scenarios travel to the workers by pickle, and each worker sends back a small dict, not the
recorded arrays.

The `regiontrack sweep` command runs the seed's trade-off study: a k_s x k_theta grid of the 2-D
experiment, with peak |tau| against the time |zeta| takes to settle below a threshold.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import math
import multiprocessing
import os
import pickle
import sys
import time
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ._progress import progress_bar

__all__ = ["sweep", "run_one", "convergence_time", "default_executor", "SUMMARY_FIELDS", "register_cli"]

#: The per-agent fields `summary.summarize` reads; a sweep records only these unless told otherwise.
SUMMARY_FIELDS = ("tau", "zeta", "theta_hat", "beta_hat")

Metrics = Union[None, Mapping[str, Callable[[Any], Any]], Sequence[Callable[[Any], Any]]]


class convergence_time:
    """A metric: the first recorded time after which max_i |zeta_i| stays below `threshold`, or None
    when it is still at or above the threshold at the last record. With `until`, only records at
    t <= until count (e.g. until=15 for the seed's first, stretching phase; its motion's knots at 15 s
    and 30 s kick |zeta| up again). Needs zeta recorded; its resolution is the recording interval
    (record_every * dt).

    An instance is a plain picklable object (it travels to process-pool workers); its `__name__` is
    "convergence_time", the column it fills in a sweep given a list of metrics.
    """

    __name__ = "convergence_time"

    def __init__(self, threshold: float = 0.05, until: Optional[float] = None):
        threshold = float(threshold)
        if not threshold > 0 or not math.isfinite(threshold):
            raise ValueError(f"threshold: expected a finite number > 0, got {threshold}")
        if until is not None:
            until = float(until)
            if not math.isfinite(until):
                raise ValueError(f"until: expected a finite time, got {until}")
        self.threshold = threshold
        self.until = until

    def __call__(self, result) -> Optional[float]:
        if result.zeta is None:
            raise ValueError("convergence_time: needs zeta recorded (record=(..., 'zeta'))")
        t = result.t
        zeta = result.zeta_norm.max(axis=1)
        if self.until is not None:
            keep = t <= self.until + 1e-9
            t, zeta = t[keep], zeta[keep]
        if zeta.size == 0:
            return None
        above = np.flatnonzero(~(zeta < self.threshold))  # NaN counts as above
        if above.size == 0:
            return float(t[0])
        if above[-1] == len(zeta) - 1:
            return None
        return float(t[above[-1] + 1])

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, convergence_time) and (other.threshold, other.until) == (self.threshold, self.until)

    def __repr__(self) -> str:
        return f"convergence_time({self.threshold}" + ("" if self.until is None else f", until={self.until}") + ")"


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def run_one(scenario, t_end: float, dt: float, record_every: int,
            metrics: Sequence[Tuple[str, Callable[[Any], Any]]] = (),
            record: Sequence[str] = SUMMARY_FIELDS) -> Dict[str, Any]:
    """The worker: simulates one scenario and returns its row (without "index", which `sweep` adds).

    A successful row is {"ok": True, **summarize(result), **{name: metric(result)}}; a run that
    raises returns {"ok": False, "error": "CollisionError: ..."} instead of raising, so the error
    never has to be pickled. A metric that raises gives ok False, its error, and the summary.
    Module level, so every executor can pickle it.
    """
    from ._simulation import simulate
    from .summary import summarize

    try:
        result = simulate(scenario, t_end, dt, record_every=record_every, record=tuple(record))
        row: Dict[str, Any] = {"ok": True, **summarize(result)}
    except Exception as exc:  # noqa: BLE001 - any failed run becomes a failed row
        return {"ok": False, "error": _error_text(exc)}
    for name, metric in metrics:
        if name in row:
            row.update(ok=False, error=f"metric {name!r}: the name is taken by the summary row; choose another")
            continue
        try:
            row[name] = metric(result)
        except Exception as exc:  # noqa: BLE001
            row.update(ok=False, error=f"metric {name!r}: {_error_text(exc)}")
            row[name] = None
    return row


def _named_metrics(metrics: Metrics) -> List[Tuple[str, Callable[[Any], Any]]]:
    if metrics is None:
        return []
    if isinstance(metrics, Mapping):
        items = [(str(k), f) for k, f in metrics.items()]
    elif callable(metrics):
        raise TypeError("metrics: expected a dict name -> callable or a list of callables, got a single callable "
                        "(wrap it in a list)")
    else:
        items = []
        for k, f in enumerate(metrics):
            name = getattr(f, "__name__", None)
            if not isinstance(name, str) or not name or name == "<lambda>":
                raise ValueError(f"metrics[{k}]: a callable in a list needs a __name__ (not a lambda); "
                                 "pass a dict name -> callable instead")
            items.append((name, f))
    reserved = {"index", "ok", "error"}  # a clash with a summary name is reported by run_one
    seen = set()
    for name, f in items:
        if not callable(f):
            raise TypeError(f"metrics[{name!r}]: expected a callable(result), got {type(f).__name__}")
        if name in reserved:
            raise ValueError(f"metrics: the name {name!r} is taken by the row itself; choose another")
        if name in seen:
            raise ValueError(f"metrics: the name {name!r} appears twice")
        seen.add(name)
    return items


def _init_worker() -> None:
    # One process per core: keep each run's rayon pool to one thread instead of oversubscribing.
    os.environ.setdefault("RAYON_NUM_THREADS", "1")


def default_executor(workers: Optional[int] = None) -> cf.ProcessPoolExecutor:
    """The pool `sweep` uses when given none: `workers` (default os.cpu_count()) spawned processes,
    each running one scenario at a time on one rayon thread. Spawned, not forked: forking a process
    whose rayon threads exist can deadlock. Scripts that use it need `if __name__ == "__main__":`."""
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers: expected at least 1, got {workers}")
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_init_worker)


def sweep(scenarios: Iterable[Any], *, t_end: float, dt: float, record_every: int = 10,
          executor: Optional[cf.Executor] = None, metrics: Metrics = None, progress: bool = False,
          record: Sequence[str] = SUMMARY_FIELDS) -> List[Dict[str, Any]]:
    """Runs every scenario to `t_end` with step `dt` on `executor` and returns one row per scenario,
    in input order.

    A row is {"index": i, "ok": True, **summary.summarize(result), **metrics} for a run that
    finished and {"index": i, "ok": False, "error": "CollisionError: ..."} for one that raised; the
    other runs are unaffected. `metrics` is a dict name -> callable(result) or a list of callables
    named by their `__name__` (e.g. `[convergence_time(0.05)]`); they run on the workers, so with a
    process pool they must be picklable (module-level functions, not lambdas). `record` is what the
    workers record (default: the fields summarize needs; add "x" or "v" if a metric reads them).

    `executor` is any `concurrent.futures.Executor`: by default a pool of os.cpu_count() spawned
    processes, created and shut down here; one you pass is left running. `progress` shows a bar
    (tqdm when installed).
    """
    from ._scenario import Scenario
    from ._simulation import FIELDS
    from . import _validate as v

    t_end = v.scalar("t_end", t_end, minimum=0.0)
    dt = v.scalar("dt", dt, minimum=0.0, strict=True)
    record_every = v.count("record_every", record_every)
    record = tuple(v.choice("record", f, FIELDS) for f in ([record] if isinstance(record, str) else record))
    named = _named_metrics(metrics)
    items = list(scenarios)
    for k, sc in enumerate(items):
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenarios[{k}]: expected a regiontrack.Scenario, got {type(sc).__name__}")
    if executor is not None and not hasattr(executor, "submit"):
        raise TypeError(f"executor: expected a concurrent.futures.Executor, got {type(executor).__name__}")
    if not items:
        return []

    own = executor is None
    if own:
        try:  # fail here, clearly, rather than once per run inside the pool
            pickle.dumps(named)
        except Exception as exc:  # noqa: BLE001
            raise TypeError(f"metrics: cannot be pickled for the process pool ({_error_text(exc)}); use module-level "
                            "functions, or pass executor=concurrent.futures.ThreadPoolExecutor()") from exc
        executor = default_executor(min(os.cpu_count() or 1, len(items)))

    rows: List[Optional[Dict[str, Any]]] = [None] * len(items)
    bar = progress_bar(len(items), unit="run", desc="regiontrack sweep") if progress else None

    def collect(i: int, future) -> None:
        try:
            row = future.result()
        except BaseException as exc:  # the executor itself failed: pickling, a dead worker, ...
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            row = {"ok": False, "error": _error_text(exc)}
        rows[i] = {"index": i, **row}
        if bar is not None:
            bar.update(1)

    futures: List[Any] = []
    try:
        for sc in items:
            futures.append(executor.submit(run_one, sc, t_end, dt, record_every, named, record))
        if all(isinstance(f, cf.Future) for f in futures):
            where = {id(f): i for i, f in enumerate(futures)}
            for f in cf.as_completed(futures):
                collect(where[id(f)], f)
        else:  # a future that only promises .result(): wait in input order
            for i, f in enumerate(futures):
                collect(i, f)
    except BaseException:
        for f in futures:
            try:
                f.cancel()
            except Exception:  # noqa: BLE001
                pass
        if own:
            executor.shutdown(wait=False, cancel_futures=True)
            own = False
        raise
    finally:
        if bar is not None:
            bar.close()
        if own:
            executor.shutdown(wait=True)
    return rows  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------------
# `regiontrack sweep`: the seed's trade-off study over a k_s x k_theta grid.

def _floats(text: str) -> List[float]:
    try:
        values = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def gain_grid(k_s: Sequence[float], k_theta: Sequence[float], base=None):
    """(k_s, k_theta, scenario) for every pair, k_s major: `base` (default the seed's 2-D experiment)
    with those two gains replaced."""
    from . import scenarios

    base = scenarios.paper_2d() if base is None else base
    return [(a, b, base.replace(k_s=a, k_theta=b)) for a in k_s for b in k_theta]


CSV_FIRST = ("k_s", "k_theta", "ok", "peak_tau", "convergence_time")


def write_csv(path: str, rows: Sequence[Dict[str, Any]]) -> None:
    """One line per row; columns CSV_FIRST, then the rest in first-seen order, then error."""
    keys: List[str] = list(CSV_FIRST)
    for row in rows:
        keys += [k for k in row if k not in keys and k != "error"]
    keys.append("error")
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in keys})


def tradeoff_plot(path: str, rows: Sequence[Dict[str, Any]], threshold: float, t_end: float) -> None:
    """Peak |tau| against the convergence time, a point per gain pair: colour k_s (log scale),
    marker k_theta, each labelled. Runs that never settled sit at t_end, hollow; failed runs are
    left out and counted in the title."""
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.figure import Figure

    good = [r for r in rows if r.get("ok")]
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    ks = sorted({r["k_s"] for r in good}) or [1.0]
    norm = LogNorm(min(ks), max(ks)) if min(ks) > 0 and max(ks) > min(ks) else Normalize(min(ks), max(ks) + 1e-12)
    import matplotlib
    cmap = matplotlib.colormaps["viridis"]
    markers = "osD^vP*Xh<>"
    kts = sorted({r["k_theta"] for r in good})
    for j, kt in enumerate(kts):
        for r in (r for r in good if r["k_theta"] == kt):
            settled = r.get("convergence_time") is not None
            x = r["convergence_time"] if settled else t_end
            colour = cmap(norm(r["k_s"]))
            ax.scatter([x], [r["peak_tau"]], s=60, marker=markers[j % len(markers)], zorder=3,
                       facecolors=colour if settled else "none", edgecolors=colour, linewidths=1.5)
            ax.annotate(f"{r['k_s']:g}, {kt:g}", (x, r["peak_tau"]), textcoords="offset points", xytext=(5, 4),
                        fontsize=7)
    for j, kt in enumerate(kts):
        ax.scatter([], [], marker=markers[j % len(markers)], color="grey", label=f"k_theta = {kt:g}")
    if any(r.get("convergence_time") is None for r in good):
        ax.axvline(t_end, color="grey", lw=0.8, ls="--")
        ax.scatter([], [], marker="o", facecolors="none", edgecolors="grey", label=f"not below {threshold:g} by t_end")
    if kts:
        ax.legend(fontsize=8, loc="best")
    from matplotlib.cm import ScalarMappable
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="k_s")
    bar.set_ticks(ks, labels=[f"{k:g}" for k in ks])
    bar.minorticks_off()
    ax.set_xlabel(f"convergence time (s): max |zeta| stays below {threshold:g}")
    ax.set_ylabel("peak |tau| (N)")
    failed = len(rows) - len(good)
    ax.set_title("Gain trade-off, 2-D seed experiment (labels: k_s, k_theta)"
                 + (f" - {failed} failed run(s) not shown" if failed else ""), fontsize=10)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=120)


def _cli_sweep(args: argparse.Namespace) -> int:
    try:
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers: expected at least 1, got {args.workers}")
        if args.t_end < 0 or not args.dt > 0:
            raise ValueError(f"--t-end must be >= 0 and --dt > 0, got {args.t_end} and {args.dt}")
        grid = gain_grid(args.k_s, args.k_theta)
        metric = convergence_time(args.threshold)
    except ValueError as exc:
        print(f"regiontrack sweep: error: {exc}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    workers = min(args.workers or os.cpu_count() or 1, len(grid))
    executor = default_executor(workers)
    began = time.perf_counter()
    try:
        rows = sweep([sc for _, _, sc in grid], t_end=args.t_end, dt=args.dt, record_every=args.record_every,
                     executor=executor, metrics=[metric], progress=args.progress)
    finally:
        executor.shutdown()
    elapsed = time.perf_counter() - began
    rows = [{"k_s": a, "k_theta": b, **row} for (a, b, _), row in zip(grid, rows)]
    csv_path = os.path.join(args.out, "sweep.csv")
    png_path = os.path.join(args.out, "tradeoff.png")
    write_csv(csv_path, rows)
    tradeoff_plot(png_path, rows, args.threshold, args.t_end)

    def cell(x: Any) -> str:
        return "never" if x is None else f"{x:.4g}"

    print(f"2-D seed experiment, {grid[0][2].n_agents} agents, {len(grid)} runs, t_end = {args.t_end} s, "
          f"dt = {args.dt} s, threshold {args.threshold:g}: {elapsed:.1f} s on {workers} worker process(es)")
    print(f"{'k_s':>8} {'k_theta':>8} {'peak |tau|':>11} {'converged at (s)':>17}")
    for r in rows:
        if r["ok"]:
            print(f"{r['k_s']:>8g} {r['k_theta']:>8g} {r['peak_tau']:>11.4g} {cell(r['convergence_time']):>17}")
        else:
            print(f"{r['k_s']:>8g} {r['k_theta']:>8g}  failed: {r['error']}")
    print(f"wrote {csv_path} and {png_path}")
    return 0 if all(r["ok"] for r in rows) else 1


def register_cli(subparsers) -> None:
    """Adds `regiontrack sweep` to the CLI's subparsers."""
    p = subparsers.add_parser(
        "sweep", help="the gain trade-off study: a k_s x k_theta grid of the 2-D experiment",
        description=("Runs the seed's 2-D experiment for every (k_s, k_theta) pair on a local process pool and writes "
                     "DIR/sweep.csv (a row per run) and DIR/tradeoff.png (peak |tau| against the time after which "
                     "max |zeta| stays below the threshold)."))
    p.add_argument("--out", required=True, metavar="DIR", help="folder for sweep.csv and tradeoff.png")
    p.add_argument("--k-s", type=_floats, default=[0.1, 0.3, 1.0, 3.0], metavar="LIST",
                   help="comma-separated k_s values (default 0.1,0.3,1,3)")
    p.add_argument("--k-theta", type=_floats, default=[0.05, 0.1, 0.2], metavar="LIST",
                   help="comma-separated k_theta values (default 0.05,0.1,0.2)")
    p.add_argument("--t-end", type=float, default=40.0)
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--record-every", type=int, default=10, help="record every this many steps (default 10)")
    p.add_argument("--threshold", type=float, default=0.05, help="the |zeta| level for the convergence time")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.set_defaults(run=_cli_sweep)

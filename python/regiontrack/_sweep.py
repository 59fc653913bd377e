"""Gain studies: many scenarios on any `concurrent.futures.Executor`, one summary row per run.

`sweep` uses only `Executor.submit` and `Future.result`, so a local process pool (the default), a
`ThreadPoolExecutor`, dask.distributed's `Client.get_executor()` and `mpi4py.futures.MPIPoolExecutor`
all work. Scenarios travel to the workers by pickle, and each worker sends back a small dict, not the
recorded arrays.

`gain_grid`, `write_csv` and `tradeoff_plot` make the seed's trade-off study of k_s x k_theta (run by the
`regiontrack sweep` command and examples/gain_study.py).
"""
from __future__ import annotations

import concurrent.futures as cf
import csv
import math
import multiprocessing
import os
import pickle
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Callable, Union

import numpy as np

from . import _validate as v
from . import scenarios
from ._fields import FIELDS
from ._progress import progress_bar
from ._scenario import Scenario
from ._simulation import simulate
from .summary import summarize

__all__ = ["CSV_FIRST", "SUMMARY_FIELDS", "WORKER_DIED", "convergence_time", "default_executor", "gain_grid", "run_one",
           "sweep", "tradeoff_plot", "write_csv"]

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

    def __init__(self, threshold: float = 0.05, until: float | None = None):
        threshold = float(threshold)
        if not threshold > 0 or not math.isfinite(threshold):
            raise ValueError(f"threshold: expected a finite number > 0, got {threshold}")
        if until is not None:
            until = float(until)
            if not math.isfinite(until):
                raise ValueError(f"until: expected a finite time, got {until}")
        self.threshold = threshold
        self.until = until

    def __call__(self, result) -> float | None:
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
            metrics: Sequence[tuple[str, Callable[[Any], Any]]] = (),
            record: Sequence[str] = SUMMARY_FIELDS) -> dict[str, Any]:
    """The worker: simulates one scenario and returns its row (without "index", which `sweep` adds).

    A successful row is {"ok": True, **summarize(result), **{name: metric(result)}}; a run that
    raises returns {"ok": False, "error": "CollisionError: ..."} instead of raising, so the error
    never has to be pickled. A metric that raises gives ok False, its error, and the summary.
    Module level, so every executor can pickle it.
    """
    try:
        result = simulate(scenario, t_end, dt, record_every=record_every, record=tuple(record))
        row: dict[str, Any] = {"ok": True, **summarize(result)}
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


def _named_metrics(metrics: Metrics) -> list[tuple[str, Callable[[Any], Any]]]:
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


def _init_worker(started=None) -> None:
    # One process per core: keep each run's rayon pool to one thread instead of oversubscribing.
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    global _STARTED
    _STARTED = started


#: In a worker of the default pool: a shared byte per scenario, set when its run starts, so that
#: after a worker dies the parent knows which runs were in progress (and which never began).
_STARTED: Any = None


def _run_tracked(index: int, *args: Any) -> dict[str, Any]:
    """run_one, after marking scenario `index` as started (a plain store to shared memory: it is
    visible to the parent even if this process dies the next instant)."""
    if _STARTED is not None:
        _STARTED[index] = 1
    return run_one(*args)


def _spawn_pool(workers: int, started=None) -> cf.ProcessPoolExecutor:
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_init_worker, initargs=(started,))


def default_executor(workers: int | None = None) -> cf.ProcessPoolExecutor:
    """The pool `sweep` uses when given none: `workers` (default os.cpu_count()) spawned processes,
    each running one scenario at a time on one rayon thread. Spawned, not forked: forking a process
    whose rayon threads exist can deadlock. Scripts that use it need `if __name__ == "__main__":`."""
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers: expected at least 1, got {workers}")
    return _spawn_pool(workers)


WORKER_DIED = ("worker died: the process running this scenario ended abruptly (a crash in native code, "
               "os.abort, a signal or the out-of-memory killer), in the pool and again when rerun alone")


def _executor_broke(exc: BaseException) -> str:
    return f"the executor broke before this run finished ({_error_text(exc)})"


def _abandon(futures, executor, own: bool) -> None:
    """On Ctrl-C or an error: cancel what has not started; shut our own pool down without waiting."""
    for f in futures:
        try:
            f.cancel()
        except Exception:  # noqa: BLE001
            pass
    if own:
        executor.shutdown(wait=False, cancel_futures=True)


def _on_user_executor(executor, items, args, finish) -> None:
    """Every scenario on the caller's executor; a run whose future fails is a failed row."""
    futures: list[Any] = []
    try:
        for sc in items:
            try:
                futures.append(executor.submit(run_one, sc, *args))
            except cf.BrokenExecutor as exc:  # broken before this run was even queued
                lost: cf.Future = cf.Future()
                lost.set_exception(exc)
                futures.append(lost)

        def collect(i: int, future) -> None:
            try:
                row = future.result()
            except cf.BrokenExecutor as exc:  # a dead worker took the executor down with it
                row = {"ok": False, "error": _executor_broke(exc)}
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # noqa: BLE001 - the executor itself failed: pickling, ...
                row = {"ok": False, "error": _error_text(exc)}
            finish(i, row)

        if all(isinstance(f, cf.Future) for f in futures):
            where = {id(f): i for i, f in enumerate(futures)}
            for f in cf.as_completed(futures):
                collect(where[id(f)], f)
        else:  # a future that only promises .result(): wait in input order
            for i, f in enumerate(futures):
                collect(i, f)
    except BaseException:
        _abandon(futures, executor, own=False)
        raise


def _round(executor, indices: Sequence[int], items, args, finish, tracked: bool = True) -> list[int]:
    """Runs scenarios `indices` on `executor` (shut down here); returns those lost to a broken pool."""
    futures: dict[Any, int] = {}
    broken: list[int] = []
    try:
        for i in indices:
            if tracked:
                call = executor.submit(_run_tracked, i, items[i], *args)
            else:
                call = executor.submit(run_one, items[i], *args)
            futures[call] = i
        for f in cf.as_completed(futures):
            i = futures[f]
            try:
                finish(i, f.result())
            except cf.BrokenExecutor:
                broken.append(i)
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # noqa: BLE001 - e.g. a row that does not unpickle
                finish(i, {"ok": False, "error": _error_text(exc)})
    except BaseException:
        _abandon(futures, executor, own=True)
        raise
    executor.shutdown(wait=True)
    return sorted(broken)


def _on_own_pools(items, args, workers: int, finish) -> None:
    """Every scenario on spawned pools of `workers` processes. When a worker dies the pool breaks
    and every unfinished run with it: the runs that never started go to a fresh pool; those that
    were in progress (at most one per worker) are each rerun once, alone in a pool of their own,
    which tells the run that kills its worker (a failed row, WORKER_DIED) from the ones that died
    with it (they complete)."""
    started = multiprocessing.get_context("spawn").RawArray("b", len(items))
    pending = list(range(len(items)))
    breaks_before_any_start = 0
    while pending:
        for i in pending:
            started[i] = 0
        lost = _round(_spawn_pool(min(workers, len(pending)), started), pending, items, args, finish)
        suspects = [i for i in lost if started[i]]
        pending = [i for i in lost if not started[i]]
        if lost and not suspects:
            # The pool broke with nothing in progress (a worker failed to start): once more, then give up.
            breaks_before_any_start += 1
            if breaks_before_any_start > 1:
                for i in pending:
                    finish(i, {"ok": False, "error": "the worker pool broke twice before this run started "
                                                     "(its worker processes fail to start)"})
                return
        for i in suspects:
            if _round(_spawn_pool(1), [i], items, args, finish, tracked=False):
                finish(i, {"ok": False, "error": WORKER_DIED})


def sweep(scenarios: Iterable[Any], *, t_end: float, dt: float, record_every: int = 10,
          executor: cf.Executor | None = None, metrics: Metrics = None, progress: bool = False,
          record: Sequence[str] = SUMMARY_FIELDS, workers: int | None = None,
          checkpoint: os.PathLike[str] | str | None = None) -> list[dict[str, Any]]:
    """Runs every scenario to `t_end` with step `dt` on `executor` and returns one row per scenario,
    in input order.

    A row is {"index": i, "ok": True, **summary.summarize(result), **metrics} for a run that
    finished and {"index": i, "ok": False, "error": "CollisionError: ..."} for one that raised; the
    other runs are unaffected. `metrics` is a dict name -> callable(result) or a list of callables
    named by their `__name__` (e.g. `[convergence_time(0.05)]`); they run on the workers, so with a
    process pool they must be picklable (module-level functions, not lambdas). `record` is what the
    workers record (default: the fields summarize needs; add "x" or "v" if a metric reads them).

    `executor` is any `concurrent.futures.Executor`: by default pools of `workers` (default
    os.cpu_count(), at most one per scenario) spawned processes, created and shut down here. If a
    worker process dies (a crash, os.abort, the out-of-memory killer), the default pool reruns the
    unfinished scenarios on a fresh pool, and only the run that killed its worker (rerun alone once
    to be sure) is a failed row whose error says the worker died. An executor you pass is left
    running; if it breaks, the runs it lost are failed rows saying so. `progress` shows a bar
    (tqdm when installed).

    `checkpoint` (a file name) keeps every finished row in that file as it completes (JSON lines,
    `regiontrack._checkpoint.RowJournal`); a rerun with the same file runs only the scenarios whose
    rows are missing (same scenario, t_end, dt, record_every, record and metrics) and returns every row.
    """
    t_end = v.scalar("t_end", t_end, minimum=0.0)
    dt = v.scalar("dt", dt, minimum=0.0, strict=True)
    record_every = v.count("record_every", record_every)
    record = tuple(v.choice("record", f, FIELDS) for f in ([record] if isinstance(record, str) else record))
    if workers is not None:
        workers = v.count("workers", workers)
        if executor is not None:
            raise ValueError("workers: sizes the default process pool; pass it without an executor")
    named = _named_metrics(metrics)
    items = list(scenarios)
    for k, sc in enumerate(items):
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenarios[{k}]: expected a regiontrack.Scenario, got {type(sc).__name__}")
    if executor is not None and not hasattr(executor, "submit"):
        raise TypeError(f"executor: expected a concurrent.futures.Executor, got {type(executor).__name__}")
    if not items:
        return []
    if executor is None:
        try:  # fail here, clearly, rather than once per run inside the pool
            pickle.dumps(named)
        except Exception as exc:  # noqa: BLE001
            raise TypeError(f"metrics: cannot be pickled for the process pool ({_error_text(exc)}); use module-level "
                            "functions, or pass executor=concurrent.futures.ThreadPoolExecutor()") from exc

    rows: list[dict[str, Any] | None] = [None] * len(items)
    journal = None
    if checkpoint is not None:  # the rows a former run of this sweep finished
        from ._checkpoint import RowJournal

        journal = RowJournal(checkpoint, items, (t_end, dt, record_every, record), named)
        for i, row in journal.done.items():
            rows[i] = {"index": i, **row}
    todo = [i for i in range(len(items)) if rows[i] is None]
    bar = progress_bar(len(todo), unit="run", desc="regiontrack sweep") if progress and todo else None

    def finish(k: int, row: dict[str, Any]) -> None:
        i = todo[k]
        rows[i] = {"index": i, **row}
        if journal is not None:
            journal.add(i, rows[i])  # type: ignore[arg-type]
        if bar is not None:
            bar.update(1)

    args = (t_end, dt, record_every, named, record)
    pending = [items[i] for i in todo]
    try:
        if not pending:
            pass
        elif executor is None:
            _on_own_pools(pending, args, min(workers or os.cpu_count() or 1, len(pending)), finish)
        else:
            _on_user_executor(executor, pending, args, finish)
    finally:
        if bar is not None:
            bar.close()
    return rows  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------------
# The seed's trade-off study over a k_s x k_theta grid (`regiontrack sweep`, examples/gain_study.py).

def gain_grid(k_s: Sequence[float], k_theta: Sequence[float], base=None):
    """(k_s, k_theta, scenario) for every pair, k_s major: `base` (default the seed's 2-D experiment)
    with those two gains replaced."""
    base = scenarios.paper_2d() if base is None else base
    return [(a, b, base.replace(k_s=a, k_theta=b)) for a in k_s for b in k_theta]


CSV_FIRST = ("k_s", "k_theta", "ok", "peak_tau", "convergence_time")


def _csv_cell(value: Any) -> Any:
    """Numbers rounded to 6 significant digits for reading (38.800000000000004 -> 38.8); the
    exact values are in sweep.json."""
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


def write_csv(path: str, rows: Sequence[dict[str, Any]]) -> None:
    """One line per row; columns CSV_FIRST, then the rest in first-seen order, then error. Floats
    are rounded to 6 significant digits."""
    keys: list[str] = list(CSV_FIRST)
    for row in rows:
        keys += [k for k in row if k not in keys and k != "error"]
    keys.append("error")
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        for row in rows:
            w.writerow({k: _csv_cell(row.get(k)) for k in keys})


def tradeoff_plot(path: str, rows: Sequence[dict[str, Any]], threshold: float, t_end: float) -> None:
    """Peak |tau| against the convergence time, a point per gain pair: colour k_s (log scale),
    marker k_theta, each labelled. Runs that never settled sit at t_end, hollow; failed runs are
    left out and counted in the title. Drawn in the project's one figure style (`plot.style`)."""
    from . import plot  # matplotlib, imported when drawing

    with plot.style():
        _tradeoff_plot(path, rows, threshold, t_end)


def _tradeoff_plot(path: str, rows: Sequence[dict[str, Any]], threshold: float, t_end: float) -> None:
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
    ax.set_xlabel(f"convergence time (s): max |zeta| stays below {threshold:g} (t <= {t_end:g} s)")
    ax.set_ylabel("peak |tau| (N)")
    failed = len(rows) - len(good)
    ax.set_title("Gain trade-off, 2-D seed experiment (labels: k_s, k_theta)"
                 + (f" - {failed} failed run(s) not shown" if failed else ""), fontsize=10)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=120)

"""`regiontrack run SCENARIO.toml`: a scenario described in TOML (its schema: regiontrack._toml), with
every figure and a summary; a run that stops early keeps what it recorded."""
from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from .. import _toml
from .._core import SimulationError
from .._signals import describe, exit_status, writing
from .._toml import ScenarioFileError, load_scenario
from ..summary import report, summarize
from .options import (
    add_checkpoint_flags,
    add_progress_flags,
    checkpointed_simulation,
    checkpointer_of,
    first_line,
    nonnegative_float,
    positive_float,
    positive_int,
    want_progress,
    write_summary,
)


def _run(args: argparse.Namespace) -> int:
    try:
        sc, run = load_scenario(args.scenario)
    except (ScenarioFileError, MemoryError) as exc:
        print(f"regiontrack run: error: {exc}", file=sys.stderr)
        return 2
    t_end = args.t_end if args.t_end is not None else run["t_end"]
    dt = args.dt if args.dt is not None else run["dt"]
    record_every = run["record_every"]
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or f"{name}-results"
    print(f"{args.scenario}: N = {sc.n_agents}, {sc.dim}-D, {sc.potential}, t_end = {t_end:g} s, dt = {dt:g} s",
          file=sys.stderr)
    stopped: BaseException | None = None
    res: Any
    checkpointer = None
    identity = {"command": "run", "dt": dt}
    try:
        sim, _ = checkpointed_simulation(args, "run", sc, out, identity)
        checkpointer = checkpointer_of(args, sim, out, identity)
        res = sim.run(t_end, dt, record_every=record_every, progress=want_progress(args))
    except (SimulationError, KeyboardInterrupt) as exc:
        # A collision, a diverging run, Ctrl-C, SIGTERM: keep what was recorded up to the last good step.
        res = getattr(exc, "result", None)
        if res is None or len(res.t) == 0:
            raise
        stopped = exc
    except (ValueError, TypeError, MemoryError) as exc:  # e.g. a recording that cannot fit in memory
        print(f"regiontrack run: error: {exc}", file=sys.stderr)
        return 2
    writing()  # a signal from here on lets everything below be written
    if checkpointer is not None:  # first: a scheduler's SIGKILL may follow its SIGTERM
        checkpointer.finish("regiontrack run", stopped)
    os.makedirs(out, exist_ok=True)
    from .. import plot  # matplotlib, imported when a command draws

    written = plot.save_all(res, out, prefix=f"{name}_", dpi=args.dpi)
    if args.animation:
        written.append(plot.animate(res, os.path.join(out, f"{name}.gif")))
    if args.save_result:
        saved = os.path.join(out, f"{name}.npz")
        res.save(saved)
        written.append(saved)
    row = summarize(res)
    meta = {"command": "regiontrack " + " ".join(args.argv), "scenario_file": os.path.abspath(args.scenario),
            "t_end": t_end, "dt": dt, "record_every": record_every, "complete": stopped is None,
            "stopped": None if stopped is None else first_line(stopped)}
    notes = [f"{sc.n_agents} robots, {sc.dim}-D, {sc.potential} potential; RK4, dt = {dt:g} s, t_end = {t_end:g} s, "
             f"record every {record_every} step(s); units s, m, kg, N."]
    if stopped is not None:
        notes.append(f"stopped at t = {res.t[-1]:g} s: the numbers are those of the run up to there.")
    text = report({name: row}, {name: res}, title=f"regiontrack run: {args.scenario}", notes=notes)
    write_summary(out, text, {name: row}, meta)
    print(text)
    print(f"wrote {len(written)} files and summary.txt, summary.json to {out}", file=sys.stderr)
    if stopped is not None:
        what = describe(stopped) if isinstance(stopped, KeyboardInterrupt) else first_line(stopped)
        print(f"regiontrack run: {what}; wrote the partial result (to t = {res.t[-1]:g} s) to {out}", file=sys.stderr)
        return exit_status(stopped) if isinstance(stopped, KeyboardInterrupt) else 1
    return 0


def register(sub) -> None:
    """Adds `regiontrack run SCENARIO.toml`."""
    toml_doc = _toml.__doc__ or ""
    schema = toml_doc[toml_doc.index("Schema"):]
    run = sub.add_parser("run", help="run a scenario described in a TOML file; write its figures and summary",
                         description="Runs the scenario in SCENARIO.toml and writes every figure (PNG) and "
                                     "summary.txt / summary.json into --out. A run that stops early (a collision, "
                                     "a diverging integration, Ctrl-C, SIGTERM, SIGHUP) writes what it recorded up "
                                     "to there and a checkpoint, says why in one line and exits 1 (for a signal 128 "
                                     "+ its number: Ctrl-C 130, SIGTERM 143, SIGHUP 129).\n\n" + schema)
    run.add_argument("scenario", metavar="SCENARIO.toml", help="the scenario file")
    run.add_argument("--out", metavar="DIR", help="output folder (default: ./<SCENARIO>-results)")
    run.add_argument("--t-end", type=nonnegative_float, help="override [run] t_end (s) (default: the file's)")
    run.add_argument("--dt", type=positive_float, help="override [run] dt (s) (default: the file's)")
    run.add_argument("--dpi", type=positive_int, default=110, help="PNG resolution")
    run.add_argument("--animation", action="store_true", help="also write a GIF of the run (default: off)")
    run.add_argument("--save-result", action="store_true",
                     help="also save the recorded run as <SCENARIO>.npz; rt.load reads it (default: off)")
    add_checkpoint_flags(run)
    add_progress_flags(run)
    run.set_defaults(run=_run)

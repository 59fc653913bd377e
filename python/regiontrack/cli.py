"""The `regiontrack` command."""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import os
import sys
from typing import Any

# ---------------------------------------------------------------------------------------------------
# Option types and help: bad values are argparse errors (usage and exit 2), never tracebacks.

def _real(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = _real(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = _real(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def _whole(text: str, least: int) -> int:
    """A whole number >= `least`, or argparse's error naming the text."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"expected a whole number >= {least}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    return _whole(text, 1)


def nonnegative_int(text: str) -> int:
    """An argparse type: a whole number >= 0."""
    return _whole(text, 0)


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Descriptions as written; every option that takes a value shows its default (options whose
    default is None, or flags, say theirs in their help)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("%(default)" in text or "default" in text or action.default in (None, argparse.SUPPRESS)
                or action.nargs == 0):
            return text
        return text + " (default: %(default)s)"


def add_progress_flags(parser: argparse.ArgumentParser) -> None:
    """--progress / --no-progress; without either, progress shows when stderr is a terminal."""
    parser.add_argument("--progress", dest="progress", action="store_true", default=None,
                        help="show progress on stderr (default: when stderr is a terminal; tqdm if installed, "
                             "else whole lines)")
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="show no progress")


def want_progress(args: argparse.Namespace) -> bool:
    """--progress / --no-progress as given, else whether stderr is a terminal."""
    if args.progress is not None:
        return args.progress
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def _optional_module(name: str):
    """The module if it is installed (a command another part of the package provides), else None."""
    try:
        found = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    return None if found is None else importlib.import_module(name)


# ---------------------------------------------------------------------------------------------------
# demo

def _seed_notes(sc, t_end: float, dt: float, record_every: int) -> list[str]:
    every = "every step recorded" if record_every == 1 else f"every {record_every}th step recorded"
    return [f"{sc.n_agents} robots start on a 7 x 7 grid and track a disc of radius 4 m whose centre moves at 1 m/s;",
            "it stretches to 2 x 0.5 by t = 15 s, then turns by 90 degrees until t = 30 s (the paper's",
            f"Appendix C; docs/theory.md). RK4, dt = {dt:g} s, t_end = {t_end:g} s, {every}; units s, m, kg, N."]


def _demo(args: argparse.Namespace) -> int:
    from . import scenarios, simulate
    from .summary import report, summarize

    sc = scenarios.paper_2d(potential=args.potential)
    res = simulate(sc, args.t_end, args.dt, record_every=args.record_every, progress=want_progress(args))
    row = summarize(res)
    name = f"2d_{args.potential}"
    title = f"regiontrack demo: the seed's 2-D experiment, {args.potential} potential"
    print(report({name: row}, {name: res}, title=title, notes=_seed_notes(sc, args.t_end, args.dt, args.record_every)))
    if args.json:
        print(json.dumps(row, indent=2))
    return 0


def _add_demo(sub) -> None:
    demo = sub.add_parser("demo", help="run the seed's 2-D experiment and print a short report",
                          description="Runs the seed's 2-D experiment (49 robots, Ball(4), the seed's motion) and "
                                      "prints a report: what was run, the summary with units and a one-line verdict. "
                                      "With the defaults its numbers are those of `regiontrack paper` (2d_logcosh).")
    demo.add_argument("--potential", choices=("logcosh", "quadratic"), default="logcosh", help="region potential")
    demo.add_argument("--t-end", type=nonnegative_float, default=40.0, help="run length (s)")
    demo.add_argument("--dt", type=positive_float, default=0.01, help="RK4 step (s)")
    demo.add_argument("--record-every", type=positive_int, default=1,
                      help="record every k-th step (1: the peaks in the report are over every step)")
    demo.add_argument("--json", action="store_true", help="also print the summary as JSON (default: off)")
    add_progress_flags(demo)
    demo.set_defaults(run=_demo)


# ---------------------------------------------------------------------------------------------------
# paper

#: The seed's four experiments (Appendix C): name, description, scenario factory.
def _experiments():
    from . import scenarios

    return [
        ("2d_logcosh", "2-D, logcosh potential (Figs C1-C6)", lambda: scenarios.paper_2d("logcosh")),
        ("2d_quadratic", "2-D, quadratic potential, k_g = 0.02 (Figs C7-C12)", lambda: scenarios.paper_2d("quadratic")),
        ("2d_low_gains", "2-D, logcosh, low gains (Figs C13-C14)", lambda: scenarios.paper_2d("logcosh", gains="low")),
        ("3d_logcosh", "3-D, logcosh potential (Figs C15-C20)", scenarios.paper_3d),
    ]


def _plot():
    # importlib, not "from . import plot": the package's lazy __getattr__ recurses on that form.
    return importlib.import_module("regiontrack.plot")


def _style():
    import matplotlib

    return matplotlib.rc_context(_plot().STYLE)


def _write_summary(out: str, text: str, rows, meta) -> None:
    """out/summary.txt (the report as printed) and out/summary.json (exact numbers)."""
    with open(os.path.join(out, "summary.txt"), "w") as fh:
        fh.write(text + "\n")
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(dict(meta, experiments=rows), fh, indent=2)
        fh.write("\n")


def _paper(args: argparse.Namespace) -> int:
    import platform
    import time

    from . import simulate
    from .summary import report, summarize

    plot = _plot()
    viewer = _optional_module("regiontrack.viewer") if args.viewer else None
    os.makedirs(args.out, exist_ok=True)
    rows, results, written = {}, {}, []
    began = time.perf_counter()
    for name, title, factory in _experiments():
        sc = factory()
        print(f"{name}: {title}, N = {sc.n_agents}, t_end = {args.t_end:g} s, dt = {args.dt:g} s", file=sys.stderr)
        t0 = time.perf_counter()
        res = simulate(sc, args.t_end, args.dt, record_every=args.record_every, progress=want_progress(args))
        elapsed = time.perf_counter() - t0
        rows[name] = summarize(res)
        rows[name]["run_seconds"] = round(elapsed, 3)
        results[name] = res
        written += plot.save_all(res, args.out, prefix=f"{name}_", dpi=args.dpi)
        if viewer is not None:
            html = os.path.join(args.out, f"{name}.html")
            viewer.to_html(res, html)
            written.append(html)
    fig = plot.compare_peak_input({"logcosh": results["2d_logcosh"], "quadratic": results["2d_quadratic"],
                                   "logcosh, low gains": results["2d_low_gains"]})
    path = os.path.join(args.out, "compare_peak_input.png")
    with _style():
        fig.savefig(path, dpi=args.dpi)
    written.append(path)
    if args.animation:
        print("writing the animation of 2d_logcosh ...", file=sys.stderr)
        written.append(plot.animate(results["2d_logcosh"], os.path.join(args.out, "2d_logcosh.gif")))
    meta = {"command": "regiontrack " + " ".join(args.argv), "t_end": args.t_end, "dt": args.dt,
            "record_every": args.record_every,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
            "seconds": round(time.perf_counter() - began, 1)}
    text = report(rows, results, title="regiontrack paper: the seed's four experiments (Appendix C)",
                  notes=[f"RK4, dt = {args.dt:g} s, t_end = {args.t_end:g} s, record every {args.record_every} "
                         "step(s); units s, m, kg, N."])
    _write_summary(args.out, text, rows, meta)
    print(text)
    print(f"wrote {len(written)} files and summary.txt, summary.json to {args.out}", file=sys.stderr)
    return 0


def _add_paper(sub) -> None:
    paper = sub.add_parser("paper", help="run the seed's four experiments; write every figure, a GIF and a summary",
                           description=(
        "Runs the seed's four experiments (the paper's Appendix C; docs/theory.md):\n"
        "  2d_logcosh    2-D, 49 agents, logcosh potential             (Figs C1-C6)\n"
        "  2d_quadratic  2-D, 49 agents, quadratic potential, k_g 0.02 (Figs C7-C12)\n"
        "  2d_low_gains  2-D, 49 agents, logcosh, low gains            (Figs C13-C14)\n"
        "  3d_logcosh    3-D, 125 agents, logcosh potential            (Figs C15-C20)\n"
        "and writes into DIR: <experiment>_<figure>.png for the figures trajectories, zeta, tau, mass_hat,\n"
        "damping_hat, beta_hat, lyapunov, nearest_distance, inside (36 files), compare_peak_input.png,\n"
        "2d_logcosh.gif (unless --no-animation), <experiment>.html (an interactive viewer, when\n"
        "regiontrack.viewer is installed), summary.txt and summary.json. Prints the report."))
    paper.add_argument("--out", default="paper", metavar="DIR", help="output folder")
    paper.add_argument("--dt", type=positive_float, default=0.01, help="RK4 step (s)")
    paper.add_argument("--t-end", type=nonnegative_float, default=40.0, help="run length (s)")
    paper.add_argument("--record-every", type=positive_int, default=1,
                       help="record every k-th step (1: the peaks in the table are the true peaks)")
    paper.add_argument("--dpi", type=positive_int, default=110, help="PNG resolution")
    paper.add_argument("--no-animation", dest="animation", action="store_false",
                       help="skip the GIF (default: write it)")
    paper.add_argument("--no-viewer", dest="viewer", action="store_false",
                       help="skip the HTML viewers (default: write them when regiontrack.viewer is installed)")
    add_progress_flags(paper)
    paper.set_defaults(run=_paper)


# ---------------------------------------------------------------------------------------------------
# run

def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _run(args: argparse.Namespace) -> int:
    from . import SimulationError
    from ._checkpoint import cli_checkpointer, cli_simulation
    from ._signals import describe, exit_status, writing
    from ._toml import ScenarioFileError, load_scenario
    from .summary import report, summarize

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
        sim, _ = cli_simulation(args, "run", sc, out, identity)
        checkpointer = cli_checkpointer(args, sim, out, identity)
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
    plot = _plot()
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
            "stopped": None if stopped is None else _first_line(stopped)}
    notes = [f"{sc.n_agents} robots, {sc.dim}-D, {sc.potential} potential; RK4, dt = {dt:g} s, t_end = {t_end:g} s, "
             f"record every {record_every} step(s); units s, m, kg, N."]
    if stopped is not None:
        notes.append(f"stopped at t = {res.t[-1]:g} s: the numbers are those of the run up to there.")
    text = report({name: row}, {name: res}, title=f"regiontrack run: {args.scenario}", notes=notes)
    _write_summary(out, text, {name: row}, meta)
    print(text)
    print(f"wrote {len(written)} files and summary.txt, summary.json to {out}", file=sys.stderr)
    if stopped is not None:
        what = describe(stopped) if isinstance(stopped, KeyboardInterrupt) else _first_line(stopped)
        print(f"regiontrack run: {what}; wrote the partial result (to t = {res.t[-1]:g} s) to {out}", file=sys.stderr)
        return exit_status(stopped) if isinstance(stopped, KeyboardInterrupt) else 1
    return 0


def _add_run(sub) -> None:
    from ._checkpoint import add_cli_flags as add_checkpoint_flags
    from ._toml import __doc__ as toml_doc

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


# ---------------------------------------------------------------------------------------------------
# the parser

def build_parser() -> argparse.ArgumentParser:
    """The `regiontrack` parser: demo, paper, run, sweep, and view / swarm where those modules exist."""
    parser = argparse.ArgumentParser(prog="regiontrack", formatter_class=HelpFormatter, description=(
        "Robust adaptive time-varying region tracking of robot swarms: run the seed's experiments "
        "and your own scenarios."), epilog=(
        "commands:\n"
        "  demo    the seed's 2-D experiment: a short report with a verdict\n"
        "  paper   the seed's four experiments (Appendix C): every figure (PNG), a GIF and a summary table\n"
        "  run     a scenario described in TOML (regiontrack run --help shows the schema)\n"
        "  sweep   a gain study (regiontrack sweep --help)\n"
        "  view    an interactive HTML viewer of a saved result (when installed)\n\n"
        "examples:\n"
        "  regiontrack demo\n"
        "  regiontrack paper --out paper\n"
        "  regiontrack run docs/example_scenario.toml --out results\n"))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_parser = sub.add_parser

    def add_with_defaults_shown(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        # Every subcommand, including those other modules register, shows its defaults.
        kwargs.setdefault("formatter_class", HelpFormatter)
        return add_parser(name, **kwargs)

    sub.add_parser = add_with_defaults_shown  # type: ignore[method-assign]
    _add_demo(sub)
    _add_paper(sub)
    _add_run(sub)
    from ._sweep import register_cli as register_sweep

    register_sweep(sub)
    # Commands provided beside this module, once they exist: the viewer and the large-swarm runs.
    for module in ("regiontrack.viewer", "regiontrack._swarm_cli"):
        found = _optional_module(module)
        if found is not None:
            found.register_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the command line `argv` (default sys.argv[1:]); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    from ._signals import run_command

    return run_command(args.run, args)  # SIGTERM and SIGHUP stop a command as Ctrl-C does


if __name__ == "__main__":
    sys.exit(main())

"""The `regiontrack` command."""
from __future__ import annotations

import argparse
import json
import sys
from typing import List, Optional


def _demo(args: argparse.Namespace) -> int:
    from . import scenarios, simulate
    from .summary import format_table, summarize

    sc = scenarios.paper_2d(potential=args.potential)
    res = simulate(sc, args.t_end, args.dt, record_every=10, progress=args.progress)
    row = summarize(res)
    print(f"2-D seed scenario ({args.potential}), {sc.n_agents} agents, t_end = {args.t_end} s, dt = {args.dt} s")
    print(format_table({args.potential: row}))
    if args.json:
        print(json.dumps(row, indent=2))
    return 0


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
    import importlib

    return importlib.import_module("regiontrack.plot")


def _style():
    import matplotlib

    return matplotlib.rc_context(_plot().STYLE)


def _want_progress(args: argparse.Namespace) -> bool:
    return sys.stderr.isatty() if args.progress is None else args.progress


def _write_summary(out: str, rows, meta) -> str:
    import os

    from .summary import format_table

    table = format_table(rows)
    with open(os.path.join(out, "summary.txt"), "w") as fh:
        fh.write(table + "\n")
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(dict(meta, experiments=rows), fh, indent=2)
        fh.write("\n")
    return table


def _paper(args: argparse.Namespace) -> int:
    import os
    import platform
    import time

    from . import simulate
    from .summary import summarize

    plot = _plot()
    os.makedirs(args.out, exist_ok=True)
    rows, results, written = {}, {}, []
    began = time.perf_counter()
    for name, title, factory in _experiments():
        sc = factory()
        print(f"{name}: {title}, N = {sc.n_agents}, t_end = {args.t_end:g} s, dt = {args.dt:g} s", file=sys.stderr)
        t0 = time.perf_counter()
        res = simulate(sc, args.t_end, args.dt, record_every=args.record_every, progress=_want_progress(args))
        elapsed = time.perf_counter() - t0
        rows[name] = summarize(res)
        rows[name]["run_seconds"] = round(elapsed, 3)
        results[name] = res
        written += plot.save_all(res, args.out, prefix=f"{name}_", dpi=args.dpi)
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
    table = _write_summary(args.out, rows, meta)
    print(table)
    print(f"wrote {len(written)} figures and summary.txt, summary.json to {args.out}", file=sys.stderr)
    return 0


def _run(args: argparse.Namespace) -> int:
    import os

    from . import simulate
    from ._toml import ScenarioFileError, load_scenario
    from .summary import summarize

    try:
        sc, run = load_scenario(args.scenario)
    except ScenarioFileError as exc:
        print(f"regiontrack run: error: {exc}", file=sys.stderr)
        return 2
    plot = _plot()
    t_end = args.t_end if args.t_end is not None else run["t_end"]
    dt = args.dt if args.dt is not None else run["dt"]
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or f"{name}-results"
    os.makedirs(out, exist_ok=True)
    print(f"{args.scenario}: N = {sc.n_agents}, {sc.dim}-D, {sc.potential}, t_end = {t_end:g} s, dt = {dt:g} s",
          file=sys.stderr)
    try:
        res = simulate(sc, t_end, dt, record_every=int(run["record_every"]), progress=_want_progress(args))
    except (ValueError, TypeError) as exc:
        print(f"regiontrack run: error: {exc}", file=sys.stderr)
        return 2
    written = plot.save_all(res, out, prefix=f"{name}_", dpi=args.dpi)
    if args.animation:
        written.append(plot.animate(res, os.path.join(out, f"{name}.gif")))
    if args.save_result:
        res.save(os.path.join(out, f"{name}.npz"))
        written.append(os.path.join(out, f"{name}.npz"))
    meta = {"command": "regiontrack " + " ".join(args.argv), "scenario_file": os.path.abspath(args.scenario),
            "t_end": t_end, "dt": dt}
    table = _write_summary(out, {name: summarize(res)}, meta)
    print(table)
    print(f"wrote {len(written)} files and summary.txt, summary.json to {out}", file=sys.stderr)
    return 0


def _progress_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="show a progress bar (default: when stderr is a terminal; tqdm if installed)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")


def _add_paper(sub) -> None:
    paper = sub.add_parser("paper", help="run the seed's four experiments; write every figure, a GIF and a summary",
                           formatter_class=argparse.RawDescriptionHelpFormatter, description=(
        "Runs the seed's four experiments (SPEC.md, 'The seed's experiments'):\n"
        "  2d_logcosh    2-D, 49 agents, logcosh potential             (Figs C1-C6)\n"
        "  2d_quadratic  2-D, 49 agents, quadratic potential, k_g 0.02 (Figs C7-C12)\n"
        "  2d_low_gains  2-D, 49 agents, logcosh, low gains            (Figs C13-C14)\n"
        "  3d_logcosh    3-D, 125 agents, logcosh potential            (Figs C15-C20)\n"
        "and writes into DIR: <experiment>_<figure>.png for the figures trajectories, zeta, tau, mass_hat,\n"
        "damping_hat, beta_hat, lyapunov, min_distance, inside (36 files), compare_peak_input.png,\n"
        "2d_logcosh.gif (unless --no-animation), summary.txt and summary.json. Prints the summary table."))
    paper.add_argument("--out", default="paper", metavar="DIR", help="output folder (default: ./paper)")
    paper.add_argument("--dt", type=float, default=0.01, help="RK4 step in s (default 0.01)")
    paper.add_argument("--t-end", type=float, default=40.0, help="run length in s (default 40)")
    paper.add_argument("--record-every", type=int, default=1,
                       help="record every k-th step (default 1: the peaks in the table are the true peaks)")
    paper.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    paper.add_argument("--no-animation", dest="animation", action="store_false", help="skip the GIF")
    _progress_flags(paper)
    paper.set_defaults(run=_paper)


def _add_run(sub) -> None:
    from ._toml import __doc__ as toml_doc

    schema = toml_doc[toml_doc.index("Schema"):]
    run = sub.add_parser("run", help="run a scenario described in a TOML file; write its figures and summary",
                         formatter_class=argparse.RawDescriptionHelpFormatter,
                         description="Runs the scenario in SCENARIO.toml and writes every figure (PNG) and "
                                     "summary.txt / summary.json into --out.\n\n" + schema)
    run.add_argument("scenario", metavar="SCENARIO.toml", help="the scenario file")
    run.add_argument("--out", metavar="DIR", help="output folder (default: ./<SCENARIO>-results)")
    run.add_argument("--t-end", type=float, help="override [run] t_end (s)")
    run.add_argument("--dt", type=float, help="override [run] dt (s)")
    run.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    run.add_argument("--animation", action="store_true", help="also write a GIF of the run")
    run.add_argument("--save-result", action="store_true", help="also save the recorded run as .npz (rt.load reads it)")
    _progress_flags(run)
    run.set_defaults(run=_run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="regiontrack", formatter_class=argparse.RawDescriptionHelpFormatter,
                                     description=(
        "Robust adaptive time-varying region tracking of robot swarms: run the seed's experiments "
        "and your own scenarios."), epilog=(
        "commands:\n"
        "  demo    the seed's 2-D scenario, summary only\n"
        "  paper   the seed's four experiments (Appendix C): every figure (PNG), a GIF and a summary table\n"
        "  run     a scenario described in TOML (regiontrack run --help shows the schema)\n"
        "  sweep   a gain study (regiontrack sweep --help)\n\n"
        "examples:\n"
        "  regiontrack paper --out paper\n"
        "  regiontrack run docs/example_scenario.toml --out results\n"))
    sub = parser.add_subparsers(dest="command", required=True)
    _add_paper(sub)
    _add_run(sub)
    demo = sub.add_parser("demo", help="run the seed's 2-D scenario and print its summary")
    demo.add_argument("--potential", choices=("logcosh", "quadratic"), default="logcosh")
    demo.add_argument("--t-end", type=float, default=40.0)
    demo.add_argument("--dt", type=float, default=0.01)
    demo.add_argument("--json", action="store_true", help="also print the summary as JSON")
    demo.add_argument("--progress", action="store_true", help="show a progress bar")
    demo.set_defaults(run=_demo)
    try:  # the gain-study command lives beside rt.sweep
        from ._sweep import register_cli
    except ImportError:
        pass
    else:
        register_cli(sub)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

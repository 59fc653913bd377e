"""`regiontrack demo` and `regiontrack paper`: the seed's experiments (the paper's Appendix C), as a
short report or with every figure, a GIF, the interactive viewers and a summary."""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from .. import scenarios, viewer
from .._simulation import simulate
from ..summary import report, summarize
from .options import add_progress_flags, nonnegative_float, positive_float, positive_int, want_progress, write_summary


def _seed_notes(sc, t_end: float, dt: float, record_every: int) -> list[str]:
    every = "every step recorded" if record_every == 1 else f"every {record_every}th step recorded"
    return [f"{sc.n_agents} robots start on a 7 x 7 grid and track a disc of radius 4 m whose centre moves at 1 m/s;",
            "it stretches to 2 x 0.5 by t = 15 s, then turns by 90 degrees until t = 30 s (the paper's",
            f"Appendix C; docs/theory.md). RK4, dt = {dt:g} s, t_end = {t_end:g} s, {every}; units s, m, kg, N."]


def _demo(args: argparse.Namespace) -> int:
    sc = scenarios.paper_2d(potential=args.potential)
    res = simulate(sc, args.t_end, args.dt, record_every=args.record_every, progress=want_progress(args))
    row = summarize(res)
    name = f"2d_{args.potential}"
    title = f"regiontrack demo: the seed's 2-D experiment, {args.potential} potential"
    print(report({name: row}, {name: res}, title=title, notes=_seed_notes(sc, args.t_end, args.dt, args.record_every)))
    if args.json:
        print(json.dumps(row, indent=2))
    return 0


def register_demo(sub) -> None:
    """Adds `regiontrack demo`."""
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
    return [
        ("2d_logcosh", "2-D, logcosh potential (Figs C1-C6)", lambda: scenarios.paper_2d("logcosh")),
        ("2d_quadratic", "2-D, quadratic potential, k_g = 0.02 (Figs C7-C12)", lambda: scenarios.paper_2d("quadratic")),
        ("2d_low_gains", "2-D, logcosh, low gains (Figs C13-C14)", lambda: scenarios.paper_2d("logcosh", gains="low")),
        ("3d_logcosh", "3-D, logcosh potential (Figs C15-C20)", scenarios.paper_3d),
    ]


def _paper(args: argparse.Namespace) -> int:
    from .. import plot  # matplotlib, imported when a command draws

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
        if args.viewer:
            html = os.path.join(args.out, f"{name}.html")
            viewer.to_html(res, html)
            written.append(html)
    fig = plot.compare_peak_input({"logcosh": results["2d_logcosh"], "quadratic": results["2d_quadratic"],
                                   "logcosh, low gains": results["2d_low_gains"]})
    path = os.path.join(args.out, "compare_peak_input.png")
    with plot.style():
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
    write_summary(args.out, text, rows, meta)
    print(text)
    print(f"wrote {len(written)} files and summary.txt, summary.json to {args.out}", file=sys.stderr)
    return 0


def register_paper(sub) -> None:
    """Adds `regiontrack paper`."""
    paper = sub.add_parser("paper", help="run the seed's four experiments; write every figure, a GIF and a summary",
                           description=(
        "Runs the seed's four experiments (the paper's Appendix C; docs/theory.md):\n"
        "  2d_logcosh    2-D, 49 agents, logcosh potential             (Figs C1-C6)\n"
        "  2d_quadratic  2-D, 49 agents, quadratic potential, k_g 0.02 (Figs C7-C12)\n"
        "  2d_low_gains  2-D, 49 agents, logcosh, low gains            (Figs C13-C14)\n"
        "  3d_logcosh    3-D, 125 agents, logcosh potential            (Figs C15-C20)\n"
        "and writes into DIR: <experiment>_<figure>.png for the figures trajectories, zeta, tau, mass_hat,\n"
        "damping_hat, beta_hat, lyapunov, nearest_distance, inside (36 files), compare_peak_input.png,\n"
        "2d_logcosh.gif (unless --no-animation), <experiment>.html (an interactive viewer, unless\n"
        "--no-viewer), summary.txt and summary.json. Prints the report."))
    paper.add_argument("--out", default="paper", metavar="DIR", help="output folder")
    paper.add_argument("--dt", type=positive_float, default=0.01, help="RK4 step (s)")
    paper.add_argument("--t-end", type=nonnegative_float, default=40.0, help="run length (s)")
    paper.add_argument("--record-every", type=positive_int, default=1,
                       help="record every k-th step (1: the peaks in the table are the true peaks)")
    paper.add_argument("--dpi", type=positive_int, default=110, help="PNG resolution")
    paper.add_argument("--no-animation", dest="animation", action="store_false",
                       help="skip the GIF (default: write it)")
    paper.add_argument("--no-viewer", dest="viewer", action="store_false",
                       help="skip the HTML viewers (default: write them)")
    add_progress_flags(paper)
    paper.set_defaults(run=_paper)

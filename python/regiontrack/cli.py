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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="regiontrack", description=(
        "Robust adaptive time-varying region tracking of robot swarms: run the seed's experiments "
        "and your own scenarios."))
    sub = parser.add_subparsers(dest="command", required=True)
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
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

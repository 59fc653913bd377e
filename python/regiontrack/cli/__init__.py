"""The `regiontrack` command: one module per command (demo and paper, run, sweep, swarm; view is the
viewer's own), each adding its subparser; this package imports the library, never the reverse."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from .. import _signals, viewer
from . import paper, run, swarm, sweep
from .options import HelpFormatter, add_progress_flags, want_progress

__all__ = ["add_progress_flags", "build_parser", "main", "want_progress"]


def build_parser() -> argparse.ArgumentParser:
    """The `regiontrack` parser: demo, paper, run, sweep, view and swarm."""
    parser = argparse.ArgumentParser(prog="regiontrack", formatter_class=HelpFormatter, description=(
        "Robust adaptive time-varying region tracking of robot swarms: run the seed's experiments "
        "and your own scenarios."), epilog=(
        "commands:\n"
        "  demo    the seed's 2-D experiment: a short report with a verdict\n"
        "  paper   the seed's four experiments (Appendix C): every figure (PNG), a GIF and a summary table\n"
        "  run     a scenario described in TOML (regiontrack run --help shows the schema)\n"
        "  sweep   a gain study (regiontrack sweep --help)\n"
        "  view    an interactive HTML viewer of a saved result\n"
        "  swarm   a large swarm's mission, with pictures that suit many robots\n\n"
        "examples:\n"
        "  regiontrack demo\n"
        "  regiontrack paper --out paper\n"
        "  regiontrack run docs/example_scenario.toml --out results\n"))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_parser = sub.add_parser

    def add_with_defaults_shown(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        # Every subcommand shows its defaults, the viewer's own too.
        kwargs.setdefault("formatter_class", HelpFormatter)
        return add_parser(name, **kwargs)

    sub.add_parser = add_with_defaults_shown  # type: ignore[method-assign]
    paper.register_demo(sub)
    paper.register_paper(sub)
    run.register(sub)
    sweep.register(sub)
    viewer.register_cli(sub)
    swarm.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the command line `argv` (default sys.argv[1:]); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    return _signals.run_command(args.run, args)  # SIGTERM and SIGHUP stop a command as Ctrl-C does

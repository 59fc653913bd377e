"""What every command shares: option types whose bad values are argparse errors (usage and exit 2,
never a traceback), the help layout, --progress / --no-progress, and the summary files a command
writes."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys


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


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type's name when it has none)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def write_summary(out: str, text: str, rows, meta) -> None:
    """out/summary.txt (the report as printed) and out/summary.json (exact numbers)."""
    with open(os.path.join(out, "summary.txt"), "w") as fh:
        fh.write(text + "\n")
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(dict(meta, experiments=rows), fh, indent=2)
        fh.write("\n")

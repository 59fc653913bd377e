"""What every command shares: option types whose bad values are argparse errors (usage and exit 2,
never a traceback), the help layout, --progress / --no-progress, --checkpoint-every / --resume, and the
summary files a command writes."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .. import _checkpoint
from .._simulation import Simulation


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


# ---------------------------------------------------------------------------------------------------
# Checkpoints of a CLI run: --checkpoint-every / --resume (the files are `regiontrack._checkpoint`'s)

def add_checkpoint_flags(parser: argparse.ArgumentParser) -> None:
    """--checkpoint-every SECONDS and --resume."""
    every, name = _checkpoint.DEFAULT_EVERY, _checkpoint.FILE_NAME
    parser.add_argument("--checkpoint-every", type=nonnegative_float, default=every, metavar="SECONDS",
                        help=f"write a checkpoint ({name} in --out) every SECONDS of wall-clock time, and when "
                             "the run is stopped (Ctrl-C, SIGTERM, SIGHUP, an error); 0: never (default: "
                             f"{every:g}, 15 minutes)")
    parser.add_argument("--resume", action="store_true",
                        help=f"continue from the checkpoint in --out ({name}), which must have been written by "
                             "this command for this scenario; the result holds the whole run from t = 0 (default: off)")


def checkpointed_simulation(args: argparse.Namespace, command: str, scenario, out: str,
                            identity: Mapping[str, Any]) -> tuple[Any, _checkpoint.Loaded | None]:
    """The Simulation a CLI command runs: a fresh one, or with --resume the one in out/checkpoint.rtck,
    refused (ValueError naming the file) when written by another command or for another scenario or
    run (`identity`)."""
    if not getattr(args, "resume", False):
        return Simulation(scenario), None
    path = os.path.join(out, _checkpoint.FILE_NAME)
    if not os.path.exists(path):
        raise ValueError(f"--resume: no checkpoint {path!r} to continue from")
    loaded = _checkpoint.load(path, Simulation)
    given = loaded.identity
    if given.get("command") != command:
        raise ValueError(f"{path!r}: written by `regiontrack {given.get('command')}`, not `regiontrack {command}`: "
                         "refused")
    if _checkpoint.fingerprint(scenario) != _checkpoint.fingerprint(loaded.simulation.scenario):
        raise ValueError(f"{path!r}: written for another scenario than this command's: refused")
    for key, value in identity.items():
        if key != "command" and given.get(key) != value:
            raise ValueError(f"{path!r}: written with {key} = {given.get(key)!r}, this command has {value!r}: refused")
    return loaded.simulation, loaded


_Extra = Callable[[], tuple[dict[str, Any], dict[str, np.ndarray]]]


def checkpointer_of(args: argparse.Namespace, sim, out: str, identity: Mapping[str, Any],
                    extra: _Extra | None = None) -> _checkpoint.Checkpointer | None:
    """The Checkpointer of a CLI run (None with --checkpoint-every 0)."""
    every = getattr(args, "checkpoint_every", _checkpoint.DEFAULT_EVERY)
    if not every:
        return None
    os.makedirs(out, exist_ok=True)
    checkpointer = _checkpoint.Checkpointer(sim, os.path.join(out, _checkpoint.FILE_NAME), every, identity, extra)
    checkpointer.resumed = bool(getattr(args, "resume", False))
    return checkpointer

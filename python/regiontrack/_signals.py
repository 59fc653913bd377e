"""Termination signals in the CLI: SIGTERM (a batch scheduler's time limit, `kill`, systemd) and
SIGHUP (a closed terminal) stop a command the way Ctrl-C does.

The first such signal raises `Terminated` (a KeyboardInterrupt) in the main thread: a run stops
between two chunks of steps (a chunk is aimed at 0.1 s), keeps what it recorded and the CLI writes it
out. Signals arriving while that is written are noted, not raised, so a scheduler's second SIGTERM
does not cut the writing short; the command exits 128 + the first signal's number. Inside
`deferred()` (a checkpoint being written) every signal, Ctrl-C included, waits until the block ends.
"""
from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["Terminated", "TERMINATING", "exit_status", "describe", "stop_on_termination", "deferred", "held",
           "writing", "run_command"]

#: The signals handled like Ctrl-C (SIGHUP does not exist on Windows).
TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class Terminated(KeyboardInterrupt):
    """A run stopped by a termination signal; `signum` is its number."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"terminated by {signal.Signals(self.signum).name}")


def exit_status(exc: BaseException) -> int:
    """128 + the signal's number for a Terminated, 130 (128 + SIGINT) for Ctrl-C."""
    return 128 + exc.signum if isinstance(exc, Terminated) else 130


def describe(exc: BaseException) -> str:
    """"terminated by SIGTERM" or "interrupted" (Ctrl-C)."""
    return str(exc) if isinstance(exc, Terminated) else "interrupted"


class _State:
    def __init__(self) -> None:
        self.first: int | None = None  # the first termination signal received
        self.holding = 0  # depth of deferred() blocks
        self.pending: list[int] = []  # signals received while holding
        self.writing = False  # the run is over: its results are being written
        self.late: int | None = None  # a termination signal received while writing


_state: _State | None = None


def _on_signal(signum: int, frame: Any) -> None:
    state = _state
    if state is None:
        return
    if state.holding:
        state.pending.append(signum)
        return
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    if state.writing:
        if state.late is None and state.first is None:
            state.late = signum
        return
    if state.first is None:
        state.first = signum
        raise Terminated(signum)
    # A later termination signal while the partial results are written: noted by the first.


def writing() -> None:
    """The run is over: a termination signal from here on lets the results be written whole (the
    command then exits 128 + its number)."""
    if _state is not None:
        _state.writing = True


class Held:
    """What `held()` caught: `interrupt` is the exception a signal during the block would have raised
    (Terminated, KeyboardInterrupt), or None."""

    interrupt: BaseException | None = None


@contextlib.contextmanager
def held() -> Iterator[Held]:
    """Like `deferred()`, but a signal during the block is not raised after it: it is handed over as
    `Held.interrupt`, for a loop to stop at its next turn as if its work had been interrupted."""
    caught = Held()
    state = _state
    if state is None or threading.current_thread() is not threading.main_thread():
        yield caught
        return
    with deferred():
        yield caught
        pending, state.pending = state.pending, []
    for signum in pending:
        if signum == signal.SIGINT:
            caught.interrupt = caught.interrupt or KeyboardInterrupt()
        elif state.first is None and not state.writing:
            state.first = signum
            caught.interrupt = Terminated(signum)


@contextlib.contextmanager
def stop_on_termination() -> Iterator[None]:
    """Within the block (in the main thread; elsewhere it does nothing), SIGTERM and SIGHUP raise
    `Terminated` once; the handlers are restored afterwards."""
    global _state
    if threading.current_thread() is not threading.main_thread() or _state is not None:
        yield
        return
    previous = {s: signal.getsignal(s) for s in TERMINATING}
    _state = _State()
    try:
        for s in TERMINATING:
            signal.signal(s, _on_signal)
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _state = None


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Ctrl-C, SIGTERM and SIGHUP wait until the block has run (a checkpoint is written whole or
    not at all, and the run's records are never half moved), then act as they would have. Only
    inside `stop_on_termination`, in the main thread; elsewhere the block runs as it is."""
    state = _state
    if state is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous_int = signal.getsignal(signal.SIGINT)
    if state.holding == 0:
        signal.signal(signal.SIGINT, _on_signal)
    state.holding += 1
    try:
        yield
    finally:
        state.holding -= 1
        if state.holding == 0:
            signal.signal(signal.SIGINT, previous_int)
            pending, state.pending = state.pending, []
            for signum in pending:
                if signum == signal.SIGINT:
                    if callable(previous_int):
                        previous_int(signum, None)
                else:
                    _on_signal(signum, None)


def run_command(command: Callable[[Any], int], args: Any) -> int:
    """Runs a CLI command inside `stop_on_termination`. A command that handles the signal itself
    (run, swarm) writes what it has and returns its status; one stopped before it could write
    anything says so in one line and returns 128 + the signal's number; one signalled while it wrote
    its results finishes writing them and returns that too."""
    name = getattr(args, "command", None) or "regiontrack"
    with stop_on_termination():
        try:
            status = command(args)
        except Terminated as exc:
            print(f"regiontrack {name}: {describe(exc)}; stopped", file=sys.stderr)
            return exit_status(exc)
        late = _state.late if _state is not None else None
    if late is not None and status == 0:
        print(f"regiontrack {name}: {describe(Terminated(late))} while writing its results, which are complete",
              file=sys.stderr)
        return 128 + late
    return status

"""The Numba peer against another version of itself and regiontrack, in one process.

    python benches/peer_speed.py                                # this peer and regiontrack
    python benches/peer_speed.py --baseline /tmp/old_peer.py    # ... and a second version of the peer

    git show main:benches/peers/numba_peer.py > /tmp/old_peer.py   # e.g. main's peer as the baseline

The baseline file is imported as a module of `peers` (its relative imports resolve there), so two
versions of the peer run side by side on the same mission (`rt.scenarios.swarm(n, dim)`, RK4 at
dt = 0.01 from the scenario's initial state). Each case runs every implementation --repeats times,
interleaved, and keeps each one's best rate (N * steps / wall time of the whole run, set-up
included): on a shared machine noise only ever slows a run down, so only ratios taken in the same
process and the same rounds mean anything. Numba's compilation is done before any timing. Prints a
table and, per case, how far each peer's final x is from regiontrack's and the host's 1-minute load
average before and after the case's runs.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

import numpy as np

import regiontrack as rt

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from peers import numba_peer  # noqa: E402  (benches/peers, found through HERE)

DT = 0.01
#: (N, dim, steps) of the default cases.
CASES = ((20_000, 2, 100), (20_000, 3, 100), (320_000, 2, 20))


def load_baseline(path: str):
    """The peer module in the file `path`, imported as peers.<file name>_baseline."""
    name = "peers." + os.path.splitext(os.path.basename(path))[0] + "_baseline"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"--baseline: cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def peer_run(module):
    def run(sc: rt.Scenario, steps: int):
        began = time.perf_counter()
        final = module.NumbaPeer(sc).simulate(steps, DT)
        return sc.n_agents * steps / (time.perf_counter() - began), final["x"]
    return run


def regiontrack_run(sc: rt.Scenario, steps: int):
    began = time.perf_counter()
    result = rt.simulate(sc, steps * DT, DT, record_every=10**9, record=("x",))
    return sc.n_agents * steps / (time.perf_counter() - began), result.x[-1]


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", help="a second version of benches/peers/numba_peer.py to run alongside")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved runs per case; the best is kept")
    parser.add_argument("--cases", help="N:dim:steps,... (default 20000:2:100,20000:3:100,320000:2:20)")
    args = parser.parse_args()
    cases = CASES
    if args.cases:
        try:
            cases = tuple(tuple(int(v) for v in case.split(":")) for case in args.cases.split(","))
        except ValueError:
            parser.error(f"--cases: expected N:dim:steps,..., got {args.cases}")
        if any(len(case) != 3 or case[1] not in (2, 3) or case[0] < 2 or case[2] < 1 for case in cases):
            parser.error(f"--cases: expected N:dim:steps with dim 2 or 3, got {args.cases}")
    if args.repeats < 1:
        parser.error(f"--repeats: expected at least 1, got {args.repeats}")

    runs = [("regiontrack", regiontrack_run), ("peer", peer_run(numba_peer))]
    if args.baseline:
        runs.append(("baseline", peer_run(load_baseline(args.baseline))))

    import numba

    print(f"{os.cpu_count()} cores, Numba {numba.__version__} ({numba.config.NUMBA_NUM_THREADS} threads), "
          f"regiontrack {rt.__version__} (CPU path {rt.cpu_path()}); best of {args.repeats} interleaved runs; "
          "M agent-steps/s\n")
    header = "| N | dim | steps | " + " | ".join(name for name, _ in runs)
    header += " | peer / baseline" if args.baseline else ""
    print(header + " | regiontrack / peer | final x vs regiontrack | host load (1 min) |")
    print("|---" * (3 + len(runs) + bool(args.baseline) + 3) + "|")
    for n, dim, steps in cases:
        sc = rt.scenarios.swarm(n, dim)
        for _, run in runs:  # compiles the peers' kernels for this dimension, starts the thread pools
            run(rt.scenarios.swarm(64, dim), 1)
        best = {name: 0.0 for name, _ in runs}
        finals = {}
        load_before = os.getloadavg()[0]
        for _ in range(args.repeats):
            for name, run in runs:
                rate, finals[name] = run(sc, steps)
                best[name] = max(best[name], rate)
        cells = [f"{best[name] / 1e6:.3g}" for name, _ in runs]
        if args.baseline:
            cells.append(f"{best['peer'] / best['baseline']:.2f}")
        cells.append(f"{best['regiontrack'] / best['peer']:.2f}")
        agreement = ", ".join(f"{name} {relative_difference(finals[name], finals['regiontrack']):.1e}"
                              for name, _ in runs[1:])
        load = f"{load_before:.2f} -> {os.getloadavg()[0]:.2f}"  # how shared the cores were
        print(f"| {n:,} | {dim} | {steps} | " + " | ".join(cells) + f" | {agreement} | {load} |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())

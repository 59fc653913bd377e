"""What checkpoints cost, at N = 1e6 in 2-D (compare.py's memory case: `mission(N, 2)`, recording
only the final x):

    python benches/checkpoint.py            # N = 1e6
    python benches/checkpoint.py --n 200000

1. The time to write one checkpoint of the running simulation and its size, and what that is at the
   CLI's default interval (`regiontrack._checkpoint.DEFAULT_EVERY` of wall-clock time between two
   checkpoints): the seconds per write over the interval. Also the cost of the check between two
   chunks when no checkpoint is due (a run with a Checkpointer that never writes, against one
   without), median of four of each, interleaved in both orders.
2. The peak resident memory (VmHWM, above the interpreter and its imports) of the run, of the run
   with a checkpoint written half-way, and of a new process that loads it and runs the second half:
   the checkpoint streams the state a chunk at a time, so all three should be about the same.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))

MEMORY_CHILD = r"""
import os, sys
sys.path.insert(0, {here!r})
import numpy, regiontrack as rt
from compare import mission
def peak():
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
base = peak()
path = os.path.join({folder!r}, "memory.rtck")
if {case!r} == "resume":  # a new process continuing from the checkpoint, as a restarted job does
    sim = rt.Simulation.load(path)
else:
    sim = rt.Simulation(mission({n}, 2))
    sim.run({steps} * 0.005, 0.01, record_every=10**9, record=("x",))
    if {case!r} == "save":
        sim.save(path)
sim.run({steps} * 0.01, 0.01, record_every=10**9, record=("x",))
print(base, peak())
"""


def peak_memory(n: int, steps: int, case: str, folder: str) -> float:
    """Peak resident memory above the interpreter, bytes per agent, of a run ("plain"), of the same
    run with a checkpoint written half-way ("save") and of its second half loaded from it ("resume")."""
    code = MEMORY_CHILD.format(here=HERE, n=n, steps=steps, case=case, folder=folder)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    base, peak = (int(v) * 1024 for v in out)
    return (peak - base) / n


def timed_run(n: int, steps: int, hook: bool) -> float:
    from compare import mission

    import regiontrack as rt
    from regiontrack._checkpoint import Checkpointer

    sim = rt.Simulation(mission(n, 2))
    if hook:
        Checkpointer(sim, os.devnull, float("inf"), {"command": "bench"})
    began = time.perf_counter()
    sim.run(steps * 0.01, 0.01, record_every=10**9, record=("x",))
    elapsed = time.perf_counter() - began
    sim._on_chunk = None  # frees the simulation at once (no cycle through the Checkpointer)
    return elapsed


def main() -> int:
    sys.path.insert(0, HERE)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10**6)
    parser.add_argument("--steps", type=int, default=10)
    args = parser.parse_args()
    from compare import mission

    import regiontrack as rt
    from regiontrack._checkpoint import DEFAULT_EVERY

    with tempfile.TemporaryDirectory(dir=HERE) as folder:
        sim = rt.Simulation(mission(args.n, 2))
        sim.run(args.steps * 0.01, 0.01, record_every=10**9, record=("x",))
        writes = []
        path = os.path.join(folder, "bench.rtck")
        for _ in range(3):
            began = time.perf_counter()
            sim.save(path)
            writes.append(time.perf_counter() - began)
        size = os.path.getsize(path)
        began = time.perf_counter()
        rt.Simulation.load(path)
        loaded = time.perf_counter() - began
        write = statistics.median(writes)
        print(f"N = {args.n:,}, 2-D: a checkpoint is {size / 2**20:.1f} MiB ({size / args.n:.0f} B/agent), written in "
              f"{write:.2f} s (median of 3), loaded in {loaded:.2f} s")
        print(f"at the default interval of {DEFAULT_EVERY:g} s: {100 * write / DEFAULT_EVERY:.3f} % of the run's time")
        # Interleaved in both orders, so that a change in the machine's load falls on both alike.
        times: dict[bool, list[float]] = {False: [], True: []}
        for order in ((False, True), (True, False), (False, True), (True, False)):
            for hook in order:
                times[hook].append(timed_run(args.n, args.steps, hook))
        plain, hooked = statistics.median(times[False]), statistics.median(times[True])
        print(f"{args.steps} steps without a checkpoint due: {plain:.2f} s plain, {hooked:.2f} s with the check "
              f"between chunks ({100 * (hooked / plain - 1):+.2f} %)")
        run, saving, resuming = (peak_memory(args.n, args.steps, case, folder) for case in ("plain", "save", "resume"))
        print(f"peak memory above the interpreter: {run:.0f} B/agent for the run, {saving:.0f} B/agent with a "
              f"checkpoint written half-way, {resuming:.0f} B/agent for its second half loaded from it")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""regiontrack against the NumPy implementation a skilled user would write, in one process.

The NumPy side is tests/reference.py's sparse path: vectorised over agents, scipy's cKDTree for the
pairs within the sensing range, bincount to gather the pair terms, four evaluations per RK4 step.
Both run the same `rt.scenarios.swarm(n)` scenario from its initial state.

    python benches/compare_numpy.py            # the full table (N up to 1e6, a few minutes)
    python benches/compare_numpy.py --quick    # N = 2e4 only

Each number is the best of --repeats interleaved runs. Prints agent-steps per second of each, their ratio, the cost per agent-step of regiontrack from
N = 2e4 to 1e6 (2-D and 3-D), and the peak memory of a 1e6-agent 2-D run that records only the final
state, measured in a fresh subprocess.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import reference  # noqa: E402
import regiontrack as rt  # noqa: E402

DT = 0.01


def numpy_rate(sc, steps: int) -> float:
    """Agent-steps per second of RK4 with the reference's cKDTree path."""
    y = list(reference.initial_state(sc))

    def rates(t, st):
        e = reference.evaluate(sc, t, *st, pairs="kdtree")
        return (st[1], e["v_dot"], e["theta_hat_dot"], e["beta_hat_dot"], e["delta_dot"])

    began = time.perf_counter()
    for k in range(steps):
        t = k * DT
        k1 = rates(t, y)
        k2 = rates(t + 0.5 * DT, [a + 0.5 * DT * b for a, b in zip(y, k1)])
        k3 = rates(t + 0.5 * DT, [a + 0.5 * DT * b for a, b in zip(y, k2)])
        k4 = rates((k + 1) * DT, [a + DT * b for a, b in zip(y, k3)])
        y = [a + (DT / 6.0) * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]
    return sc.n_agents * steps / (time.perf_counter() - began)


def regiontrack_rate(sc, steps: int) -> float:
    """Agent-steps per second of Simulation.run, recording nothing but the first and last step."""
    sim = rt.Simulation(sc)
    sim.run(DT, DT, record=())  # warm-up: first neighbour build, thread pool start
    sim.reset()
    began = time.perf_counter()
    sim.run(steps * DT, DT, record_every=10**9, record=())
    return sc.n_agents * steps / (time.perf_counter() - began)


# VmHWM, the peak resident size of this process's own memory: ru_maxrss would carry over the
# parent's peak across fork and exec.
PEAK_MEMORY_CHILD = r"""
import numpy, regiontrack as rt
def peak():
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
base = peak()  # the interpreter and the imports
sim = rt.Simulation(rt.scenarios.swarm({n}))
res = sim.run({steps} * 0.01, 0.01, record_every=10**9, record=("x",))
print(base, peak())
"""


def peak_memory(n: int, steps: int):
    """(peak RSS above the interpreter and its imports, in bytes per agent: the scenario, its
    simulation and the run; whole-process peak, MiB)."""
    out = subprocess.run([sys.executable, "-c", PEAK_MEMORY_CHILD.format(n=n, steps=steps)],
                         check=True, capture_output=True, text=True).stdout.split()
    base, peak = (int(v) * 1024 for v in out)  # VmHWM is in KiB
    return (peak - base) / n, peak / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="only the N = 2e4 comparison")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats; the best of each is kept")
    args = parser.parse_args()

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}, RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'all cores')}")
    n = 20_000
    sc = rt.scenarios.swarm(n, dim=2)
    # Interleaved repeats, best of each: a shared machine's noise only ever slows a run down.
    ours, theirs = 0.0, 0.0
    for _ in range(args.repeats):
        ours, theirs = max(ours, regiontrack_rate(sc, 50)), max(theirs, numpy_rate(sc, 5))
    print(f"\nN = {n}, 2-D, RK4 dt = {DT}")
    print(f"  regiontrack     {ours:12.4g} agent-steps/s")
    print(f"  NumPy+cKDTree   {theirs:12.4g} agent-steps/s")
    print(f"  ratio           {ours / theirs:12.1f} x")
    if args.quick:
        return

    print("\nregiontrack cost per agent-step")
    print(f"  {'dim':>3} {'N':>9} {'steps':>5} {'agent-steps/s':>14} {'ns/agent-step':>14} {'vs N=2e4':>9}")
    for dim in (2, 3):
        first = None
        for n, steps in ((20_000, 50), (320_000, 10), (1_000_000, 5)):
            sc = rt.scenarios.swarm(n, dim=dim)
            rate = max(regiontrack_rate(sc, steps) for _ in range(args.repeats))
            first = first or rate
            print(f"  {dim:>3} {n:>9} {steps:>5} {rate:14.4g} {1e9 / rate:14.1f} {first / rate:9.2f}")

    per_agent, total = peak_memory(1_000_000, 5)
    print(f"\npeak memory, N = 1e6, 2-D, recording only the final x: {per_agent:.0f} B/agent for scenario, "
          f"simulation and run ({total:.0f} MiB for the whole process, interpreter included)")


if __name__ == "__main__":
    main()

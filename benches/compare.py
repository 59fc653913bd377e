"""regiontrack side by side with a NumPy and a Numba implementation of the same closed loop, in one
process (issue 9's targets).

    python benches/compare.py                # N = 2e4, 2-D and 3-D, then scaling and memory (minutes)
    python benches/compare.py --quick        # a smoke run at small sizes
    python benches/compare.py --check        # cross-check the peers; exit status 1 above 1e-9

The scenario is the "mission" of `mission()`: the seed's gains and shape of motion in a Ball of
radius D = 0.75 N^(1/n), slowed D/4-fold. The peers are in benches/peers/: `numpy_peer` (vectorised
NumPy, cKDTree pairs at every evaluation, like tests/reference.py's sparse path) and `numba_peer`
(fused parallel Numba passes over a Verlet list). All three run RK4 at dt = 0.01 from the
scenario's initial state; a rate is N * steps / wall time of the whole run (set-up included), the
best of --repeats runs interleaved across the implementations (a shared machine's noise only ever
slows a run down). Numba's compilation is done before any timing.

Also printed: regiontrack's cost per agent-step at 16 N (3.2e5) and 1e6 relative to N, and the peak memory
of a 1e6-agent 2-D run recording only the final x, above the interpreter and its imports, measured
in a child process.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

import numpy as np

import regiontrack as rt

HERE = os.path.dirname(os.path.abspath(__file__))
DT = 0.01
#: The NumPy peer runs steps // NUMPY_STEP_DIVISOR steps (at least 2): its cost per step is flat.
NUMPY_STEP_DIVISOR = 20


def mission(n: int, dim: int) -> rt.Scenario:
    """Issue 9's benchmark scenario, which is the mission preset `rt.scenarios.swarm(n, dim)`: k_g =
    0.2 (4/D)^2 in a Ball of radius D = 0.75 n^(1/dim) whose motion is the seed's with its time axis
    stretched D/4-fold, so that no robot is asked for more than the seed's speeds."""
    return rt.scenarios.swarm(n, dim)


# ---- timing (the peers are imported where they are used, so that the memory child process
# imports only NumPy and regiontrack)

def regiontrack_run(sc: rt.Scenario, steps: int):
    """(agent-steps/s, final x) of rt.simulate recording x at the first and last step only."""
    began = time.perf_counter()
    result = rt.simulate(sc, steps * DT, DT, record_every=10**9, record=("x",))
    return sc.n_agents * steps / (time.perf_counter() - began), result.x[-1]


def scalar_path_run(sc: rt.Scenario, steps: int):
    """regiontrack_run on the engine's scalar path (no SIMD lanes: one robot at a time), the
    before-and-after of the lanes in one process."""
    best = rt.cpu_path()
    rt.set_cpu_path("scalar")
    try:
        return regiontrack_run(sc, steps)
    finally:
        rt.set_cpu_path(best)


def numpy_run(sc: rt.Scenario, steps: int):
    from peers.numpy_peer import NumPyPeer

    began = time.perf_counter()
    final = NumPyPeer(sc).simulate(steps, DT)
    return sc.n_agents * steps / (time.perf_counter() - began), final["x"]


def numba_run(sc: rt.Scenario, steps: int):
    from peers.numba_peer import NumbaPeer

    began = time.perf_counter()
    final = NumbaPeer(sc).simulate(steps, DT)
    return sc.n_agents * steps / (time.perf_counter() - began), final["x"]


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def side_by_side(n: int, dim: int, steps: int, repeats: int) -> None:
    """The table at N = n: best of `repeats` interleaved runs of each implementation."""
    from peers.numba_peer import NumbaPeer

    sc = mission(n, dim)
    numpy_steps = max(2, steps // NUMPY_STEP_DIVISOR)
    began = time.perf_counter()
    NumbaPeer(sc).simulate(1, DT)  # compiles the kernels for this dimension
    compile_seconds = time.perf_counter() - began
    rt.simulate(sc, DT, DT, record=("x",))  # starts regiontrack's thread pool
    runs = (("regiontrack", regiontrack_run, steps), ("regiontrack, scalar path", scalar_path_run, steps),
            ("Numba peer", numba_run, steps), ("NumPy peer", numpy_run, numpy_steps))
    best = {name: 0.0 for name, _, _ in runs}
    finals = {}
    for _ in range(repeats):
        for name, run, n_steps in runs:
            rate, finals[name] = run(sc, n_steps)
            best[name] = max(best[name], rate)
    # the same closed loop: final positions against regiontrack's after as many steps
    numba_agreement = relative_difference(finals["Numba peer"], finals["regiontrack"])
    numpy_agreement = relative_difference(finals["NumPy peer"], regiontrack_run(sc, numpy_steps)[1])
    sim = rt.Simulation(sc)
    sim.run(steps * DT, DT, record_every=10**9, record=("x",))
    numba = NumbaPeer(sc)
    numba.simulate(steps, DT)

    print(f"\n### N = {n:,}, {dim}-D: {steps} RK4 steps of dt = {DT} (NumPy peer: {numpy_steps}), best of {repeats}\n")
    print("| implementation | M agent-steps/s | ratio vs NumPy | regiontrack / this |")
    print("|---|---|---|---|")
    for name, _, _ in runs:
        print(f"| {name} | {best[name] / 1e6:.3g} | {best[name] / best['NumPy peer']:.3g} | "
              f"{best['regiontrack'] / best[name]:.3g} |")
    print(f"\nfinal x against regiontrack's: Numba peer {numba_agreement:.1e}, NumPy peer {numpy_agreement:.1e} "
          f"(max |difference| / max |x|); Verlet list builds in {steps} steps: regiontrack {sim.neighbour_builds}, "
          f"Numba peer {numba.builds}; Numba compilation {compile_seconds:.0f} s (not timed)")


def scaling(dim: int, sizes, steps: int, repeats: int) -> None:
    """A row of regiontrack's cost per agent-step at each size (the same number of steps at each)."""
    costs = [1e9 / max(regiontrack_run(mission(size, dim), steps)[0] for _ in range(repeats)) for size in sizes]
    print(f"| {dim}-D | " + " | ".join(f"{cost:.0f}" for cost in costs) + " | "
          + " | ".join(f"{cost / costs[0]:.2f}" for cost in costs[1:]) + " |")


# VmHWM is the peak resident size of this process's own memory (ru_maxrss would carry the parent's
# peak over fork and exec). The baseline is taken after the imports.
PEAK_MEMORY_CHILD = r"""
import sys
sys.path.insert(0, {here!r})
import numpy, regiontrack as rt
from compare import mission
def peak():
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
base = peak()
rt.simulate(mission({n}, 2), {steps} * 0.01, 0.01, record_every=10**9, record=("x",))
print(base, peak())
"""


def peak_memory(n: int, steps: int):
    """(peak resident memory above the interpreter and its imports in bytes per agent, for the
    scenario, its simulation and the run; the whole process's peak in MiB)."""
    out = subprocess.run([sys.executable, "-c", PEAK_MEMORY_CHILD.format(here=HERE, n=n, steps=steps)],
                         check=True, capture_output=True, text=True).stdout.split()
    base, peak = (int(v) * 1024 for v in out)  # VmHWM is in KiB
    return (peak - base) / n, peak / 2**20


def check(n: int, dims) -> bool:
    """Both peers against tests/reference.py and regiontrack at a random state and over a short
    trajectory, both potentials; prints the largest error of each and returns whether all are
    within checking.TOLERANCE."""
    from peers import checking
    from peers.numba_peer import NumbaPeer
    from peers.numpy_peer import NumPyPeer

    print(f"max |a - b| / max |b| per term, the largest over the terms (N = {n}; trajectory: "
          f"{checking.STEPS} RK4 steps of {checking.DT})\n")
    print("| dim | potential | peer | check | vs tests/reference.py | vs regiontrack |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for dim in dims:
        for seed, potential in enumerate(("logcosh", "quadratic")):
            sc = checking.scenario(n, dim, potential, seed)
            t, state = checking.random_state(sc, seed + 10)
            outside, pairs = checking.coverage(sc, t, state)
            for peer_class in (NumPyPeer, NumbaPeer):
                peer = peer_class(sc)
                evaluated = checking.evaluation_errors(peer, sc, t, state)
                trajectory = checking.trajectory_errors(peer, sc)
                builds = f", {peer.builds} list builds" if peer_class is NumbaPeer else ""
                evaluated_label = f"evaluate at t = {t:.2f} ({outside:.0%} outside, {pairs:.1f} pairs/agent)"
                for label, errors in ((evaluated_label, evaluated), (f"trajectory{builds}", trajectory)):
                    cells = []
                    for against in ("reference", "regiontrack"):
                        name = max(errors[against], key=errors[against].get)
                        worst = max(worst, errors[against][name])
                        cells.append(f"{errors[against][name]:.1e} ({name})")
                    print(f"| {dim} | {potential} | {peer_class.__name__} | {label} | {cells[0]} | {cells[1]} |")
    verdict = "within" if worst <= checking.TOLERANCE else "ABOVE"
    print(f"\nlargest error {worst:.1e}: {verdict} {checking.TOLERANCE:.0e}")
    return worst <= checking.TOLERANCE


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="cross-check the peers and exit")
    parser.add_argument("--quick", action="store_true", help="a smoke run: N = 2000, scaling to 32000, memory at 1e5")
    parser.add_argument("--n", type=int, help="agents of the side-by-side table (default 20000)")
    parser.add_argument("--steps", type=int, help="RK4 steps of the compiled runs (default 100)")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved runs; the best of each is kept")
    parser.add_argument("--dims", default="2,3", help="dimensions, e.g. 2 or 2,3")
    args = parser.parse_args()
    dims = [int(d) for d in args.dims.split(",")]
    if any(d not in (2, 3) for d in dims):
        parser.error(f"--dims: expected 2, 3 or 2,3, got {args.dims}")
    if args.check:
        return 0 if check(300, dims) else 1
    n = args.n or (2_000 if args.quick else 20_000)
    steps = args.steps or (20 if args.quick else 100)
    memory_n = 100_000 if args.quick else 1_000_000

    import numba

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; Python "
          f"{platform.python_version()}, NumPy {np.__version__}, Numba {numba.__version__} "
          f"({numba.config.NUMBA_NUM_THREADS} threads), regiontrack {rt.__version__} (CPU path {rt.cpu_path()}) "
          f"(RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'unset: all cores')})")
    print("scenario: `mission(N, dim)` of benches/compare.py (Ball of radius D = 0.75 N^(1/dim), the seed's motion "
          "slowed D/4-fold)")
    for dim in dims:
        side_by_side(n, dim, steps, args.repeats)

    scaling_steps = min(steps, 20)
    sizes = [n, 16 * n] + ([] if args.quick or 16 * n >= 1_000_000 else [1_000_000])
    print(f"\n### regiontrack's cost per agent-step, ns ({scaling_steps} steps at each N, best of {args.repeats})\n")
    print("| dim | " + " | ".join(f"N = {size:,}" for size in sizes) + " | "
          + " | ".join(f"{size:,} vs {n:,}" for size in sizes[1:]) + " |")
    print("|---" * (2 * len(sizes)) + "|")
    for dim in dims:
        scaling(dim, sizes, scaling_steps, args.repeats)

    per_agent, total = peak_memory(memory_n, 5)
    print(f"\npeak memory, N = {memory_n:,}, 2-D, 5 steps recording only the final x: {per_agent:.0f} B/agent "
          f"above the interpreter and its imports (scenario, simulation and run; {total:.0f} MiB for the whole "
          "process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
